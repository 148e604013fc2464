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
        // Reversed winding gives the same moments.
        let rev: Vec<_> = poly.iter().rev().copied().collect();
        let r = polygon_moments(&rev).unwrap();
        assert!((r.mu20 - m.mu20).abs() < 1e-12 && (r.area - m.area).abs() < 1e-12);
    }
}
