//! Posture: the robot's midline as a chain of the model's links, fitted to the silhouette's
//! coverage in the pool, and its joint angles. Pure Rust on pool coordinates; no OpenCV.
//!
//! The fine stage gives every pixel of a blob its coverage w (0–1) and its area in the pool.
//! The chain — a start point P₀ and the links' directions β₁…β_N, link k running from P_{k−1}
//! to P_k = P_{k−1} + L_k (cos β_k, sin β_k) with the model's lengths L_k — minimises
//! Σ w·d², d the distance of a pixel's centre to the chain (to the nearest segment, or to an
//! end point beyond the chain's ends). Pixels on the outer side of a bend, beyond both links'
//! ends at a joint, are left out: they say nothing of either link's direction, and a mitred
//! outline or a joint housing there pulled the end joints outwards (amplitude +5 %, 1.3–1.5°
//! RMSE on our renders; 0.65–0.8° without them). For any link shape symmetric about its
//! axis (rectangles, ellipses, joint housings centred on the joints) that minimum lies on the
//! links' axes, so the fit does not need to know the links' outline. It starts from the
//! midline of slices across the principal axis (the weighted mean lateral position of each
//! slice), walked along with the links' lengths, and is refined by Gauss–Newton with a
//! Levenberg damping (the analytic Jacobian of the distances; the pixel-to-segment assignment
//! redone every iteration, as in ICP). A chain longer than the silhouette could slide along
//! it; the damping and the start keep it centred.
//!
//! The chain is fitted from the principal axis' + end; which end is the head is the tracker's
//! decision ([`BlobPosture::head_first`]). Joint angles are then φ_j = θ_{j+1} − θ_j with θ_k the
//! direction of link k from its tail end to its head end (`../shared/PHYSICS.md` §1).

use nalgebra::{DMatrix, DVector, Vector2};

/// One blob pixel in the pool: its centre \[m\], its coverage [0–1] and its covered area
/// coverage·|det J| \[m²\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoolPixel {
    pub p: Vector2<f64>,
    pub cover: f64,
    pub w: f64,
}

/// A fitted chain, from one end of the silhouette to the other.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainFit {
    /// The N + 1 end and joint points \[m\], from the start end.
    pub points: Vec<Vector2<f64>>,
    /// Coverage-weighted RMS distance of the pixels to the chain \[m\] (a body of width b,
    /// evenly covered, gives about b/√12).
    pub rms_m: f64,
    /// Share of the covered area farther than one body width from the chain [-]: what the
    /// chain does not explain (a fold the fit missed, a shadow or a second object merged).
    pub outside_share: f64,
    /// The silhouette's length along the chain \[m\]: the chain's length plus how far the
    /// half-covered pixels reach beyond its two ends.
    pub length_m: f64,
    /// Gauss–Newton iterations used.
    pub iterations: usize,
}

/// The posture of one blob: the chain fitted with the links' lengths in model order from the
/// principal axis' + end, and — when the lengths read differently from the other end — also
/// from the − end.
#[derive(Debug, Clone, PartialEq)]
pub struct BlobPosture {
    /// The principal axis angle the + end refers to \[rad\].
    pub axis: f64,
    pub plus: ChainFit,
    pub minus: Option<ChainFit>,
    /// The chain from the + end with free lengths ([`super::link_lengths`]): what the frame
    /// says of the body's links.
    pub free: Option<super::link_lengths::LinkFit>,
}

impl BlobPosture {
    /// Whether the head is at the principal axis' + end, given the tracker's heading θ
    /// (towards the head) \[rad\].
    pub fn head_at_plus(&self, heading: f64) -> bool {
        (heading - self.axis).cos() >= 0.0
    }
    /// The chain from the head, given the tracker's heading θ (towards the head) \[rad\].
    pub fn head_first(&self, heading: f64) -> ChainFit {
        let head_at_plus = self.head_at_plus(heading);
        match (&self.minus, head_at_plus) {
            (_, true) => self.plus.clone(),
            (Some(m), false) => m.clone(),
            (None, false) => {
                let mut c = self.plus.clone();
                c.points.reverse();
                c
            }
        }
    }
}

impl ChainFit {
    /// Link directions θ_k \[rad\], each from the link's tail end towards its head end, for a
    /// chain whose points run from the head.
    pub fn link_angles(&self) -> Vec<f64> {
        self.points
            .windows(2)
            .map(|w| {
                let d = w[0] - w[1];
                d.y.atan2(d.x)
            })
            .collect()
    }
    /// Joint angles φ_j = θ_{j+1} − θ_j in (−π, π] \[rad\], for a chain from the head.
    pub fn joint_angles(&self) -> Vec<f64> {
        let th = self.link_angles();
        th.windows(2).map(|w| wrap(w[1] - w[0])).collect()
    }
}

/// Angle wrapped to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a - t * (a / t).round();
    if r <= -std::f64::consts::PI {
        r + t
    } else {
        r
    }
}

/// Settings of the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct PostureSpec {
    /// The links' lengths, head to tail \[m\].
    pub lengths_m: Vec<f64>,
    /// The widest link \[m\] (what "far from the chain" means).
    pub width_m: f64,
}

impl PostureSpec {
    fn palindromic(&self) -> bool {
        let l = &self.lengths_m;
        (0..l.len()).all(|i| (l[i] - l[l.len() - 1 - i]).abs() <= 1e-9 * l[i].abs().max(1e-9))
    }
}

/// Fit the posture of a blob with centroid `c` and principal axis `axis` \[rad\], and the
/// free-length chain that measures the body ([`BlobPosture::free`]).
/// `None` when there are too few pixels or the fit does not converge to finite values.
pub fn fit(
    pixels: &[PoolPixel],
    c: Vector2<f64>,
    axis: f64,
    spec: &PostureSpec,
) -> Option<BlobPosture> {
    if spec.lengths_m.len() < 2 || pixels.len() < 4 * spec.lengths_m.len() {
        return None;
    }
    let u = Vector2::new(axis.cos(), axis.sin());
    let plus = fit_from(pixels, c, u, &spec.lengths_m, spec.width_m)?;
    let minus = if spec.palindromic() {
        None
    } else {
        Some(fit_from(pixels, c, -u, &spec.lengths_m, spec.width_m)?)
    };
    let free = super::link_lengths::fit_free(pixels, &plus, &spec.lengths_m);
    Some(BlobPosture {
        axis,
        plus,
        minus,
        free,
    })
}

/// The midline of slices across the axis `u` through `c`, from the + end: one point per
/// slice that holds covered area (its weighted mean position).
fn slice_midline(
    pixels: &[PoolPixel],
    c: Vector2<f64>,
    u: Vector2<f64>,
    n_slices: usize,
) -> Vec<Vector2<f64>> {
    let n = Vector2::new(-u.y, u.x);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for px in pixels {
        let s = (px.p - c).dot(&u);
        lo = lo.min(s);
        hi = hi.max(s);
    }
    if hi <= lo {
        return Vec::new();
    }
    let mut acc = vec![(0.0f64, 0.0f64, 0.0f64); n_slices];
    for px in pixels {
        let d = px.p - c;
        let s = d.dot(&u);
        let k = (((hi - s) / (hi - lo)) * n_slices as f64).floor() as usize;
        let a = &mut acc[k.min(n_slices - 1)];
        a.0 += px.w;
        a.1 += px.w * s;
        a.2 += px.w * d.dot(&n);
    }
    let total: f64 = acc.iter().map(|a| a.0).sum();
    acc.iter()
        .filter(|a| a.0 > 0.02 * total / n_slices as f64)
        .map(|a| c + u * (a.1 / a.0) + n * (a.2 / a.0))
        .collect()
}

/// A point at arc length `a` along a polyline, extrapolated beyond its ends.
fn along(poly: &[Vector2<f64>], cum: &[f64], a: f64) -> Vector2<f64> {
    let last = poly.len() - 1;
    let seg = cum.partition_point(|&x| x <= a).clamp(1, last);
    let (p0, p1) = (poly[seg - 1], poly[seg]);
    let len = cum[seg] - cum[seg - 1];
    if len <= 0.0 {
        return p0;
    }
    p0 + (p1 - p0) * ((a - cum[seg - 1]) / len)
}

/// The chain's points from its start and its links' directions.
fn chain_points(p0: Vector2<f64>, beta: &[f64], lengths: &[f64]) -> Vec<Vector2<f64>> {
    let mut pts = Vec::with_capacity(beta.len() + 1);
    pts.push(p0);
    for (b, l) in beta.iter().zip(lengths) {
        let last = *pts.last().unwrap_or(&p0);
        pts.push(last + Vector2::new(b.cos(), b.sin()) * *l);
    }
    pts
}

/// Where a pixel is nearest the chain: segment k (0-based) and the clamped position along it.
#[derive(Clone, Copy)]
pub(crate) enum Nearest {
    /// Perpendicular foot inside segment k.
    Segment(usize),
    /// Vertex m (0..=N) of the chain.
    Vertex(usize),
}

/// The feature of the chain (points `pts`, unit directions `dirs`, `lengths`) nearest `p`,
/// with its squared distance; on a tie the earlier one.
pub(crate) fn nearest(
    p: Vector2<f64>,
    pts: &[Vector2<f64>],
    dirs: &[Vector2<f64>],
    lengths: &[f64],
) -> (Nearest, f64) {
    let mut best = (Nearest::Vertex(0), f64::MAX);
    for k in 0..dirs.len() {
        let r = p - pts[k];
        let t = r.dot(&dirs[k]);
        let (which, d2) = if t <= 0.0 {
            (Nearest::Vertex(k), r.norm_squared())
        } else if t >= lengths[k] {
            (Nearest::Vertex(k + 1), (p - pts[k + 1]).norm_squared())
        } else {
            let perp = r.x * dirs[k].y - r.y * dirs[k].x;
            (Nearest::Segment(k), perp * perp)
        };
        if d2 < best.1 {
            best = (which, d2);
        }
    }
    best
}

/// [`nearest`] for every pixel, in their order: the same features and squared distances (the
/// same arithmetic, the same tie rule), computed link by link over all the pixels rather than
/// pixel by pixel over the links, which lets the compiler keep several pixels in flight (no
/// running minimum carried from link to link within a pixel): about 40 % cheaper on a
/// five-link chain in a microbenchmark (15 against 25 ns a pixel, 2026-12-24).
pub(crate) fn nearest_each(
    pixels: &[PoolPixel],
    pts: &[Vector2<f64>],
    dirs: &[Vector2<f64>],
    lengths: &[f64],
) -> Vec<(Nearest, f64)> {
    debug_assert!(pts.len() > dirs.len() && lengths.len() >= dirs.len());
    let mut best = vec![f64::MAX; pixels.len()];
    // Feature 2k is vertex k, 2k + 1 the inside of link k.
    let mut code = vec![0usize; pixels.len()];
    for (k, (d, &l)) in dirs.iter().zip(lengths).enumerate() {
        let (Some(a), Some(b)) = (pts.get(k), pts.get(k + 1)) else {
            break;
        };
        for ((px, bd), c) in pixels.iter().zip(best.iter_mut()).zip(code.iter_mut()) {
            // All three distances, then a selection the compiler makes without a branch.
            let r = px.p - a;
            let t = r.dot(d);
            let perp = r.x * d.y - r.y * d.x;
            let (r2, q2) = (r.norm_squared(), (px.p - b).norm_squared());
            let before = t <= 0.0;
            let after = !before && t >= l;
            let (side, d2) = if before {
                (0, r2)
            } else if after {
                (2, q2)
            } else {
                (1, perp * perp)
            };
            if d2 < *bd {
                *bd = d2;
                *c = 2 * k + side;
            }
        }
    }
    code.iter()
        .zip(best)
        .map(|(&c, d2)| {
            let which = if c % 2 == 1 {
                Nearest::Segment(c / 2)
            } else {
                Nearest::Vertex(c / 2)
            };
            (which, d2)
        })
        .collect()
}

/// A chain's cost Σ w d² and its Gauss–Newton normal equations JᵀWJ, JᵀWd in the parameters
/// (P₀, β₁…β_N), from one pass over the pixels.
struct Evaluation {
    cost: f64,
    jtj: DMatrix<f64>,
    jtr: DVector<f64>,
}

/// The cost and normal equations of the chain `pts` (directions `beta`, lengths `lengths`).
/// A pixel nearest link k enters through d = n_k·(p − P_k) and s = −u_k·(p − P_k) alone (its
/// row is r_k + s e_{2+k}, r_k the same for the whole link): six weighted sums per link replace
/// an outer product per pixel. The end vertices' pixels, whose rows point each its own way,
/// are added one by one; the outer side of a bend (nearest an interior joint, beyond both
/// links' ends) tells nothing of either link's direction, and a mitre or a housing there pulls
/// the joint outwards: left out of both.
fn evaluate(
    pixels: &[PoolPixel],
    pts: &[Vector2<f64>],
    beta: &[f64],
    lengths: &[f64],
) -> Evaluation {
    let n = lengths.len();
    let m = n + 2;
    let dirs: Vec<Vector2<f64>> = beta
        .iter()
        .map(|b| Vector2::new(b.cos(), b.sin()))
        .collect();
    let normals: Vec<Vector2<f64>> = dirs.iter().map(|d| Vector2::new(-d.y, d.x)).collect();
    let mut jtj = DMatrix::<f64>::zeros(m, m);
    let mut jtr = DVector::<f64>::zeros(m);
    let mut row = vec![0.0; m];
    let mut sums = vec![LinkSums::default(); n];
    let mut cost = 0.0;
    for (px, &(which, d2)) in pixels
        .iter()
        .zip(&nearest_each(pixels, pts, &dirs, lengths))
    {
        match which {
            Nearest::Segment(k) => {
                let rel = px.p - pts[k];
                sums[k].add(px.w, -dirs[k].dot(&rel), normals[k].dot(&rel));
            }
            Nearest::Vertex(v) if v > 0 && v < n => continue,
            Nearest::Vertex(v) => {
                cost += px.w * d2;
                let rel = px.p - pts[v];
                let d = rel.norm();
                if d < 1e-12 {
                    continue;
                }
                let e = rel / d;
                row.iter_mut().for_each(|x| *x = 0.0);
                row[0] = -e.x;
                row[1] = -e.y;
                for j in 0..v {
                    row[2 + j] = -lengths[j] * e.dot(&normals[j]);
                }
                for a in 0..m {
                    if row[a] == 0.0 {
                        continue;
                    }
                    let wa = px.w * row[a];
                    jtr[a] += wa * d;
                    for b in a..m {
                        jtj[(a, b)] += wa * row[b];
                    }
                }
            }
        }
    }
    for a in 0..m {
        for b in 0..a {
            jtj[(a, b)] = jtj[(b, a)];
        }
    }
    let mut r0 = DVector::<f64>::zeros(m);
    for (k, sum) in sums.iter().enumerate() {
        if sum.weight() == 0.0 {
            continue;
        }
        cost += sum.cost();
        r0.fill(0.0);
        r0[0] = -normals[k].x;
        r0[1] = -normals[k].y;
        for j in 0..k {
            r0[2 + j] = -lengths[j] * normals[k].dot(&normals[j]);
        }
        sum.add_to(&r0, 2 + k, &mut jtj, &mut jtr);
    }
    Evaluation { cost, jtj, jtr }
}

/// The weighted sums of one link's pixels that normal equations need when every pixel's row
/// is r_k + s e_k (r_k the same for the whole link, s the pixel's own) and its residual d:
/// Σw, Σws, Σws², Σwd, Σwsd, Σwd² — six numbers per link instead of an outer product per
/// pixel (the fixed-length fit here, the free-length one of `link_lengths`).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkSums([f64; 6]);

/// The moments of weighted pixel centres about a reference point r: Σw, Σw q and Σw q qᵀ
/// (q = p − r, r near the pixels so that nothing cancels). The sums of [`LinkSums`] about any
/// line follow from them ([`LinkSums::of_moments`]): a fit that keeps each pixel's link fixed
/// while it solves evaluates its normal equations without visiting the pixels again.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PixelMoments {
    r: Vector2<f64>,
    w: f64,
    m1: Vector2<f64>,
    /// Σw qx², Σw qx qy, Σw qy².
    m2: [f64; 3],
}

impl PixelMoments {
    pub(crate) fn about(r: Vector2<f64>) -> PixelMoments {
        PixelMoments {
            r,
            w: 0.0,
            m1: Vector2::zeros(),
            m2: [0.0; 3],
        }
    }
    pub(crate) fn add(&mut self, p: Vector2<f64>, w: f64) {
        let q = p - self.r;
        self.w += w;
        self.m1 += q * w;
        self.m2[0] += w * q.x * q.x;
        self.m2[1] += w * q.x * q.y;
        self.m2[2] += w * q.y * q.y;
    }
}

impl LinkSums {
    pub(crate) fn add(&mut self, w: f64, s: f64, d: f64) {
        let a = &mut self.0;
        a[0] += w;
        a[1] += w * s;
        a[2] += w * s * s;
        a[3] += w * d;
        a[4] += w * s * d;
        a[5] += w * d * d;
    }
    /// The sums of pixels given by their moments, with s = −u·(p − start) and d = n·(p − start),
    /// n = (−u_y, u_x): Σw·rel = m1 + wδ and S = Σw·rel relᵀ = m2 + m1δᵀ + δm1ᵀ + wδδᵀ (δ = r −
    /// start), then Σws = −u·Σw·rel, Σwd = n·Σw·rel, Σws² = uᵀSu, Σwsd = −uᵀSn, Σwd² = nᵀSn.
    pub(crate) fn of_moments(m: &PixelMoments, start: Vector2<f64>, u: Vector2<f64>) -> LinkSums {
        let n = Vector2::new(-u.y, u.x);
        let dl = m.r - start;
        let sr = m.m1 + dl * m.w;
        let sxx = m.m2[0] + 2.0 * m.m1.x * dl.x + m.w * dl.x * dl.x;
        let sxy = m.m2[1] + m.m1.x * dl.y + m.m1.y * dl.x + m.w * dl.x * dl.y;
        let syy = m.m2[2] + 2.0 * m.m1.y * dl.y + m.w * dl.y * dl.y;
        let quad = |a: Vector2<f64>, b: Vector2<f64>| {
            a.x * b.x * sxx + (a.x * b.y + a.y * b.x) * sxy + a.y * b.y * syy
        };
        LinkSums([
            m.w,
            -u.dot(&sr),
            quad(u, u),
            n.dot(&sr),
            -quad(u, n),
            quad(n, n).max(0.0),
        ])
    }
    /// Σw.
    pub(crate) fn weight(&self) -> f64 {
        self.0[0]
    }
    /// Σwd², the link's share of the cost.
    pub(crate) fn cost(&self) -> f64 {
        self.0[5]
    }
    /// Add the link's part of JᵀWJ to `a` and of JᵀWd to `g`: rows r0 + s e_`e`.
    pub(crate) fn add_to(
        &self,
        r0: &DVector<f64>,
        e: usize,
        a: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        let [w, ws, wss, wd, wsd, _] = self.0;
        a.ger(w, r0, r0, 1.0);
        for i in 0..r0.len() {
            a[(i, e)] += ws * r0[i];
            a[(e, i)] += ws * r0[i];
        }
        a[(e, e)] += wss;
        g.axpy(wd, r0, 1.0);
        g[e] += wsd;
    }
}

fn fit_from(
    pixels: &[PoolPixel],
    c: Vector2<f64>,
    u: Vector2<f64>,
    lengths: &[f64],
    width: f64,
) -> Option<ChainFit> {
    let n = lengths.len();
    let total_len: f64 = lengths.iter().sum();
    // Start: the slices' midline (four slices per link), the chain centred on it.
    let mid = slice_midline(pixels, c, u, 4 * n);
    let (mut p0, mut beta) = if mid.len() >= 3 {
        let mut cum = vec![0.0];
        for w in mid.windows(2) {
            cum.push(cum[cum.len() - 1] + (w[1] - w[0]).norm());
        }
        // The slices' centres stop half a slice short of the ends.
        let span = cum[cum.len() - 1];
        let a0 = 0.5 * (span - total_len);
        let mut a = a0;
        let mut pts = vec![along(&mid, &cum, a)];
        for l in lengths {
            a += l;
            pts.push(along(&mid, &cum, a));
        }
        let beta: Vec<f64> = pts
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                d.y.atan2(d.x)
            })
            .collect();
        (pts[0], beta)
    } else {
        let b = (-u.y).atan2(-u.x);
        (c + u * (0.5 * total_len), vec![b; n])
    };
    // Re-centre the exact-length chain on the start's centre.
    {
        let pts = chain_points(p0, &beta, lengths);
        let centre_start = (pts[0] + pts[n]) * 0.5;
        let mid_ends = if mid.len() >= 3 {
            (mid[0] + mid[mid.len() - 1]) * 0.5
        } else {
            c
        };
        p0 += mid_ends - centre_start;
    }
    let mut lambda = 1e-3;
    let mut pts = chain_points(p0, &beta, lengths);
    let mut current = evaluate(pixels, &pts, &beta, lengths);
    let mut iterations = 0;
    'iterate: for _ in 0..30 {
        iterations += 1;
        // Levenberg–Marquardt: damp until the cost falls. One pass over the pixels per trial
        // gives its cost and, when it is taken, the next iteration's normal equations.
        let mut solved = false;
        for _ in 0..8 {
            let mut a = current.jtj.clone();
            for i in 0..a.nrows() {
                a[(i, i)] += lambda * current.jtj[(i, i)].max(1e-18);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&current.jtr));
            // Converged: a step below 20 µm (0.01° on a 10 cm link), or one whose linear model
            // lowers the cost by less than 1e-5 of it (Σw(r + Jδ)² = cost + 2 JᵀWr·δ + δᵀJᵀWJδ),
            // is not worth a pass over the pixels.
            let step_norm = delta[0].abs().max(delta[1].abs())
                + (2..delta.len()).map(|i| delta[i].abs()).fold(0.0, f64::max) * total_len;
            let predicted = -2.0 * current.jtr.dot(&delta) - (&current.jtj * &delta).dot(&delta);
            if !solved && (step_norm < 2e-5 || predicted < 1e-5 * current.cost) {
                break 'iterate;
            }
            solved = true;
            let np0 = p0 + Vector2::new(delta[0], delta[1]);
            let nbeta: Vec<f64> = beta
                .iter()
                .enumerate()
                .map(|(i, b)| b + delta[2 + i])
                .collect();
            let npts = chain_points(np0, &nbeta, lengths);
            let next = evaluate(pixels, &npts, &nbeta, lengths);
            if next.cost.is_finite() && next.cost <= current.cost {
                let gain = (current.cost - next.cost) / current.cost.max(1e-300);
                p0 = np0;
                beta = nbeta;
                pts = npts;
                current = next;
                lambda = (lambda * 0.3).max(1e-7);
                // Converged: the cost no longer falls by 1e-5 of itself.
                if gain < 1e-5 {
                    break 'iterate;
                }
                continue 'iterate;
            }
            lambda *= 10.0;
        }
        // No trial lowered the cost.
        break;
    }
    if !pts.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
        return None;
    }
    // Quality: RMS distance, the share far from the chain, the silhouette's length.
    let dirs: Vec<Vector2<f64>> = beta
        .iter()
        .map(|b| Vector2::new(b.cos(), b.sin()))
        .collect();
    let (mut wsum, mut far) = (0.0, 0.0);
    let (mut before, mut beyond) = (0.0f64, 0.0f64);
    for (px, &(which, d2)) in pixels
        .iter()
        .zip(&nearest_each(pixels, &pts, &dirs, lengths))
    {
        wsum += px.w;
        if d2 > width * width {
            far += px.w;
        }
        // How far the half-covered pixels reach past the chain's two ends, along the end links.
        if px.cover < 0.5 {
            continue;
        }
        match which {
            Nearest::Vertex(0) => before = before.max(-(px.p - pts[0]).dot(&dirs[0])),
            Nearest::Vertex(v) if v == n => beyond = beyond.max((px.p - pts[n]).dot(&dirs[n - 1])),
            _ => {}
        }
    }
    if wsum <= 0.0 {
        return None;
    }
    Some(ChainFit {
        points: pts,
        rms_m: (current.cost / wsum).sqrt(),
        outside_share: far / wsum,
        length_m: total_len + before.max(0.0) + beyond.max(0.0),
        iterations,
    })
}

/// Rasterised chains for the tests of the posture and of the measured body.
#[cfg(test)]
pub(crate) mod testing {
    use super::PoolPixel;
    use nalgebra::Vector2;

    /// Pixels of a chain of rectangles (half-covered edge pixels included) on a fine grid.
    pub fn raster(pts: &[Vector2<f64>], width: f64, h: f64) -> Vec<PoolPixel> {
        let (mut lo, mut hi) = (
            Vector2::new(f64::MAX, f64::MAX),
            Vector2::new(f64::MIN, f64::MIN),
        );
        for p in pts {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        lo -= Vector2::new(width, width);
        hi += Vector2::new(width, width);
        let mut out = Vec::new();
        let sub = 4;
        let mut y = lo.y;
        while y < hi.y {
            let mut x = lo.x;
            while x < hi.x {
                let mut cov = 0.0;
                for i in 0..sub {
                    for j in 0..sub {
                        let q = Vector2::new(
                            x + (i as f64 + 0.5 - sub as f64 / 2.0) * h / sub as f64,
                            y + (j as f64 + 0.5 - sub as f64 / 2.0) * h / sub as f64,
                        );
                        let inside = pts.windows(2).any(|w| {
                            let d = w[1] - w[0];
                            let l = d.norm();
                            let u = d / l;
                            let r = q - w[0];
                            let t = r.dot(&u);
                            let s = r.x * u.y - r.y * u.x;
                            (0.0..l).contains(&t) && s.abs() < width / 2.0
                        });
                        if inside {
                            cov += 1.0;
                        }
                    }
                }
                if cov > 0.0 {
                    out.push(PoolPixel {
                        p: Vector2::new(x, y),
                        cover: cov / (sub * sub) as f64,
                        w: cov / (sub * sub) as f64 * h * h,
                    });
                }
                x += h;
            }
            y += h;
        }
        out
    }

    /// Pixels of a chain's mitred outline (each link a rectangle, neighbours' side edges
    /// joined at their intersections, as the renderer draws a body), on a grid of pixel `h`,
    /// with the coverage the fine stage reports for a covered fraction f: clamp(2f − ½).
    pub fn raster_mitred(pts: &[Vector2<f64>], width: f64, h: f64) -> Vec<PoolPixel> {
        let hw = 0.5 * width;
        let n = pts.len() - 1;
        let dir = |k: usize| (pts[k + 1] - pts[k]).normalize();
        let nrm = |k: usize| Vector2::new(-dir(k).y, dir(k).x);
        let side = |s: f64| -> Vec<Vector2<f64>> {
            let mut out = vec![pts[0] + nrm(0) * s * hw];
            for k in 0..n - 1 {
                let (p, u) = (pts[k + 1] + nrm(k) * s * hw, dir(k));
                let (q, v) = (pts[k + 1] + nrm(k + 1) * s * hw, dir(k + 1));
                let den = u.perp(&v);
                out.push(if den.abs() < 1e-12 {
                    p
                } else {
                    p + u * ((q - p).perp(&v) / den)
                });
            }
            out.push(pts[n] + nrm(n - 1) * s * hw);
            out
        };
        let mut poly = side(1.0);
        poly.extend(side(-1.0).into_iter().rev());
        let inside = |q: Vector2<f64>| {
            let mut c = false;
            for i in 0..poly.len() {
                let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                if (a.y > q.y) != (b.y > q.y) && q.x < a.x + (q.y - a.y) / (b.y - a.y) * (b.x - a.x)
                {
                    c = !c;
                }
            }
            c
        };
        let (mut lo, mut hi) = (poly[0], poly[0]);
        for p in &poly {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let sub = 6;
        let mut out = Vec::new();
        let mut y = (lo.y / h).floor() * h;
        while y < hi.y + h {
            let mut x = (lo.x / h).floor() * h;
            while x < hi.x + h {
                let mut cov = 0;
                for i in 0..sub {
                    for j in 0..sub {
                        let q = Vector2::new(
                            x + (i as f64 + 0.5 - sub as f64 / 2.0) * h / sub as f64,
                            y + (j as f64 + 0.5 - sub as f64 / 2.0) * h / sub as f64,
                        );
                        cov += inside(q) as usize;
                    }
                }
                let c = (2.0 * cov as f64 / (sub * sub) as f64 - 0.5).clamp(0.0, 1.0);
                if c > 0.0 {
                    out.push(PoolPixel {
                        p: Vector2::new(x, y),
                        cover: c,
                        w: c * h * h,
                    });
                }
                x += h;
            }
            y += h;
        }
        out
    }

    pub fn chain(head: Vector2<f64>, theta_head: f64, phi: &[f64], l: f64) -> Vec<Vector2<f64>> {
        chain_of(head, theta_head, phi, &vec![l; phi.len() + 1])
    }

    /// The chain's points from the head with the links' lengths head to tail.
    pub fn chain_of(
        head: Vector2<f64>,
        theta_head: f64,
        phi: &[f64],
        lengths: &[f64],
    ) -> Vec<Vector2<f64>> {
        // Links from the head: θ_1 = theta_head, θ_{j+1} = θ_j + φ_j; walking tailwards is −θ.
        let mut th = theta_head;
        let mut pts = vec![head];
        for k in 0..=phi.len() {
            if k > 0 {
                th += phi[k - 1];
            }
            let last = pts[pts.len() - 1];
            pts.push(last - Vector2::new(th.cos(), th.sin()) * lengths[k]);
        }
        pts
    }

    pub fn moments_of(px: &[PoolPixel]) -> (Vector2<f64>, f64) {
        let a: f64 = px.iter().map(|p| p.w).sum();
        let c = px.iter().fold(Vector2::zeros(), |s, p| s + p.p * p.w) / a;
        let (mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0);
        for p in px {
            let d = p.p - c;
            xx += p.w * d.x * d.x;
            yy += p.w * d.y * d.y;
            xy += p.w * d.x * d.y;
        }
        (c, 0.5 * (2.0 * xy).atan2(xx - yy))
    }
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;

    /// The sums of a link's pixels from their moments equal the sums added pixel by pixel,
    /// for a line through another point in another direction than the moments' reference.
    #[test]
    fn link_sums_from_moments_equal_the_direct_sums() {
        let pixels: Vec<(Vector2<f64>, f64)> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.731;
                (
                    Vector2::new(
                        1.2 + 0.05 * a.sin() + 0.001 * i as f64,
                        0.7 + 0.01 * (3.0 * a).cos(),
                    ),
                    0.2 + 0.8 * ((7.0 * a).sin()).abs(),
                )
            })
            .collect();
        let mut m = PixelMoments::about(Vector2::new(1.21, 0.69));
        let (start, beta) = (Vector2::new(1.13, 0.74), 0.4f64);
        let u = Vector2::new(beta.cos(), beta.sin());
        let n = Vector2::new(-u.y, u.x);
        let mut direct = LinkSums::default();
        for &(p, w) in &pixels {
            m.add(p, w);
            direct.add(w, -u.dot(&(p - start)), n.dot(&(p - start)));
        }
        let moments = LinkSums::of_moments(&m, start, u);
        for (a, b) in direct.0.iter().zip(moments.0.iter()) {
            assert!((a - b).abs() <= 1e-12 * a.abs().max(1e-3), "{a} vs {b}");
        }
        // Not a copy of the direct sums: another line gives other sums.
        let other = LinkSums::of_moments(&m, start, Vector2::new(0.0, 1.0));
        assert!((other.0[5] - direct.0[5]).abs() > 1e-4);
    }

    /// The link-by-link pass gives every pixel the feature and squared distance of the
    /// pixel-by-pixel one, bit for bit: random chains, pixels around them, on the vertices and
    /// near the bisectors of the bends (nearly equidistant from two links); the exact ties are
    /// the vertices, and the two ends of a zero-length link (the earlier one wins).
    #[test]
    fn nearest_each_is_nearest_for_every_pixel() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for links in 1..=7 {
            for _ in 0..20 {
                let lengths: Vec<f64> = (0..links)
                    .map(|i| {
                        if links > 2 && i == 1 && rng.random_range(0..4) == 0 {
                            0.0
                        } else {
                            rng.random_range(0.02..0.15)
                        }
                    })
                    .collect();
                let beta: Vec<f64> = (0..links).map(|_| rng.random_range(-3.2..3.2)).collect();
                let pts = chain_points(Vector2::new(0.1, -0.2), &beta, &lengths);
                let dirs: Vec<Vector2<f64>> = beta
                    .iter()
                    .map(|b| Vector2::new(b.cos(), b.sin()))
                    .collect();
                let mut pixels: Vec<PoolPixel> = (0..300)
                    .map(|_| PoolPixel {
                        p: Vector2::new(rng.random_range(-0.8..0.9), rng.random_range(-0.9..0.7)),
                        cover: 1.0,
                        w: 1.0,
                    })
                    .collect();
                for (k, q) in pts.iter().enumerate() {
                    pixels.push(PoolPixel {
                        p: *q,
                        cover: 1.0,
                        w: 1.0,
                    });
                    if k > 0 && k < links {
                        // Near the bisector of the bend at joint k: nearly equidistant from
                        // the two links.
                        let n = (dirs[k] - dirs[k - 1]).normalize();
                        pixels.push(PoolPixel {
                            p: q + n * 0.01,
                            cover: 1.0,
                            w: 1.0,
                        });
                    }
                }
                let each = nearest_each(&pixels, &pts, &dirs, &lengths);
                assert_eq!(each.len(), pixels.len());
                for (px, (which, d2)) in pixels.iter().zip(each) {
                    let (want, want_d2) = nearest(px.p, &pts, &dirs, &lengths);
                    assert_eq!(d2.to_bits(), want_d2.to_bits());
                    let code = |w: Nearest| match w {
                        Nearest::Segment(k) => 2 * k + 1,
                        Nearest::Vertex(v) => 2 * v,
                    };
                    assert_eq!(code(which), code(want), "{px:?}");
                }
            }
        }
        assert!(nearest_each(&[], &[Vector2::zeros()], &[], &[]).is_empty());
    }

    /// A bent chain of rectangles rasterised at 4.7 mm pixels (the practice footage's scale):
    /// the fitted joint angles are the drawn ones within 1.5°, from either end.
    #[test]
    fn fits_a_bent_chain_of_rectangles() {
        let spec = PostureSpec {
            lengths_m: vec![0.1; 5],
            width_m: 0.04,
        };
        for (phi, th) in [
            (vec![0.5, 0.45, 0.0, -0.45], 0.3),
            (vec![-0.6, 0.2, 0.6, 0.3], 2.0),
            (vec![0.7, 0.7, 0.7, 0.7], -1.0),
            (vec![0.0; 4], 0.0),
        ] {
            let pts = chain(Vector2::new(1.0, 1.0), th, &phi, 0.1);
            let px = raster(&pts, 0.04, 0.0047);
            let (c, axis) = moments_of(&px);
            let fit = fit(&px, c, axis, &spec).expect("a fit");
            let heading = th; // towards the head, roughly
            let got = fit.head_first(heading).joint_angles();
            for (g, w) in got.iter().zip(&phi) {
                assert!(
                    (g - w).abs() < 1.5f64.to_radians(),
                    "{got:?} vs {phi:?} (rms {})",
                    fit.plus.rms_m
                );
            }
            assert!(fit.plus.outside_share < 0.01);
            assert!(
                (fit.plus.length_m - 0.5).abs() < 0.015,
                "{}",
                fit.plus.length_m
            );
        }
    }

    #[test]
    fn reversing_a_chain_maps_joint_angles_as_the_practice_numbering_does() {
        let c = ChainFit {
            points: chain(Vector2::zeros(), 0.0, &[0.1, 0.2, 0.3, 0.4], 0.1),
            rms_m: 0.0,
            outside_share: 0.0,
            length_m: 0.5,
            iterations: 0,
        };
        let phi = c.joint_angles();
        let mut r = c.clone();
        r.points.reverse();
        let rev = r.joint_angles();
        for j in 0..4 {
            assert!((phi[j] - [0.1, 0.2, 0.3, 0.4][j]).abs() < 1e-12);
            assert!((rev[j] + phi[3 - j]).abs() < 1e-12);
        }
    }
}
