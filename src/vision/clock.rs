//! The video's clock: capture slots missing from a constant-rate container, found from the
//! motion itself, and every later frame given its true time.
//!
//! A camera that misses a capture slot, recorded into a container that stamps frames by their
//! number (an AVI: t = n / fps), leaves no trace in the file: the frame after the gap gets the
//! time of the slot it missed, and every later frame is one slot early. The motion shows it:
//! every measured coordinate (centroid, heading, joint angles) advances two slots' worth in
//! one frame.
//!
//! **The test.** For the boundary before each frame F, every coordinate is fitted by a
//! polynomial of degree [`ClockSettings::degree`] in time over the ok frames nearest to it
//! ([`ClockSettings::half_windows`] on either side), once with the recorded times and once for
//! each m = 1..=[`ClockSettings::max_run`] with m slots inserted before F. Each coordinate's
//! residual sum is divided by its own noise variance (the median over all boundaries of its
//! recorded-time fits' residual variance: most boundaries have no gap), and the sums over the
//! coordinates are the χ² of each hypothesis. Only coordinates that move steadily through
//! the boundary count there (rates on either side of one sign, neither under a quarter of
//! the other, or both within the noise): one that turns round at the boundary would let the
//! inserted time bend the polynomial, so more slots would always fit better. A boundary is a
//! gap when some m fits best, its χ² falls below the recorded times' by at least
//! [`ClockSettings::min_gain`] (a likelihood ratio of e^12: no ratio of χ², which the
//! coordinates that hardly move, a turning-in-place robot's centroid, would dilute), and
//! the coordinates but the one that gains most do not, together, lose more than
//! [`ClockSettings::max_contradiction`] of its gain (a time shift moves every coordinate that
//! moves; a step in one is a glitch, not a lost slot). The slot count is then the m that
//! minimises the polynomials' χ² at every window size plus the rates' χ² (the rates on
//! either side, integrated over the interval, must give the jump: inserted time lets a cubic
//! bend, the rates do not). Gaps are taken greedily, the strongest first, and the boundaries
//! near each are tested again with it repaired, so gaps a few frames apart are all found.
//!
//! **The phase.** With the commanded joint angles known (a run description), each gap also
//! gets the number of slots the commanded wave says went by: the lag of the measured joint
//! angles behind the commands just before and just after the gap, whose difference times the
//! frame rate is the slots missed. It counts only where the commands at that lag explain
//! the joints (a saturating servo's distorted wave does not give a lag). Where its slot count
//! lies within a quarter slot of an integer and the motion's χ² there is within a factor 2 of
//! its best, the phase decides the count. Across a stretch of untracked frames, where no
//! coordinate moves steadily over so long an interval and the motion cannot tell, the phase
//! alone finds the gap (attributed to the first tracked frame after the stretch: which of the
//! untracked frames came after the lost slot nothing shows).
//!
//! **Repeats.** A frame that shows its predecessor's picture again (a dropped slot filled by
//! the capture pipeline, re-encoded so that the decoder's check misses it) makes the motion
//! stand still for one frame and then catch up, which a gap of one slot after it would also
//! explain badly. Every boundary also tests "the frame before repeats its predecessor"; when
//! that fits best, the frame is a repeat ([`RepeatedFrame`]), left out of every later window,
//! and never read as a gap.
//!
//! Invariant: pure logic on measured coordinates; the frame numbers are the file's, only
//! times change, and a frame's repaired time is its number plus the slots missed before it,
//! over the frame rate.

use rayon::prelude::*;
use serde::Serialize;

/// One measured frame: its number in the file and its coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Frame number as recorded (its slot, were no slot missing).
    pub frame: usize,
    /// Measured coordinates (any units; each is scaled by its own noise), `None` where this
    /// frame has no value. Every sample has the same number of coordinates.
    pub values: Vec<Option<f64>>,
}

/// The thresholds of the test. Defaults hold for any robot and frame rate: they are in units
/// of each coordinate's own noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClockSettings {
    /// Ok frames on either side of a boundary in a local fit, one test per window size (a
    /// short window is robust to sharp turns nearby, a long one tells the slot count apart
    /// better); a boundary is a gap at the size where the evidence is strongest.
    pub half_windows: [usize; 2],
    /// Degree of the local polynomials.
    pub degree: usize,
    /// Most slots missing in a row that are tested.
    pub max_run: usize,
    /// Smallest fall of χ² (in noise variances) for a gap.
    pub min_gain: f64,
    /// How much the other coordinates together may lose, as a share of what the coordinate
    /// that gains most gains, for a gap (they agree with a shift of time, or hardly move).
    pub max_contradiction: f64,
}

impl Default for ClockSettings {
    fn default() -> Self {
        ClockSettings {
            half_windows: [4, 6],
            degree: 3,
            max_run: 5,
            min_gain: 25.0,
            max_contradiction: 0.1,
        }
    }
}

/// A repaired gap: capture slots missing before a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepairedGap {
    /// The first frame after the missing slots, as numbered in the file.
    pub frame: usize,
    /// Capture slots missing before it.
    pub slots_missed: usize,
    pub evidence: GapEvidence,
}

/// Why a gap was repaired.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GapEvidence {
    /// `"motion"` (the local fits and rates), `"motion and commanded phase"` (the phase
    /// decided the slot count) or `"commanded phase"` (across untracked frames, where no
    /// coordinate moves steadily enough for the motion to tell: the joints' lag behind the
    /// commands stepped by the slots missed; the χ² fields are then those of the motion's
    /// test where it had one, else null).
    pub method: &'static str,
    /// Ok frames on either side in the local fits that decided.
    pub half_window: usize,
    /// χ² of the local fits with the recorded times and with the repaired ones, in units of
    /// each coordinate's noise variance, and their degrees of freedom [-].
    pub chi2_recorded: f64,
    pub chi2_repaired: f64,
    pub dof: usize,
    /// χ² with the next-best number of missing slots [-].
    pub chi2_next_best: f64,
    /// Coordinates that moved the decision (the share of the gain each carries), largest
    /// first.
    pub coordinates: Vec<(String, f64)>,
    /// Slots the commanded wave's phase says went by (joint angles against the commands
    /// before and after the gap), when the commands are known [-].
    pub phase_slots: Option<f64>,
}

/// A frame the motion shows to repeat its predecessor's picture (every moving coordinate
/// stands still for one frame while its neighbours move): a dropped capture slot filled
/// with the previous picture, which the decoder's repeat check missed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepeatedFrame {
    /// The repeating frame, as numbered in the file.
    pub frame: usize,
    /// Ok frames on either side in the local fits that decided.
    pub half_window: usize,
    /// χ² of the local fits with the frame at its own time and at its predecessor's [-].
    pub chi2_recorded: f64,
    pub chi2_repeated: f64,
    pub dof: usize,
}

/// What the clock's repair found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClockRepair {
    pub gaps: Vec<RepairedGap>,
    pub repeats: Vec<RepeatedFrame>,
}

/// Slots missing before frame `frame` by the repaired gaps.
pub fn slots_before(gaps: &[RepairedGap], frame: usize) -> usize {
    gaps.iter()
        .filter(|g| g.frame <= frame)
        .map(|g| g.slots_missed)
        .sum()
}

/// A frame's repaired time \[s\].
pub fn repaired_time(gaps: &[RepairedGap], frame: usize, fps: f64) -> f64 {
    (frame + slots_before(gaps, frame)) as f64 / fps
}

/// The samples with what the repair knows so far: the gaps repaired and the frames left out
/// (repeats).
#[derive(Clone, Copy)]
struct Timeline<'a> {
    samples: &'a [Sample],
    gaps: &'a [RepairedGap],
    skip: &'a [bool],
}

/// One hypothesis tested at one boundary.
#[derive(Debug, Clone)]
struct Test {
    /// χ² per slot count m = 0..=max_run and, last, of "the frame before the boundary repeats
    /// its predecessor"; and per coordinate for each.
    chi2: Vec<f64>,
    per_coord: Vec<Vec<f64>>,
    dof: usize,
    /// Coordinates in the test (measured and moving steadily through the boundary).
    included: usize,
}

/// Find the capture slots missing from `samples` (sorted by frame, ok frames only).
/// `names` names the coordinates (for the evidence); `phase` gives, for a set of (time,
/// coordinates) samples, the joint angles' lag behind the commands \[s\] (see [`PhaseLag`]).
pub fn find_missing_slots(
    samples: &[Sample],
    names: &[&str],
    fps: f64,
    settings: &ClockSettings,
    phase: Option<&dyn PhaseLag>,
) -> ClockRepair {
    let n_coords = samples.first().map_or(0, |s| s.values.len());
    if samples.len() < settings.degree + 3 || n_coords == 0 || fps.is_nan() || fps <= 0.0 {
        return ClockRepair::default();
    }
    let repeat = settings.max_run + 1;
    let mut gaps: Vec<RepairedGap> = Vec::new();
    let mut repeats: Vec<RepeatedFrame> = Vec::new();
    // Samples found to repeat their predecessor: out of every later window.
    let mut skip = vec![false; samples.len()];
    // The boundaries: before every sample but the first (a gap before a lost frame shows at
    // the next ok frame, the one whose time is early).
    let boundaries: Vec<usize> = (1..samples.len()).collect();
    // Each window size with its own noise variances.
    let scales: Vec<(usize, Vec<f64>)> = settings
        .half_windows
        .iter()
        .map(|&hw| {
            (
                hw,
                coordinate_noise(
                    Timeline {
                        samples,
                        gaps: &gaps,
                        skip: &skip,
                    },
                    settings,
                    hw,
                    &boundaries,
                ),
            )
        })
        .collect();
    let test_all = |gaps: &[RepairedGap], skip: &[bool], b: usize| -> Vec<Option<Test>> {
        if skip[b] {
            return vec![None; scales.len()];
        }
        scales
            .iter()
            .map(|(hw, noise)| {
                test_boundary(
                    Timeline {
                        samples,
                        gaps,
                        skip,
                    },
                    b,
                    settings,
                    *hw,
                    noise,
                )
            })
            .collect()
    };
    // Every boundary's test is independent of the others': in parallel.
    let mut tests: Vec<Vec<Option<Test>>> = boundaries
        .par_iter()
        .map(|&b| test_all(&gaps, &skip, b))
        .collect();
    // Each repair can only lower χ² elsewhere; a boundary is repaired once.
    let mut repaired = vec![false; boundaries.len()];
    loop {
        let mut best: Option<(usize, usize, usize, f64)> = None; // (index, scale, m, gain)
        for (i, ts) in tests.iter().enumerate() {
            if repaired[i] {
                continue;
            }
            for (k, t) in ts.iter().enumerate() {
                let Some(t) = t else { continue };
                if let Some((m, gain)) = decide(t, settings) {
                    if best.is_none_or(|b| gain > b.3) {
                        best = Some((i, k, m, gain));
                    }
                }
            }
        }
        let Some((i, k, m, _)) = best else { break };
        let t = tests[i][k].clone().expect("decided on a test");
        let hw = scales[k].0;
        let b = boundaries[i];
        if m == repeat {
            // The frame before the boundary shows its predecessor's slot again (a repeat the
            // decoder did not see: re-encoded, or of another codec): out of every window.
            repeats.push(RepeatedFrame {
                frame: samples[b - 1].frame,
                half_window: hw,
                chi2_recorded: t.chi2[0],
                chi2_repeated: t.chi2[repeat],
                dof: t.dof,
            });
            skip[b - 1] = true;
        } else {
            let mut m = m;
            let mut method = "motion";
            let tl = Timeline {
                samples,
                gaps: &gaps,
                skip: &skip,
            };
            // The local polynomials tell a gap from none far better than m from m ± 1 (inserted
            // time lets a cubic bend); the rates on either side, integrated over the gap, tell
            // the slots apart: the count minimises every window size's polynomials' and rates'
            // χ² together.
            let mut score = vec![0.0; settings.max_run + 1];
            for (kk, (hw, noise)) in scales.iter().enumerate() {
                let Some(tk) = &tests[i][kk] else { continue };
                let rates = rate_chi2(tl, b, settings, *hw, noise);
                for (mm, sc) in score.iter_mut().enumerate() {
                    *sc += tk.chi2[mm] + rates.as_ref().map_or(0.0, |r| r[mm]);
                }
            }
            if let Some(best) =
                (1..=settings.max_run).min_by(|&a, &b| score[a].total_cmp(&score[b]))
            {
                m = best;
            }
            let phase_slots = phase.and_then(|p| phase_slots_at(tl, b, fps, p));
            if let Some(ps) = phase_slots {
                let k = ps.round();
                // The phase, with its slot count within a quarter slot of an integer and the
                // motion's χ² there within a factor 2 of its best, decides.
                if k >= 1.0
                    && (ps - k).abs() <= 0.25
                    && (k as usize) <= settings.max_run
                    && (k as usize) != m
                    && t.chi2[k as usize] <= 2.0 * t.chi2[m]
                {
                    m = k as usize;
                    method = "motion and commanded phase";
                }
            }
            // The runner-up slot count.
            let next = (1..=settings.max_run)
                .filter(|&k| k != m)
                .min_by(|&a, &b| t.chi2[a].total_cmp(&t.chi2[b]))
                .unwrap_or(0);
            let gain = t.chi2[0] - t.chi2[m];
            let mut coordinates: Vec<(String, f64)> = (0..n_coords)
                .filter_map(|c| {
                    let g = t.per_coord[0][c] - t.per_coord[m][c];
                    (gain > 0.0 && g > 0.01 * gain).then(|| {
                        (
                            names.get(c).map_or(format!("#{c}"), |s| s.to_string()),
                            g / gain,
                        )
                    })
                })
                .collect();
            coordinates.sort_by(|a, b| b.1.total_cmp(&a.1));
            gaps.push(RepairedGap {
                frame: samples[b].frame,
                slots_missed: m,
                evidence: GapEvidence {
                    method,
                    half_window: hw,
                    chi2_recorded: t.chi2[0],
                    chi2_repaired: t.chi2[m],
                    dof: t.dof,
                    chi2_next_best: t.chi2[next],
                    coordinates,
                    phase_slots,
                },
            });
            gaps.sort_by_key(|g| g.frame);
            repaired[i] = true;
        }
        // Boundaries whose windows reach this one, tested again with it repaired.
        let reach = 2 * settings.half_windows.iter().max().copied().unwrap_or(1) + 1;
        let lo = i.saturating_sub(reach);
        let hi = (i + reach + 1).min(boundaries.len());
        let again: Vec<(usize, Vec<Option<Test>>)> = (lo..hi)
            .into_par_iter()
            .filter(|&j| !repaired[j])
            .map(|j| (j, test_all(&gaps, &skip, boundaries[j])))
            .collect();
        for (j, t) in again {
            tests[j] = t;
        }
        if gaps.len() + repeats.len() > samples.len() / 2 {
            break; // never reached on real motion; bounds the loop
        }
    }
    // Where the ok frames on either side of a boundary are several slots apart (untracked
    // frames between them), the motion often cannot tell: no coordinate moves steadily over
    // so long an interval. The commands' phase still can: the joints' lag behind them steps
    // by the slots missed.
    if let Some(p) = phase {
        let slot = |gaps: &[RepairedGap], k: usize| {
            samples[k].frame + slots_before(gaps, samples[k].frame)
        };
        for (i, &b) in boundaries.iter().enumerate() {
            if skip[b] || skip[b - 1] || slot(&gaps, b) - slot(&gaps, b - 1) < 2 {
                continue;
            }
            if gaps.iter().any(|g| g.frame == samples[b].frame) {
                continue;
            }
            let Some(ps) = phase_slots_at(
                Timeline {
                    samples,
                    gaps: &gaps,
                    skip: &skip,
                },
                b,
                fps,
                p,
            ) else {
                continue;
            };
            let k = ps.round();
            if k < 1.0 || (ps - k).abs() > 0.25 || k as usize > settings.max_run {
                continue;
            }
            let m = k as usize;
            // The motion's test at the first window size that had one, for the record.
            let tested = tests[i]
                .iter()
                .zip(&scales)
                .find_map(|(t, (hw, _))| t.as_ref().map(|t| (t, *hw)));
            let t = tested.map(|(t, _)| t);
            gaps.push(RepairedGap {
                frame: samples[b].frame,
                slots_missed: m,
                evidence: GapEvidence {
                    method: "commanded phase",
                    half_window: tested.map_or(0, |(_, hw)| hw),
                    chi2_recorded: t.map_or(f64::NAN, |t| t.chi2[0]),
                    chi2_repaired: t.map_or(f64::NAN, |t| t.chi2[m]),
                    dof: t.map_or(0, |t| t.dof),
                    chi2_next_best: f64::NAN,
                    coordinates: vec![],
                    phase_slots: Some(ps),
                },
            });
            gaps.sort_by_key(|g| g.frame);
        }
    }
    ClockRepair { gaps, repeats }
}

/// Whether a boundary's test says "gap": the slot count and the fall of χ².
fn decide(t: &Test, s: &ClockSettings) -> Option<(usize, f64)> {
    // Slot counts 1..=max_run, then (max_run + 1) "the frame before repeats its predecessor".
    let (m, best) = t
        .chi2
        .iter()
        .enumerate()
        .skip(1)
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let gain = t.chi2[0] - best;
    if gain < s.min_gain {
        return None;
    }
    // A shift of time moves every coordinate that moves: the coordinates but the one that
    // gains most must not, together, contradict it (a step in one coordinate alone is a
    // glitch, and shifting the others' times makes their fits worse).
    let gains: Vec<f64> = (0..t.per_coord[0].len())
        .map(|c| t.per_coord[0][c] - t.per_coord[m][c])
        .collect();
    let top = gains.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let rest = gains.iter().sum::<f64>() - top;
    if t.included > 1 && rest < -s.max_contradiction * top {
        return None;
    }
    Some((m, gain))
}

/// Each coordinate's noise variance: the median, over the boundaries, of its recorded-time
/// local fits' residual variance (with a floor far below any measurement's resolution, so a
/// constant coordinate weighs nothing rather than everything).
fn coordinate_noise(tl: Timeline, s: &ClockSettings, hw: usize, boundaries: &[usize]) -> Vec<f64> {
    let Timeline { samples, .. } = tl;
    let n_coords = samples[0].values.len();
    (0..n_coords)
        .map(|c| {
            let mut v: Vec<f64> = boundaries
                .iter()
                .filter_map(|&b| {
                    let (pts, _) = window(tl, b, s, hw, c)?;
                    let dof = pts.len().checked_sub(s.degree + 1).filter(|d| *d > 0)?;
                    Some(poly_rss(&pts, s.degree)? / dof as f64)
                })
                .collect();
            if v.is_empty() {
                return f64::INFINITY; // never measured: weighs nothing
            }
            v.sort_by(f64::total_cmp);
            let scale = samples
                .iter()
                .filter_map(|x| x.values[c])
                .map(f64::abs)
                .fold(0.0, f64::max);
            v[v.len() / 2].max(1e-18 * (1.0 + scale * scale))
        })
        .collect()
}

/// The ok samples of coordinate `c` nearest to the boundary before sample `b`, as (time in
/// slots relative to the boundary's centre, value), and how many lie before it.
fn window(
    tl: Timeline,
    b: usize,
    s: &ClockSettings,
    hw: usize,
    c: usize,
) -> Option<(Vec<(f64, f64)>, usize)> {
    let Timeline {
        samples,
        gaps,
        skip,
    } = tl;
    let slot = |k: usize| (samples[k].frame + slots_before(gaps, samples[k].frame)) as f64;
    let origin = 0.5 * (slot(b - 1) + slot(b));
    let mut pts = Vec::with_capacity(2 * hw);
    for k in (0..b).rev() {
        if pts.len() == hw {
            break;
        }
        if let (false, Some(v)) = (skip[k], samples[k].values[c]) {
            pts.push((slot(k) - origin, v));
        }
    }
    let before = pts.len();
    for k in b..samples.len() {
        if pts.len() == before + hw {
            break;
        }
        if let (false, Some(v)) = (skip[k], samples[k].values[c]) {
            pts.push((slot(k) - origin, v));
        }
    }
    let after = pts.len() - before;
    (before >= 1 && after >= 1 && pts.len() >= s.degree + 3).then_some((pts, before))
}

/// Test the boundary before sample `b` for every slot count.
fn test_boundary(
    tl: Timeline,
    b: usize,
    s: &ClockSettings,
    hw: usize,
    noise: &[f64],
) -> Option<Test> {
    let Timeline { samples, skip, .. } = tl;
    let n_coords = noise.len();
    let mut per_coord = vec![vec![0.0; n_coords]; s.max_run + 2];
    let mut dof = 0;
    let mut included = 0;
    for c in 0..n_coords {
        if !noise[c].is_finite() {
            continue;
        }
        let Some((pts0, before)) = window(tl, b, s, hw, c) else {
            continue;
        };
        if !steady(&pts0, before, noise[c]) {
            continue;
        }
        let mut row = Vec::with_capacity(s.max_run + 2);
        // With m slots inserted the window holds the same samples, those before the boundary
        // m/2 slots earlier about its centre and those after m/2 later (exact: the times are
        // whole and half slots).
        let mut pts = pts0.clone();
        for m in 0..=s.max_run {
            let half = 0.5 * m as f64;
            for (i, (p, q)) in pts.iter_mut().zip(&pts0).enumerate() {
                p.0 = if i < before { q.0 - half } else { q.0 + half };
            }
            row.push(poly_rss(&pts, s.degree)? / noise[c]);
        }
        // The frame before the boundary repeating its predecessor: its value at the
        // predecessor's time (when both are measured and next to each other in the window).
        let neighbours = b >= 2 && !skip[b - 1] && !skip[b - 2];
        let repeated = if neighbours
            && before >= 2
            && samples[b - 1].values[c].is_some()
            && samples[b - 2].values[c].is_some()
        {
            let mut p = pts0.clone();
            p[0].0 = p[1].0;
            poly_rss(&p, s.degree)? / noise[c]
        } else {
            row[0]
        };
        row.push(repeated);
        for (m, r) in row.into_iter().enumerate() {
            per_coord[m][c] = r;
        }
        dof += pts0.len() - s.degree - 1;
        included += 1;
    }
    (included > 0).then(|| Test {
        chi2: per_coord.iter().map(|v| v.iter().sum()).collect(),
        per_coord,
        dof,
        included,
    })
}

/// The rates' χ² of every slot count m = 0..=max_run at the boundary before sample `b`: for
/// each coordinate that moves steadily through it, quadratics fitted to either side give the
/// value, rate and acceleration at the last frame before and the first after; the jump
/// between them must equal the rate integrated over the interval (trapezoid with its end
/// correction: Δ(v₁ + v₂)/2 + Δ²(a₁ − a₂)/12, Δ the interval in slots), with the fits'
/// variances. `None` without such a coordinate.
fn rate_chi2(
    tl: Timeline,
    b: usize,
    s: &ClockSettings,
    hw: usize,
    noise: &[f64],
) -> Option<Vec<f64>> {
    let mut k = vec![0.0; s.max_run + 1];
    let mut any = false;
    for (c, &var) in noise.iter().enumerate() {
        if !var.is_finite() {
            continue;
        }
        let Some((pts, before)) = window(tl, b, s, hw, c) else {
            continue;
        };
        if !steady(&pts, before, var) {
            continue;
        }
        let (left, right) = (&pts[..before], &pts[before..]);
        let (Some(l), Some(r)) = (end_state(left), end_state(right)) else {
            continue;
        };
        let gap0 = right[0].0 - left[0].0;
        let jump = r.value - l.value;
        for (m, km) in k.iter_mut().enumerate() {
            let d = gap0 + m as f64;
            let pred = d * (l.rate + r.rate) / 2.0 + d * d * (l.accel - r.accel) / 12.0;
            let v = var * (l.var_value + r.var_value + d * d * (l.var_rate + r.var_rate) / 4.0);
            *km += (jump - pred).powi(2) / v;
        }
        any = true;
    }
    any.then_some(k)
}

/// A side's fitted state at its point nearest to the boundary (the first of `pts`): value,
/// rate per slot and acceleration, with the value's and rate's variances in units of the
/// noise variance.
struct EndState {
    value: f64,
    rate: f64,
    accel: f64,
    var_value: f64,
    var_rate: f64,
}

/// Quadratic (a line with fewer than four points) through `pts` in time from its first point.
fn end_state(pts: &[(f64, f64)]) -> Option<EndState> {
    let n = pts.len();
    let deg = match n {
        0 | 1 => return None,
        2 | 3 => 1,
        _ => 2,
    };
    let x0 = pts[0].0;
    let a = nalgebra::DMatrix::from_fn(n, deg + 1, |i, j| (pts[i].0 - x0).powi(j as i32));
    let y = nalgebra::DVector::from_iterator(n, pts.iter().map(|p| p.1));
    let ata = a.transpose() * &a;
    let inv = ata.try_inverse()?;
    let coef = &inv * a.transpose() * y;
    Some(EndState {
        value: coef[0],
        rate: coef[1],
        accel: if deg == 2 { 2.0 * coef[2] } else { 0.0 },
        var_value: inv[(0, 0)],
        var_rate: inv[(1, 1)],
    })
}

/// Whether a coordinate moves steadily through a boundary: its rates on either side (the
/// slopes of the three points nearest to it) agree in sign and the slower is at least a
/// quarter of the faster, or it hardly moves (both rates within two noise deviations per slot). A coordinate turning
/// round at the boundary (a joint at the end of its stroke, a slew-limited joint's sharp
/// reversal) says nothing of the slots missed: inserted time would let a polynomial turn in
/// the gap, so every hypothesis but "no gap" would look better, the more slots the better.
fn steady(pts: &[(f64, f64)], before: usize, var: f64) -> bool {
    let slope = |p: &[(f64, f64)]| -> Option<f64> {
        if p.len() < 2 {
            return None;
        }
        let n = p.len() as f64;
        let (mt, my) = (
            p.iter().map(|q| q.0).sum::<f64>() / n,
            p.iter().map(|q| q.1).sum::<f64>() / n,
        );
        let sxx: f64 = p.iter().map(|q| (q.0 - mt).powi(2)).sum();
        let sxy: f64 = p.iter().map(|q| (q.0 - mt) * (q.1 - my)).sum();
        (sxx > 0.0).then(|| sxy / sxx)
    };
    // The points before the boundary are stored nearest first.
    let hi = (before + 3).min(pts.len());
    let (Some(vb), Some(va)) = (slope(&pts[..before.min(3)]), slope(&pts[before..hi])) else {
        // One point on a side: its rate is unknown, the polynomial decides.
        return true;
    };
    let fast = vb.abs().max(va.abs());
    if fast <= 2.0 * var.sqrt() {
        return true;
    }
    vb.signum() == va.signum() && vb.abs().min(va.abs()) >= 0.25 * fast
}

/// Residual sum of squares of the least-squares polynomial of `degree` through `pts`: times
/// scaled to [−1, 1] (a well-conditioned Gram matrix for the low degrees used), RSS = yᵀy −
/// bᵀG⁻¹b from nalgebra's Cholesky factor of G = AᵀA, b = Aᵀy (y about its mean). G is a Hankel
/// matrix, G_ij = Σ x^(i+j): one pass gathers its 2·degree + 1 power sums, and the low degrees
/// used solve on the stack (this runs for every boundary, coordinate and slot count).
fn poly_rss(pts: &[(f64, f64)], degree: usize) -> Option<f64> {
    let n = pts.len();
    if n <= degree {
        return None;
    }
    let span = pts.iter().map(|p| p.0.abs()).fold(0.0, f64::max).max(1e-9);
    let k = degree + 1;
    let mut sums = vec![0.0; 2 * k - 1];
    let mut b = vec![0.0; k];
    let mut yy = 0.0;
    // Values about their mean: the constant term takes it, and yᵀy − bᵀG⁻¹b cancels less.
    let mean = pts.iter().map(|p| p.1).sum::<f64>() / n as f64;
    for &(t, y) in pts {
        let (x, y) = (t / span, y - mean);
        let mut p = 1.0;
        for (m, s) in sums.iter_mut().enumerate() {
            *s += p;
            if m < k {
                b[m] += p * y;
            }
            p *= x;
        }
        yy += y * y;
    }
    let explained = match k {
        1 => hankel_solve::<1>(&sums, &b),
        2 => hankel_solve::<2>(&sums, &b),
        3 => hankel_solve::<3>(&sums, &b),
        4 => hankel_solve::<4>(&sums, &b),
        5 => hankel_solve::<5>(&sums, &b),
        6 => hankel_solve::<6>(&sums, &b),
        _ => {
            let g = nalgebra::DMatrix::from_fn(k, k, |i, j| sums[i + j]);
            let b = nalgebra::DVector::from_column_slice(&b);
            Some(b.dot(&g.cholesky()?.solve(&b)))
        }
    }?;
    Some((yy - explained).max(0.0))
}

/// bᵀG⁻¹b for the K × K Hankel matrix G_ij = `sums`[i + j], on the stack.
fn hankel_solve<const K: usize>(sums: &[f64], b: &[f64]) -> Option<f64> {
    let g = nalgebra::SMatrix::<f64, K, K>::from_fn(|i, j| sums[i + j]);
    let b = nalgebra::SVector::<f64, K>::from_fn(|i, _| b[i]);
    Some(b.dot(&g.cholesky()?.solve(&b)))
}

/// The lag of measured joint angles behind their commands, for the phase evidence.
pub trait PhaseLag {
    /// The lag \[s\] that best fits `(t, φ)` samples (time \[s\], joint angles head to tail
    /// \[rad\]), or `None` when it cannot be told.
    fn lag(&self, samples: &[(f64, Vec<f64>)]) -> Option<f64>;
    /// Which coordinates of a [`Sample`] are the joint angles.
    fn joints(&self) -> std::ops::Range<usize>;
}

/// Slots the commanded phase says went by at the boundary before sample `b`: the lag before
/// minus the lag after (over a gait-independent two seconds each side, or what there is),
/// times the frame rate, with the other gaps repaired and this one not.
fn phase_slots_at(tl: Timeline, b: usize, fps: f64, phase: &dyn PhaseLag) -> Option<f64> {
    let Timeline {
        samples,
        gaps,
        skip,
    } = tl;
    let joints = phase.joints();
    let span = (2.0 * fps).round() as usize;
    let take = |range: std::ops::Range<usize>| -> Vec<(f64, Vec<f64>)> {
        samples[range.clone()]
            .iter()
            .zip(&skip[range])
            .filter(|(_, sk)| !**sk)
            .map(|(s, _)| s)
            .filter_map(|s| {
                let phi: Option<Vec<f64>> = s.values[joints.clone()].iter().copied().collect();
                Some((repaired_time(gaps, s.frame, fps), phi?))
            })
            .collect()
    };
    // The segments stop at the neighbouring repaired gaps: each must be one clock.
    let prev_gap = gaps
        .iter()
        .map(|g| g.frame)
        .filter(|&f| f < samples[b].frame)
        .max();
    let next_gap = gaps
        .iter()
        .map(|g| g.frame)
        .filter(|&f| f > samples[b].frame)
        .min();
    let lo = (b.saturating_sub(span)..b)
        .find(|&k| prev_gap.is_none_or(|f| samples[k].frame >= f))
        .unwrap_or(b);
    let hi = (b..(b + span).min(samples.len()))
        .take_while(|&k| next_gap.is_none_or(|f| samples[k].frame < f))
        .last()
        .map_or(b, |k| k + 1);
    let (before, after) = (take(lo..b), take(b..hi));
    if before.len() < 8 || after.len() < 8 {
        return None;
    }
    Some((phase.lag(&before)? - phase.lag(&after)?) * fps)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot-like motion: a drifting centroid, a slowly turning heading and four joints of
    /// a travelling wave, sampled at 15 Hz with noise; `lost` slots removed.
    fn samples(n_slots: usize, lost: &[usize], noise: f64, seed: u64) -> Vec<Sample> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut rnd = move || {
            // a sum of twelve uniforms: roughly normal, unit variance
            let mut sum = 0.0;
            for _ in 0..12 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                sum += (state >> 11) as f64 / (1u64 << 53) as f64;
            }
            sum - 6.0
        };
        let mut out = Vec::new();
        let mut frame = 0;
        for slot in 0..n_slots {
            if lost.contains(&slot) {
                continue;
            }
            let t = slot as f64 / 15.0;
            let mut v = vec![
                0.5 + 0.02 * t + 0.004 * (6.3 * t).sin() + 3e-4 * noise * rnd(),
                0.4 + 0.01 * t + 3e-4 * noise * rnd(),
                0.3 + 0.05 * t + 0.05 * (std::f64::consts::PI * t).sin() + 2e-3 * noise * rnd(),
            ];
            for j in 1..=4 {
                v.push(
                    0.52 * (std::f64::consts::PI * t - j as f64 * 1.05).sin()
                        + 0.01 * noise * rnd(),
                );
            }
            out.push(Sample {
                frame,
                values: v.into_iter().map(Some).collect(),
            });
            frame += 1;
        }
        out
    }

    const NAMES: [&str; 7] = ["x", "y", "theta", "phi1", "phi2", "phi3", "phi4"];

    #[test]
    fn no_gap_no_repair() {
        for seed in 0..20 {
            let s = samples(180, &[], 1.0, seed);
            let r = find_missing_slots(&s, &NAMES, 15.0, &ClockSettings::default(), None);
            assert_eq!(r, ClockRepair::default(), "seed {seed}");
        }
    }

    #[test]
    fn one_two_three_slots_found_where_they_are() {
        for (lost, frame, m) in [
            (vec![62], 62, 1),
            (vec![100, 101], 100, 2),
            (vec![40, 41, 42], 40, 3),
            (vec![2], 2, 1),
            (vec![176], 176, 1),
        ] {
            let s = samples(181, &lost, 1.0, 7);
            let g = find_missing_slots(&s, &NAMES, 15.0, &ClockSettings::default(), None).gaps;
            assert_eq!(g.len(), 1, "{lost:?}: {g:?}");
            assert_eq!((g[0].frame, g[0].slots_missed), (frame, m), "{g:?}");
            assert!(g[0].evidence.chi2_repaired < g[0].evidence.chi2_recorded);
        }
    }

    #[test]
    fn two_gaps_close_together() {
        let s = samples(181, &[50, 56], 1.0, 3);
        let g = find_missing_slots(&s, &NAMES, 15.0, &ClockSettings::default(), None).gaps;
        let found: Vec<(usize, usize)> = g.iter().map(|g| (g.frame, g.slots_missed)).collect();
        // slot 50 missing: frame 50 is slot 51; slot 56 missing: frame 55 is slot 57.
        assert_eq!(found, vec![(50, 1), (55, 1)], "{g:?}");
        assert!((repaired_time(&g, 60, 15.0) - 62.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn a_glitch_in_one_coordinate_is_not_a_gap() {
        let mut s = samples(180, &[], 1.0, 11);
        for x in s.iter_mut().skip(90) {
            if let Some(v) = x.values[4].as_mut() {
                *v += 0.3; // one joint jumps and stays: not a shift of time
            }
        }
        let g = find_missing_slots(&s, &NAMES, 15.0, &ClockSettings::default(), None).gaps;
        assert!(g.is_empty(), "{g:?}");
    }

    /// Slots removed at random places (1, 2 or 3 in a row, anywhere but the first and last
    /// three frames), 30 noise draws each: every gap found where it is, the slot count right
    /// in at least 95 % of them; 30 runs without a gap: no repair.
    #[test]
    fn random_gaps_found_and_counted() {
        let st = ClockSettings::default();
        let (mut ok, mut wrong_count, mut missed, mut false_repairs) = (0, 0, 0, 0);
        for seed in 0..30u64 {
            let s = samples(181, &[], 1.0, seed);
            let r = find_missing_slots(&s, &NAMES, 15.0, &st, None);
            false_repairs += r.gaps.len() + r.repeats.len();
            for m in 1..=3usize {
                let at = 3 + ((seed as usize * 37 + m * 11) % 172);
                let lost: Vec<usize> = (at..at + m).collect();
                let s = samples(181, &lost, 1.0, seed + 100);
                let r = find_missing_slots(&s, &NAMES, 15.0, &st, None);
                false_repairs += r.repeats.len();
                match r.gaps.as_slice() {
                    [g] if g.frame == at && g.slots_missed == m => ok += 1,
                    [g] if g.frame == at => wrong_count += 1,
                    _ => missed += 1,
                }
            }
        }
        eprintln!("ok {ok}, wrong count {wrong_count}, missed {missed}, false {false_repairs}");
        assert_eq!((missed, false_repairs), (0, 0));
        assert!(ok >= 86, "{ok} of 90 with the right slot count");
    }

    /// A frame that shows its predecessor's picture again (a repeat the decoder missed): the
    /// motion stands still for one frame, then catches up. Found as a repeat, never as a gap
    /// (which would move every later time by slots that were not lost).
    #[test]
    fn a_repeated_frame_is_a_repeat_not_a_gap() {
        for (seed, at) in [(1u64, 60usize), (2, 121), (3, 30), (4, 150)] {
            let mut s = samples(181, &[], 1.0, seed);
            let prev = s[at - 1].values.clone();
            // Re-encoded: the same picture, measured again with a little noise.
            s[at].values = prev
                .iter()
                .enumerate()
                .map(|(c, v)| v.map(|v| v + [1e-4, 1e-4, 1e-3, 5e-3, 5e-3, 5e-3, 5e-3][c]))
                .collect();
            let r = find_missing_slots(&s, &NAMES, 15.0, &ClockSettings::default(), None);
            assert!(r.gaps.is_empty(), "seed {seed}: {r:?}");
            assert_eq!(
                r.repeats.iter().map(|x| x.frame).collect::<Vec<_>>(),
                vec![at],
                "seed {seed}: {r:?}"
            );
        }
    }
}
