//! Plane geometry shared by the simulator's observation model, the renderer and the tracker:
//! moments of a simple polygon and the principal axis they define.

use nalgebra::Vector2;

/// Area moments of a region, central second moments about its centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments {
    /// Area (positive for either winding) [m² or px²].
    pub area: f64,
    pub centroid: Vector2<f64>,
    /// Central second moments ∫(x−x̄)², ∫(y−ȳ)², ∫(x−x̄)(y−ȳ).
    pub mu20: f64,
    pub mu02: f64,
    pub mu11: f64,
}

impl Moments {
    /// Angle of the major principal axis, defined modulo π, in (−π/2, π/2] \[rad\].
    pub fn axis_angle(&self) -> f64 {
        0.5 * (2.0 * self.mu11).atan2(self.mu20 - self.mu02)
    }
    /// The silhouette's equivalent length along its major principal axis, √(12 λ₁/A) with λ₁
    /// the major principal second moment \[m or px\]: a straight rod (or rectangle) of length L
    /// gives L, a bent body less. Dominated by how the area is spread along the body, not by
    /// the ends' shape (five rectangles and five ellipses of the same links differ by 0.5 %).
    /// 0 for an empty silhouette.
    pub fn axis_length(&self) -> f64 {
        if self.area <= 0.0 {
            return 0.0;
        }
        let tr = self.mu20 + self.mu02;
        let disc = ((self.mu20 - self.mu02).powi(2) + 4.0 * self.mu11 * self.mu11).sqrt();
        (12.0 * 0.5 * (tr + disc) / self.area).max(0.0).sqrt()
    }
    /// Ratio of the principal second moments' square roots (≥ 1): length/width-like.
    pub fn elongation(&self) -> f64 {
        let tr = self.mu20 + self.mu02;
        let disc = ((self.mu20 - self.mu02).powi(2) + 4.0 * self.mu11 * self.mu11).sqrt();
        let (l1, l2) = (0.5 * (tr + disc), 0.5 * (tr - disc));
        if l2 <= 0.0 {
            f64::INFINITY
        } else {
            (l1 / l2).sqrt()
        }
    }
}

/// Weighted sums of pixel moments in the pool: each image pixel adds its weight (its
/// coverage) times its area in the pool, |det J| = |det H| / |h₃·p̃|³, at its centre mapped
/// through `pool_from_image`. Sums are about `origin` (a point near the blob) for precision.
pub struct MomentSum {
    h: nalgebra::Matrix3<f64>,
    det_h: f64,
    origin: Vector2<f64>,
    s: [f64; 6],
}

impl MomentSum {
    pub fn new(pool_from_image: &nalgebra::Matrix3<f64>, origin_px: Vector2<f64>) -> MomentSum {
        let q = pool_from_image * nalgebra::Vector3::new(origin_px.x, origin_px.y, 1.0);
        MomentSum {
            h: *pool_from_image,
            det_h: pool_from_image.determinant().abs(),
            origin: Vector2::new(q.x / q.z, q.y / q.z),
            s: [0.0; 6],
        }
    }
    /// Add pixel (u, v) \[px\] with weight `w`; returns the pixel's centre in the pool \[m\] and
    /// the weighted area it added \[m²\].
    #[inline]
    pub fn add(&mut self, u: f64, v: f64, w: f64) -> (Vector2<f64>, f64) {
        let q = self.h * nalgebra::Vector3::new(u, v, 1.0);
        let x = Vector2::new(q.x / q.z, q.y / q.z) - self.origin;
        let da = w * self.det_h / q.z.abs().powi(3);
        self.s[0] += da;
        self.s[1] += da * x.x;
        self.s[2] += da * x.y;
        self.s[3] += da * x.x * x.x;
        self.s[4] += da * x.y * x.y;
        self.s[5] += da * x.x * x.y;
        (x + self.origin, da)
    }
    /// The moments, or `None` when the total weight is not positive.
    pub fn moments(&self) -> Option<Moments> {
        let [a, sx, sy, sxx, syy, sxy] = self.s;
        if a <= 0.0 {
            return None;
        }
        let (cx, cy) = (sx / a, sy / a);
        Some(Moments {
            area: a,
            centroid: Vector2::new(cx, cy) + self.origin,
            mu20: sxx - a * cx * cx,
            mu02: syy - a * cy * cy,
            mu11: sxy - a * cx * cy,
        })
    }
}

/// Exact moments of a simple polygon (Green's theorem). Returns `None` for a degenerate one.
pub fn polygon_moments(poly: &[Vector2<f64>]) -> Option<Moments> {
    let n = poly.len();
    if n < 3 {
        return None;
    }
    let o = poly[0];
    let (mut a, mut cx, mut cy, mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let p = poly[i] - o;
        let q = poly[(i + 1) % n] - o;
        let cr = p.x * q.y - q.x * p.y;
        a += cr;
        cx += (p.x + q.x) * cr;
        cy += (p.y + q.y) * cr;
        ixx += (p.x * p.x + p.x * q.x + q.x * q.x) * cr;
        iyy += (p.y * p.y + p.y * q.y + q.y * q.y) * cr;
        ixy += (p.x * q.y + 2.0 * p.x * p.y + 2.0 * q.x * q.y + q.x * p.y) * cr;
    }
    a *= 0.5;
    if a.abs() < 1e-300 || !a.is_finite() {
        return None;
    }
    let (cx, cy) = (cx / (6.0 * a), cy / (6.0 * a));
    let (ixx, iyy, ixy) = (ixx / 12.0, iyy / 12.0, ixy / 24.0);
    Some(Moments {
        area: a.abs(),
        centroid: Vector2::new(cx, cy) + o,
        mu20: (ixx - a * cx * cx) * a.signum(),
        mu02: (iyy - a * cy * cy) * a.signum(),
        mu11: (ixy - a * cx * cy) * a.signum(),
    })
}

/// The value of `angle` + k·`period` (k integer) closest to `reference`.
pub fn unwrap_near(angle: f64, reference: f64, period: f64) -> f64 {
    angle + period * ((reference - angle) / period).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangle_moments_are_exact() {
        let (l, w) = (4.0, 1.0);
        let ang: f64 = 0.3;
        let (c, s) = (ang.cos(), ang.sin());
        let rot = |x: f64, y: f64| Vector2::new(2.0 + c * x - s * y, -1.0 + s * x + c * y);
        let poly = vec![
            rot(-l / 2.0, -w / 2.0),
            rot(l / 2.0, -w / 2.0),
            rot(l / 2.0, w / 2.0),
            rot(-l / 2.0, w / 2.0),
        ];
        let m = polygon_moments(&poly).unwrap();
        assert!((m.area - 4.0).abs() < 1e-12);
        assert!((m.centroid - Vector2::new(2.0, -1.0)).norm() < 1e-12);
        assert!((m.axis_angle() - 0.3).abs() < 1e-12);
        assert!((m.elongation() - 4.0).abs() < 1e-9);
        // A rectangle's equivalent length is its length, whatever its width and angle.
        assert!((m.axis_length() - l).abs() < 1e-12);
        // Reversed winding gives the same moments.
        let rev: Vec<_> = poly.iter().rev().copied().collect();
        let r = polygon_moments(&rev).unwrap();
        assert!((r.mu20 - m.mu20).abs() < 1e-12 && (r.area - m.area).abs() < 1e-12);
    }

    #[test]
    fn an_ellipse_and_a_bent_body_have_the_expected_axis_length() {
        // An ellipse of semi-axes a, b: variance a²/4 along its major axis → √3 a.
        let (a, b) = (0.05, 0.02);
        let ellipse: Vec<_> = (0..4000)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 4000.0;
                Vector2::new(a * t.cos(), b * t.sin())
            })
            .collect();
        let m = polygon_moments(&ellipse).unwrap();
        assert!((m.axis_length() - 3f64.sqrt() * a).abs() < 1e-6);
        // Two rods of length 1 at a right angle (an L, thin): shorter than 2.
        let w = 1e-3;
        let bent = vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(1.0 - w, 1.0),
            Vector2::new(1.0 - w, w),
            Vector2::new(0.0, w),
        ];
        let l = polygon_moments(&bent).unwrap().axis_length();
        assert!(l > 1.0 && l < 2.0 - 0.3, "{l}");
        assert_eq!(
            Moments {
                area: 0.0,
                centroid: Vector2::zeros(),
                mu20: 0.0,
                mu02: 0.0,
                mu11: 0.0
            }
            .axis_length(),
            0.0
        );
    }
}
