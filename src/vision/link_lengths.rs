//! The body measured from the video: each link's length (and equivalent width) from the
//! silhouettes of all frames, with intervals, and the posture re-fitted with those lengths.
//! Pure Rust on pool pixels; no OpenCV, no fluid model.
//!
//! **One frame** ([`fit_free`]): the chain of [`super::posture`] with its interior links'
//! lengths free. It is parametrised by its first joint J (the joint between link 0 and link 1
//! counted from the chain's start end), the links' directions β₀…β_{N−1} and the interior
//! lengths L₁…L_{N−2}; link 0 runs from J − L₀u₀ to J, link k ≥ 1 from
//! P_k = J + Σ_{1≤j<k} L_j u_j onwards. The cost is Σ w d² over the pixels whose nearest
//! point of the chain lies inside a link (the perpendicular distance); pixels beyond an end
//! or on the outer side of a bend are left out, so that neither end's length can pull a
//! joint: the joints are located by the bends alone (a straight frame says nothing of
//! where its interior joints are, and its information matrix says so). The two end links'
//! lengths are measured apart, as the reach of the covered pixels past the end joint along
//! the end link (each pixel's centre moved by (f − ½) of its size towards the edge it straddles, f its
//! covered fraction: exact for an edge across the link and the pixel grid), alternated with the Gauss–Newton solve
//! three times. At the optimum the frame keeps, for its interior lengths, the reduced
//! information S = A_LL − A_Lp A_pp⁻¹ A_pL (the pose p = (J, β) eliminated, A = JᵀWJ: the
//! Schur complement) and the pose's sensitivity G = −A_pp⁻¹ A_pL, so that the posture at
//! any other lengths is p + G ΔL to first order without the pixels.
//!
//! **All frames** ([`measure`]): each frame's lengths turned head first by the track's
//! heading; interior lengths combined by their information, L̂ = (Σ S_f)⁻¹ Σ S_f L_f; end
//! lengths weighted by how well the frame locates the joint next to the end (sin² of its bend),
//! widths as means over frames. Intervals from the frames' scatter, not from the
//! pixel count: a clustered sandwich over blocks of consecutive frames (a tracker's error is
//! correlated over a few frames, so blocks of about a second are the independent units),
//! with a Student-t quantile for the number of blocks; and, in quadrature, the reading's own
//! resolution, which no averaging removes (half a pixel, for an end's reach as for a joint located
//! by two axes).

use super::posture::{
    nearest, nearest_each, BlobPosture, ChainFit, LinkSums, Nearest, PixelMoments, PoolPixel,
};
use super::track::{FrameObs, Status, Track};
use nalgebra::{DMatrix, DVector, Vector2};
use serde::{Deserialize, Serialize};

/// One frame's chain with free lengths, from the start (+) end of its blob.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkFit {
    /// Every link's length from the chain's start end \[m\] (interior ones fitted, the two end
    /// links measured by the silhouette's reach).
    pub lengths_m: Vec<f64>,
    /// Each link's equivalent width √12 · RMS perpendicular distance of its pixels \[m\]
    /// (a rectangle's width; NaN for a link without pixels).
    pub widths_m: Vec<f64>,
    /// The pose at `lengths_m`: J (x, y) \[m\], then β₀…β_{N−1} \[rad\].
    pub pose: Vec<f64>,
    /// Reduced information of the interior lengths L₁…L_{N−2} \[m⁻²·m²\] ((N−2)²).
    pub info: DMatrix<f64>,
    /// d pose / d interior lengths ((N + 2) × (N − 2)).
    pub sens: DMatrix<f64>,
    /// Coverage-weighted RMS perpendicular distance \[m\].
    pub rms_m: f64,
    /// The pixels' median size in the pool \[m\] (the resolution the lengths are read at).
    pub pixel_m: f64,
}

impl LinkFit {
    /// The chain from the start end with the links' lengths `lengths` (from the start end):
    /// the pose moved by its sensitivity to the interior lengths' change.
    pub fn chain_at(&self, lengths: &[f64], template: &ChainFit) -> ChainFit {
        let n = self.lengths_m.len();
        let mut pose = DVector::from_column_slice(&self.pose);
        if n > 2 {
            let dl =
                DVector::from_iterator(n - 2, (1..n - 1).map(|k| lengths[k] - self.lengths_m[k]));
            pose += &self.sens * dl;
        }
        let points = points_of(&pose.as_slice()[..2], &pose.as_slice()[2..], lengths);
        ChainFit {
            points,
            rms_m: template.rms_m,
            outside_share: template.outside_share,
            length_m: lengths.iter().sum(),
            iterations: template.iterations,
        }
    }
}

fn unit(b: f64) -> Vector2<f64> {
    Vector2::new(b.cos(), b.sin())
}

/// The chain's N + 1 points from J, the directions and all lengths.
fn points_of(j: &[f64], beta: &[f64], lengths: &[f64]) -> Vec<Vector2<f64>> {
    let jp = Vector2::new(j[0], j[1]);
    let mut pts = vec![jp - unit(beta[0]) * lengths[0], jp];
    for k in 1..beta.len() {
        let last = pts[pts.len() - 1];
        pts.push(last + unit(beta[k]) * lengths[k]);
    }
    pts
}

struct Normal {
    a: DMatrix<f64>,
    g: DVector<f64>,
    cost: f64,
    wsum: f64,
    per_link: Vec<(f64, f64)>,
}

/// Each pixel's link — the one whose inside is nearest it; a pixel nearest a joint or an end is
/// left out — kept as each link's pixel moments (about its midpoint): what [`normal`] needs.
fn assignment(pixels: &[PoolPixel], x: &[f64], lengths: &[f64]) -> Vec<PixelMoments> {
    let n = lengths.len();
    let beta = &x[2..2 + n];
    let pts = points_of(&x[..2], beta, lengths);
    let dirs: Vec<Vector2<f64>> = beta.iter().map(|b| unit(*b)).collect();
    let mut links: Vec<PixelMoments> = pts
        .windows(2)
        .map(|w| PixelMoments::about((w[0] + w[1]) * 0.5))
        .collect();
    for (px, near) in pixels
        .iter()
        .zip(nearest_each(pixels, &pts, &dirs, lengths))
    {
        if let (Nearest::Segment(k), _) = near {
            links[k].add(px.p, px.w);
        }
    }
    links
}

/// Normal equations of the perpendicular distances at (J, β, interior L), each pixel to the
/// line of the link `assign` gives it (fixed during a Gauss–Newton solve, redone between
/// solves, as in ICP: the cost is then smooth in the parameters). From the links' pixel
/// moments alone: no pass over the pixels.
///
/// `prior` = (the model's lengths, the start's J, μ): a weak pull μ (L − L_model)² on each
/// interior length and μ |J − J₀|² on the first joint, so that what the frame does not
/// locate (a straight joint slides along the body, a straight chain along itself) stays
/// where it was instead of wandering; the information the frame reports leaves it out.
fn normal(
    x: &[f64],
    lengths: &[f64],
    assign: &[PixelMoments],
    prior: Option<(&[f64], Vector2<f64>, f64)>,
) -> Normal {
    let n = lengths.len();
    let m = 2 + n + n.saturating_sub(2);
    let beta = &x[2..2 + n];
    let pts = points_of(&x[..2], beta, lengths);
    let dirs: Vec<Vector2<f64>> = beta.iter().map(|b| unit(*b)).collect();
    let normals: Vec<Vector2<f64>> = dirs.iter().map(|d| Vector2::new(-d.y, d.x)).collect();
    // A pixel on link k enters through its perpendicular distance d = n_k·(p − P_k) and
    // s = −u_k·(p − P_k) alone: its Jacobian row is r_k + s e_{2+k}, with r_k the same for
    // every pixel of the link. So the normal equations need only six weighted sums per link
    // (Σw, Σws, Σws², Σwd, Σwsd, Σwd²), not an outer product per pixel; and those follow
    // from the link's pixel moments.
    let sums: Vec<LinkSums> = assign
        .iter()
        .enumerate()
        .map(|(k, m)| LinkSums::of_moments(m, if k == 0 { pts[1] } else { pts[k] }, dirs[k]))
        .collect();
    let mut a = DMatrix::zeros(m, m);
    let mut g = DVector::zeros(m);
    let (mut cost, mut wsum) = (0.0, 0.0);
    let mut per_link = vec![(0.0, 0.0); n];
    let mut r0 = DVector::<f64>::zeros(m);
    for (k, sum) in sums.iter().enumerate() {
        if sum.weight() == 0.0 {
            continue;
        }
        r0.fill(0.0);
        r0[0] = -normals[k].x;
        r0[1] = -normals[k].y;
        for j in 1..k {
            r0[2 + j] = -lengths[j] * normals[k].dot(&normals[j]);
            if j < n - 1 {
                r0[2 + n + j - 1] = -normals[k].dot(&dirs[j]);
            }
        }
        sum.add_to(&r0, 2 + k, &mut a, &mut g);
        cost += sum.cost();
        wsum += sum.weight();
        per_link[k] = (sum.cost(), sum.weight());
    }
    if let Some((model, j0, mu)) = prior {
        let np = 2 + n;
        for (i, d) in [x[0] - j0.x, x[1] - j0.y].into_iter().enumerate() {
            a[(i, i)] += mu;
            g[i] += mu * d;
            cost += mu * d * d;
        }
        for k in 1..n.saturating_sub(1) {
            let d = lengths[k] - model[k];
            a[(np + k - 1, np + k - 1)] += mu;
            g[np + k - 1] += mu * d;
            cost += mu * d * d;
        }
    }
    Normal {
        a,
        g,
        cost,
        wsum,
        per_link,
    }
}

/// Least coverage of a pixel that counts for an end's reach: below it a pixel's coverage is
/// mostly the floor's noise, and the largest reach would be the noisiest pixel's.
const REACH_MIN_COVER: f64 = 0.25;

/// How far the covered pixels reach past the joint `from` along `dir` \[m\], among the pixels
/// nearest the end link `link` or beyond the end vertex `end`.
fn reach(
    pixels: &[PoolPixel],
    pts: &[Vector2<f64>],
    dirs: &[Vector2<f64>],
    link: usize,
    end: usize,
    from: Vector2<f64>,
    dir: Vector2<f64>,
) -> Option<f64> {
    let lens: Vec<f64> = pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let mut best: Option<f64> = None;
    for px in pixels {
        if px.cover < REACH_MIN_COVER {
            continue;
        }
        let on_end = match nearest(px.p, pts, dirs, &lens).0 {
            Nearest::Segment(k) => k == link,
            Nearest::Vertex(v) => v == end,
        };
        if !on_end {
            continue;
        }
        // The fine stage's coverage is 2f − ½ of the pixel's covered fraction f (its darkness
        // ramp, `detect`), clamped: an edge through the pixel's centre (f = ½) has coverage
        // ½, and the edge lies (f − ½) of a pixel beyond the centre.
        let h = (px.w / px.cover).sqrt();
        let f = 0.5 * (px.cover + 0.5);
        let s = (px.p - from).dot(&dir) + (f - 0.5) * h;
        best = Some(best.map_or(s, |b: f64| b.max(s)));
    }
    best
}

/// The weak pull of each interior length towards the model's, per unit of covered area
/// [m⁻²·m²/m²]: a bent joint's information is about 0.05 × the area (a link's share of it
/// times sin² of the bend), so the pull moves a located joint by ~0.2 % of its difference
/// from the model (and the first joint, which only a straight chain leaves free, by as
/// little).
const PRIOR_WEIGHT: f64 = 1e-4;

/// Rounds of the end links' reach, of pixel assignment within each, of Gauss–Newton steps
/// within each assignment: the fit starts from the fixed-length chain, already close (more
/// rounds changed no practice link by 0.1 mm and made the posture stage several times
/// slower: `benches/vision.rs`).
const OUTER: usize = 2;
const ICP: usize = 4;
const INNER: usize = 5;

/// The chain with free lengths, started from the fixed-length chain `start` (from its start
/// end) with the model's `lengths`. `None` when the fit fails or a length leaves
/// [0.3, 3] × the model's.
pub fn fit_free(pixels: &[PoolPixel], start: &ChainFit, model: &[f64]) -> Option<LinkFit> {
    let n = model.len();
    if n < 2 || start.points.len() != n + 1 {
        return None;
    }
    let beta: Vec<f64> = start
        .points
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            d.y.atan2(d.x)
        })
        .collect();
    let mut lengths = model.to_vec();
    let mut x: Vec<f64> = vec![start.points[1].x, start.points[1].y];
    x.extend(&beta);
    x.extend(&model[1..n - 1]);
    let m = x.len();
    let np = 2 + n;
    let area: f64 = pixels.iter().map(|p| p.w).sum();
    let prior = Some((model, start.points[1], PRIOR_WEIGHT * area));
    let mut lambda = 1e-3;
    for _outer in 0..OUTER {
        for _icp in 0..ICP {
            for k in 1..n - 1 {
                lengths[k] = x[np + k - 1];
            }
            let assign = assignment(pixels, &x, &lengths);
            let mut cur = normal(&x, &lengths, &assign, prior);
            let mut moved = 0.0f64;
            for _ in 0..INNER {
                let mut accepted = false;
                let mut step = 0.0;
                for _ in 0..8 {
                    let mut a = cur.a.clone();
                    for i in 0..m {
                        a[(i, i)] += lambda * cur.a[(i, i)].max(1e-18) + 1e-18;
                    }
                    let Some(ch) = a.cholesky() else {
                        lambda *= 10.0;
                        continue;
                    };
                    let dx = ch.solve(&(-&cur.g));
                    let nx: Vec<f64> = x.iter().zip(dx.iter()).map(|(a, b)| a + b).collect();
                    let mut nl = lengths.clone();
                    for k in 1..n - 1 {
                        nl[k] = nx[np + k - 1];
                    }
                    if nl
                        .iter()
                        .zip(model)
                        .any(|(l, m0)| !(*l > 0.3 * m0 && *l < 3.0 * m0))
                    {
                        lambda *= 10.0;
                        continue;
                    }
                    let next = normal(&nx, &nl, &assign, prior);
                    if next.cost.is_finite() && next.cost <= cur.cost {
                        step = dx.iter().fold(0.0f64, |s, v| s.max(v.abs()));
                        x = nx;
                        lengths = nl;
                        cur = next;
                        lambda = (lambda * 0.3).max(1e-7);
                        accepted = true;
                        break;
                    }
                    lambda *= 10.0;
                }
                moved = moved.max(step);
                if !accepted || step < 1e-6 {
                    break;
                }
            }
            // The assignment is settled when a solve hardly moves the chain (10 µm, 10 µrad:
            // a fiftieth of the practice footage's pixel).
            if moved < 1e-5 {
                break;
            }
        }
        // The end links' lengths from the silhouette's reach.
        let pts = points_of(&x[..2], &x[2..np], &lengths);
        let dirs: Vec<Vector2<f64>> = x[2..np].iter().map(|b| unit(*b)).collect();
        let l0 = reach(pixels, &pts, &dirs, 0, 0, pts[1], -dirs[0])?;
        let ln = reach(pixels, &pts, &dirs, n - 1, n, pts[n - 1], dirs[n - 1])?;
        lengths[0] = l0;
        lengths[n - 1] = ln;
        if lengths
            .iter()
            .zip(model)
            .any(|(l, m0)| !(*l > 0.3 * m0 && *l < 3.0 * m0))
        {
            return None;
        }
    }
    let fin = normal(&x, &lengths, &assignment(pixels, &x, &lengths), None);
    if fin.wsum <= 0.0 || !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    // Eliminate the pose: reduced information and sensitivity of the interior lengths.
    let ni = n - 2;
    let app = fin.a.view((0, 0), (np, np)).into_owned();
    let apl = fin.a.view((0, np), (np, ni)).into_owned();
    let all = fin.a.view((np, np), (ni, ni)).into_owned();
    // A pseudo-inverse: a straight chain can slide along itself (its pose has a direction
    // no pixel sees, and which no length's column sees either).
    let scale = app.diagonal().max().max(1e-300);
    let pinv = app.pseudo_inverse(1e-10 * scale).ok()?;
    let sens = -(&pinv * &apl);
    let info = &all + apl.transpose() * &sens;
    let widths = fin
        .per_link
        .iter()
        .map(|(s, w)| {
            if *w > 0.0 {
                (12.0 * s / w).sqrt()
            } else {
                f64::NAN
            }
        })
        .collect();
    Some(LinkFit {
        lengths_m: lengths,
        widths_m: widths,
        pose: x[..np].to_vec(),
        info: (info.clone() + info.transpose()) * 0.5,
        sens,
        rms_m: (fin.cost / fin.wsum).sqrt(),
        pixel_m: {
            let mut h: Vec<f64> = pixels
                .iter()
                .filter(|p| p.cover > 0.0)
                .map(|p| (p.w / p.cover).sqrt())
                .collect();
            h.sort_by(f64::total_cmp);
            h.get(h.len() / 2).copied().unwrap_or(f64::NAN)
        },
    })
}

/// The body as the video measured it, head to tail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyMeasurement {
    /// Each link's length, head to tail \[m\].
    pub link_lengths_m: Vec<f64>,
    /// Their 95 % intervals \[m\] (`[lo, hi]` per link).
    pub link_lengths_ci95: Vec<[f64; 2]>,
    /// Each link's equivalent width (√12 × RMS distance of its pixels from its axis: a
    /// rectangle's width; blur widens it by about a pixel) \[m\].
    pub link_widths_m: Vec<f64>,
    /// The model file's lengths, head to tail \[m\].
    pub model_link_lengths_m: Vec<f64>,
    /// Frames measured, and the blocks of consecutive frames the intervals treat as
    /// independent.
    pub frames: usize,
    pub blocks: usize,
    /// How: "free-length chain fits, interior lengths by information, ends by reach;
    /// intervals by a clustered sandwich over blocks of frames (Student t) and the reading's
    /// resolution (½ pixel) in quadrature".
    pub method: String,
    /// Whether the posture was re-fitted with these lengths (a model length outside its
    /// interval).
    pub posture_refit: bool,
}

impl BodyMeasurement {
    /// Links whose model length lies outside the measured interval.
    pub fn differing_links(&self) -> Vec<usize> {
        (0..self.link_lengths_m.len())
            .filter(|&k| {
                let [lo, hi] = self.link_lengths_ci95[k];
                let m = self.model_link_lengths_m[k];
                m < lo || m > hi
            })
            .collect()
    }
}

/// Two-sided 95 % quantile of Student's t with `nu` degrees of freedom (a table to ν = 10,
/// beyond it the Cornish–Fisher expansion about the normal's 1.96, within 0.1 %).
pub fn t975(nu: usize) -> f64 {
    let z: f64 = 1.959_964;
    let v = nu.max(1) as f64;
    const TABLE: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    if nu <= TABLE.len() {
        return TABLE[nu.max(1) - 1];
    }
    z + (z.powi(3) + z) / (4.0 * v)
        + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / (384.0 * v.powi(3))
}

/// Blocks of consecutive frames treated as independent: about a second each.
pub const BLOCK_S: f64 = 1.0;
/// Fewest frames with a free-length fit for a measurement.
pub const MIN_FRAMES: usize = 20;

/// One frame's reading of the body, head first.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLengths {
    /// \[s\]
    pub t: f64,
    /// Links' lengths, head to tail \[m\].
    pub lengths_m: Vec<f64>,
    /// Links' equivalent widths, head to tail \[m\].
    pub widths_m: Vec<f64>,
    /// Reduced information of the interior lengths, head first.
    pub info: DMatrix<f64>,
    /// \[m\]
    pub pixel_m: f64,
    /// How well the frame locates the joint next to each end, head and tail: sin² of its
    /// bend (a straight joint slides along the body, and the end's reach with it).
    pub end_weights: [f64; 2],
}

impl FrameLengths {
    fn of(free: &LinkFit, head_at_plus: bool, t: f64) -> FrameLengths {
        let (mut l, mut w, mut s) = (
            free.lengths_m.clone(),
            free.widths_m.clone(),
            free.info.clone(),
        );
        let beta = &free.pose[2..];
        let n = beta.len();
        let bend = |k: usize| (beta[k + 1] - beta[k]).sin().powi(2);
        let mut end_weights = [bend(0), bend(n - 2)];
        if !head_at_plus {
            l.reverse();
            w.reverse();
            let k = s.nrows();
            s = DMatrix::from_fn(k, k, |a, b| free.info[(k - 1 - a, k - 1 - b)]);
            end_weights.reverse();
        }
        FrameLengths {
            t,
            lengths_m: l,
            widths_m: w,
            info: s,
            pixel_m: free.pixel_m,
            end_weights,
        }
    }
}

/// Each `ok` frame's free-length fit of the chosen blob, turned head first by the track's
/// heading.
pub fn frame_lengths(frames: &[FrameObs], track: &Track) -> Vec<FrameLengths> {
    let by_frame: std::collections::HashMap<usize, &FrameObs> =
        frames.iter().map(|f| (f.frame, f)).collect();
    let mut out = Vec::new();
    for r in &track.rows {
        if r.status != Status::Ok {
            continue;
        }
        let (Some(pose), Some(i)) = (r.pose, r.chosen) else {
            continue;
        };
        let Some(bp) = by_frame
            .get(&r.frame)
            .and_then(|f| f.candidates.get(i))
            .and_then(|c| c.posture.as_ref())
        else {
            continue;
        };
        let Some(free) = &bp.free else {
            continue;
        };
        if bp.plus.outside_share > super::posture_track::MAX_OUTSIDE_SHARE {
            continue;
        }
        out.push(FrameLengths::of(free, bp.head_at_plus(pose[2]), r.t));
    }
    out
}

/// The body measured over a track ([`frame_lengths`], [`combine`]).
pub fn measure(frames: &[FrameObs], track: &Track, model: &[f64]) -> Option<BodyMeasurement> {
    combine(&frame_lengths(frames, track), model)
}

/// The frames' readings combined: `None` with fewer than [`MIN_FRAMES`] frames, fewer than
/// 4 blocks, or lengths of another count than the model's.
pub fn combine(frames: &[FrameLengths], model: &[f64]) -> Option<BodyMeasurement> {
    let n = model.len();
    if n < 2
        || frames
            .iter()
            .any(|f| f.lengths_m.len() != n || f.info.nrows() != n - 2)
    {
        return None;
    }
    let block_of = |t: f64| (t / BLOCK_S).floor().max(0.0) as usize;
    let mut blocks: Vec<usize> = frames.iter().map(|f| block_of(f.t)).collect();
    blocks.sort_unstable();
    blocks.dedup();
    let nb = blocks.len();
    if frames.len() < MIN_FRAMES || nb < 4 {
        return None;
    }
    let tq = t975(nb - 1);
    let mut pixel_sizes: Vec<f64> = frames
        .iter()
        .map(|f| f.pixel_m)
        .filter(|h| h.is_finite())
        .collect();
    pixel_sizes.sort_by(f64::total_cmp);
    let h = pixel_sizes
        .get(pixel_sizes.len() / 2)
        .copied()
        .unwrap_or(0.0);
    // The reading's own systematic error, which no averaging over frames removes: an end's
    // reach is an edge located to about half a pixel (blur, the coverage ramp, a rounded
    // tip), and so is a joint by the two links' axes (a re-encoded video's blocks and motion
    // blur bias it: a quarter pixel excluded the truth of a link of the shipped experiment).
    // Added in quadrature, as a standard deviation, to the frames' scatter.
    let sys = 1.96 * 0.5 * h;
    let corr = nb as f64 / (nb - 1) as f64;
    let mut lengths = vec![0.0; n];
    let mut ci = vec![[0.0; 2]; n];
    // Ends (and widths): means over frames, clustered variance of the mean.
    let mean_se = |vals: &[(usize, f64)]| -> Option<(f64, f64)> {
        let ok: Vec<&(usize, f64)> = vals.iter().filter(|v| v.1.is_finite()).collect();
        if ok.len() < MIN_FRAMES {
            return None;
        }
        let mean = ok.iter().map(|v| v.1).sum::<f64>() / ok.len() as f64;
        let mut sums = std::collections::BTreeMap::<usize, f64>::new();
        for v in &ok {
            *sums.entry(v.0).or_insert(0.0) += v.1 - mean;
        }
        let var = sums.values().map(|s| s * s).sum::<f64>() * corr / (ok.len() as f64).powi(2);
        Some((mean, var.sqrt()))
    };
    for k in [0, n - 1] {
        let vals: Vec<(usize, f64)> = frames
            .iter()
            .map(|f| (block_of(f.t), f.lengths_m[k]))
            .collect();
        let (m, se) = mean_se(&vals)?;
        lengths[k] = m;
        let half = (tq * se).hypot(sys);
        ci[k] = [m - half, m + half];
    }
    let widths: Vec<f64> = (0..n)
        .map(|k| {
            let vals: Vec<(usize, f64)> = frames
                .iter()
                .map(|f| (block_of(f.t), f.widths_m[k]))
                .collect();
            mean_se(&vals).map_or(f64::NAN, |v| v.0)
        })
        .collect();
    if n > 2 {
        let ni = n - 2;
        let interior =
            |f: &FrameLengths| DVector::from_iterator(ni, f.lengths_m[1..n - 1].iter().copied());
        let mut a = DMatrix::<f64>::zeros(ni, ni);
        let mut b = DVector::<f64>::zeros(ni);
        for f in frames {
            a += &f.info;
            b += &f.info * interior(f);
        }
        let scale = a.diagonal().max().max(1e-300);
        let mut reg = a.clone();
        for i in 0..ni {
            reg[(i, i)] += 1e-9 * scale;
        }
        let ch = reg.cholesky()?;
        let est = ch.solve(&b);
        let mut by_block = std::collections::BTreeMap::<usize, DVector<f64>>::new();
        for f in frames {
            let u = &f.info * (interior(f) - &est);
            *by_block
                .entry(block_of(f.t))
                .or_insert_with(|| DVector::zeros(ni)) += u;
        }
        let mut meat = DMatrix::<f64>::zeros(ni, ni);
        for u in by_block.values() {
            meat += u * u.transpose();
        }
        let ainv = ch.inverse();
        let cov = &ainv * meat * &ainv * corr;
        for k in 0..ni {
            let se = cov[(k, k)].max(0.0).sqrt();
            lengths[k + 1] = est[k];
            let half = (tq * se).hypot(sys);
            ci[k + 1] = [est[k] - half, est[k] + half];
        }
    }
    if !lengths.iter().all(|l| l.is_finite() && *l > 0.0) {
        return None;
    }
    let mut m = BodyMeasurement {
        link_lengths_m: lengths,
        link_lengths_ci95: ci,
        link_widths_m: widths,
        model_link_lengths_m: model.to_vec(),
        frames: frames.len(),
        blocks: nb,
        method: "free-length chain fits of every ok frame: interior lengths combined by their \
                 information (the pose eliminated), end links by the silhouette's reach; 95 % \
                 intervals from a sandwich clustered over 1 s blocks of frames (Student t) and, in \
                 quadrature, the reading's resolution: half a pixel"
            .into(),
        posture_refit: false,
    };
    m.posture_refit = !m.differing_links().is_empty();
    Some(m)
}

/// The blobs' postures re-fitted with the measured lengths (head to tail), each chosen blob
/// turned by the track's heading; other candidates keep theirs.
pub fn refit_postures(frames: &mut [FrameObs], track: &Track, lengths: &[f64]) {
    let rows: std::collections::HashMap<usize, (usize, f64)> = track
        .rows
        .iter()
        .filter_map(|r| Some((r.frame, (r.chosen?, r.pose?[2]))))
        .collect();
    let reversed: Vec<f64> = lengths.iter().rev().copied().collect();
    for f in frames.iter_mut() {
        let Some(&(i, heading)) = rows.get(&f.frame) else {
            continue;
        };
        let Some(bp) = f.candidates.get_mut(i).and_then(|c| c.posture.as_mut()) else {
            continue;
        };
        let Some(free) = &bp.free else {
            continue;
        };
        let plus_lengths = if bp.head_at_plus(heading) {
            lengths
        } else {
            &reversed[..]
        };
        let chain = free.chain_at(plus_lengths, &bp.plus);
        *bp = BlobPosture {
            axis: bp.axis,
            plus: chain,
            minus: None,
            free: bp.free.clone(),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::super::posture::testing::{chain_of, moments_of, raster_mitred as raster};
    use super::super::posture::{self, PostureSpec};
    use super::*;

    const H: f64 = 0.0047; // the practice footage's pixel in the pool

    fn spec(model: &[f64]) -> PostureSpec {
        PostureSpec {
            lengths_m: model.to_vec(),
            width_m: 0.04,
        }
    }

    /// A frame of the true body `truth`, bent by `phi`, fitted with the model's lengths:
    /// its free-length reading head first.
    fn reading(
        truth: &[f64],
        model: &[f64],
        phi: &[f64],
        th: f64,
        at: Vector2<f64>,
    ) -> Option<FrameLengths> {
        let pts = chain_of(at, th, phi, truth);
        let px = raster(&pts, 0.04, H);
        let (c, axis) = moments_of(&px);
        let bp = posture::fit(&px, c, axis, &spec(model))?;
        let free = bp.free.as_ref()?;
        Some(FrameLengths::of(free, bp.head_at_plus(th), 0.0))
    }

    /// A bent frame of a body whose end links are 40 % longer than the model's gives every
    /// link's length within 1.5 pixels and the width within a pixel, read from either end.
    #[test]
    fn one_bent_frame_reads_every_link() {
        let truth = [0.14, 0.1, 0.1, 0.1, 0.14];
        let model = [0.1; 5];
        for (phi, th) in [
            (vec![0.5, 0.45, -0.3, -0.45], 0.3),
            (vec![-0.6, 0.2, 0.6, 0.3], 2.0),
        ] {
            let r = reading(&truth, &model, &phi, th, Vector2::new(1.0, 1.0)).expect("a reading");
            // One frame locates a joint to about a pixel (the frames' average does better).
            for k in 0..5 {
                assert!(
                    (r.lengths_m[k] - truth[k]).abs() < 1.5 * H,
                    "link {k}: {:?} vs {truth:?}",
                    r.lengths_m
                );
                assert!((r.widths_m[k] - 0.04).abs() < H, "{:?}", r.widths_m);
            }
        }
    }

    /// A straight frame says nothing of where its interior joints are: its information is
    /// orders below a bent frame's.
    #[test]
    fn a_straight_frame_does_not_inform_the_joints() {
        let model = [0.1; 5];
        let straight = reading(&model, &model, &[0.0; 4], 0.4, Vector2::new(1.0, 1.0)).unwrap();
        let bent = reading(
            &model,
            &model,
            &[0.5, 0.45, -0.3, -0.45],
            0.4,
            Vector2::new(1.0, 1.0),
        )
        .unwrap();
        let (s, b) = (straight.info.trace(), bent.info.trace());
        assert!(s < 1e-3 * b, "straight {s:e} vs bent {b:e}");
        // Its ends are still read.
        assert!((straight.lengths_m[0] - 0.1).abs() < H && (straight.lengths_m[4] - 0.1).abs() < H);
    }

    /// Over a gait's frames (varying bends, sub-pixel positions, orientations), the combined
    /// lengths' intervals cover the truth, are narrower than a tenth of a link, and flag the
    /// links that differ from the model — and only those; with the true model, nothing.
    #[test]
    fn frames_combine_into_intervals_that_cover_the_truth() {
        let truth = [0.13, 0.1, 0.1, 0.1, 0.1];
        let mut frames = Vec::new();
        for i in 0..60 {
            let t = i as f64 / 15.0;
            let phi: Vec<f64> = (0..4)
                .map(|j| 0.5 * (std::f64::consts::PI * t + j as f64 * 1.05).sin())
                .collect();
            let at = Vector2::new(1.0 + 0.0013 * i as f64, 1.0 + 0.0007 * i as f64);
            let mut r =
                reading(&truth, &[0.1; 5], &phi, 0.3 + 0.05 * i as f64, at).expect("a reading");
            r.t = t;
            frames.push(r);
        }
        let m = combine(&frames, &[0.1; 5]).expect("a measurement");
        for (k, (&[lo, hi], want)) in m.link_lengths_ci95.iter().zip(truth).enumerate() {
            assert!(lo <= want && want <= hi, "link {k}: [{lo}, {hi}] vs {want}");
            assert!(hi - lo < 0.02, "link {k}: [{lo}, {hi}]");
        }
        assert_eq!(m.differing_links(), vec![0]);
        assert!(m.posture_refit);
        let same = combine(&frames, &truth).unwrap();
        assert!(same.differing_links().is_empty() && !same.posture_refit);
        // Too few frames: no measurement rather than a guess.
        assert!(combine(&frames[..10], &truth).is_none());
    }

    /// The posture re-fitted at the measured lengths (first order, without the pixels) gives
    /// the drawn joint angles where the model's lengths miss them by degrees.
    #[test]
    fn the_posture_at_the_measured_lengths_recovers_the_end_joints() {
        let truth = [0.15, 0.1, 0.1, 0.1, 0.15];
        let phi = [0.5, 0.45, -0.3, -0.45];
        let th = 0.3;
        let pts = chain_of(Vector2::new(1.0, 1.0), th, &phi, &truth);
        let px = raster(&pts, 0.04, H);
        let (c, axis) = moments_of(&px);
        let bp = posture::fit(&px, c, axis, &spec(&[0.1; 5])).unwrap();
        let err = |got: &[f64]| {
            got.iter()
                .zip(&phi)
                .map(|(g, w)| (g - w).abs())
                .fold(0.0f64, f64::max)
        };
        let before = err(&bp.head_first(th).joint_angles());
        let free = bp.free.clone().unwrap();
        let plus: Vec<f64> = if bp.head_at_plus(th) {
            truth.to_vec()
        } else {
            truth.iter().rev().copied().collect()
        };
        let refit = BlobPosture {
            axis: bp.axis,
            plus: free.chain_at(&plus, &bp.plus),
            minus: None,
            free: None,
        };
        let after = err(&refit.head_first(th).joint_angles());
        assert!(
            after < 1.0f64.to_radians(),
            "after {:.2}°",
            after.to_degrees()
        );
        assert!(
            before > 2.0 * after,
            "before {:.2}°, after {:.2}°",
            before.to_degrees(),
            after.to_degrees()
        );
    }

    #[test]
    fn student_t_quantiles() {
        for (nu, want) in [
            (1, 12.706),
            (2, 4.303),
            (3, 3.182),
            (5, 2.571),
            (12, 2.179),
            (30, 2.042),
        ] {
            assert!(
                (t975(nu) - want).abs() < 0.005 * want,
                "ν = {nu}: {}",
                t975(nu)
            );
        }
    }
}
