//! From per-frame blob candidates to a trajectory: pick the robot, resolve its heading, fill
//! short gaps. Pure logic on pool coordinates; no OpenCV here.
//!
//! 1. **Selection** (sequential, since it uses the past): a candidate must have the robot's
//!    elongation and area (absolute bounds, then within a tolerance of the running median of
//!    accepted areas) and lie within the gate around the position predicted from earlier
//!    frames (constant velocity, radius growing with the time since the last fix). Glare spots
//!    are round, markers are small, reflections fall outside the gate.
//! 2. **Heading**: second moments give the body axis modulo π. A two-state Viterbi smoother over
//!    the whole track picks, per frame, axis or axis + π: transitions pay for the turn they
//!    imply (a half-turn faster than `max_turn_rate` allows is impossible, so a flip can only
//!    happen across a gap long enough to turn around in); emissions reward
//!    moving in the expected direction (head first unless told otherwise). An initial heading
//!    can be imposed. θ is then unwrapped to be continuous.
//! 3. **Gaps** of at most `max_gap` frames between two good fixes are linearly interpolated.

use crate::geometry::{unwrap_near, Moments};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One blob of a frame, measured in pool coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// World moments of the blob's outline (centroid \[m\], area \[m²\], second moments \[m⁴\]).
    pub moments: Moments,
    /// Outline in image pixels (kept for the QA overlay only when asked).
    pub contour_px: Vec<Vector2<f64>>,
    /// Glare (pixels much brighter than the floor) lies over the blob: its moments are not
    /// trustworthy.
    pub glare: bool,
    /// The blob's centroid lies outside the calibration's pool region: not the robot (the
    /// homography says nothing trustworthy there).
    pub outside_region: bool,
    /// The model's chain fitted to the blob's coverage (background detector only).
    pub posture: Option<super::posture::BlobPosture>,
}

impl Candidate {
    pub fn axis(&self) -> f64 {
        self.moments.axis_angle()
    }
}

/// What the detector saw in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameObs {
    /// Frame number in the sequence.
    pub frame: usize,
    /// Time \[s\].
    pub t: f64,
    /// Why there is nothing to look at (a dropped or undecodable frame), if so.
    pub lost: Option<String>,
    pub candidates: Vec<Candidate>,
}

/// Which way the robot is expected to travel relative to its head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Travel {
    /// Mostly head first (forward, circular gaits): the default.
    HeadFirst,
    /// Mostly tail first (backward gait).
    TailFirst,
    /// No preference (sideways, turn in place): only continuity and the initial heading decide.
    Unknown,
}

/// Thresholds of selection, heading and gap filling. Units: m, m², s, rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackParams {
    /// Smallest and largest plausible robot silhouette \[m²\] (absolute bounds).
    pub min_area_m2: f64,
    pub max_area_m2: f64,
    /// The model's silhouette area \[m²\] (Σ link length × width; `process` fills it from the
    /// run's model): blobs outside 0.5–1.8 × this are not the robot.
    pub body_area_m2: Option<f64>,
    /// Allowed relative deviation from the running median area of accepted fixes [-].
    pub area_tolerance: f64,
    /// Smallest ratio of principal axes' lengths (√ of the second-moment eigenvalues) [-].
    pub min_elongation: f64,
    /// Fastest plausible robot speed, for the gate [m/s].
    pub max_speed: f64,
    /// Gate radius added to max_speed·Δt \[m\].
    pub gate_margin: f64,
    /// Longest run of bad frames that is interpolated \[frames\].
    pub max_gap: usize,
    /// Fastest plausible turn, for the heading smoother [rad/s].
    pub max_turn_rate: f64,
    /// Expected direction of travel.
    pub travel: Travel,
    /// Heading of the first fix, overriding the smoother's choice there \[rad\].
    pub initial_heading: Option<f64>,
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            min_area_m2: 0.003,
            max_area_m2: 0.2,
            body_area_m2: None,
            area_tolerance: 0.35,
            min_elongation: 2.0,
            max_speed: 0.6,
            gate_margin: 0.08,
            max_gap: 8,
            max_turn_rate: 3.0,
            travel: Travel::HeadFirst,
            initial_heading: None,
        }
    }
}

/// Status of one output row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Missing,
    Rejected,
    Interpolated,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Missing => "missing",
            Status::Rejected => "rejected",
            Status::Interpolated => "interpolated",
        }
    }
}

/// One trajectory row. Pose fields are `None` where there is no trustworthy value.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackRow {
    pub frame: usize,
    /// Time \[s\].
    pub t: f64,
    /// Silhouette centroid \[m\] and heading towards the head, unwrapped \[rad\].
    pub pose: Option<[f64; 3]>,
    /// Silhouette area \[m²\] (measured rows only).
    pub area: Option<f64>,
    /// The silhouette's equivalent length along its principal axis, √(12 λ₁/A)
    /// ([`Moments::axis_length`]) \[m\] (measured rows only).
    pub axis_length: Option<f64>,
    pub status: Status,
    /// Why the row is not `ok`.
    pub reason: Option<String>,
    /// Index of the chosen candidate in the frame's list (for the overlay).
    pub chosen: Option<usize>,
}

/// The result of tracking with what it had to decide.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub rows: Vec<TrackRow>,
    /// Number of frames where the chosen heading is opposite to the one plain frame-to-frame
    /// continuity from the first fix would have given.
    pub flips_resolved: usize,
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// Pick the robot's blob in every frame.
fn select(frames: &[FrameObs], p: &TrackParams) -> Vec<TrackRow> {
    let mut rows = Vec::with_capacity(frames.len());
    let mut fixes: Vec<(f64, Vector2<f64>)> = Vec::new();
    let mut areas: Vec<f64> = Vec::new();
    for f in frames {
        let mut row = TrackRow {
            frame: f.frame,
            t: f.t,
            pose: None,
            area: None,
            axis_length: None,
            status: Status::Missing,
            reason: None,
            chosen: None,
        };
        if let Some(why) = &f.lost {
            row.reason = Some(why.clone());
            rows.push(row);
            continue;
        }
        if f.candidates.is_empty() {
            row.reason = Some("no blob".into());
            rows.push(row);
            continue;
        }
        let med_area = (areas.len() >= 3).then(|| median(&areas[areas.len().saturating_sub(31)..]));
        let prediction = match fixes.as_slice() {
            [] => None,
            [.., (t1, p1)] if fixes.len() == 1 => Some((*p1, (f.t - t1).abs())),
            [.., (t0, p0), (t1, p1)] => {
                let dt = t1 - t0;
                let vel = if dt > 0.0 {
                    (p1 - p0) / dt
                } else {
                    Vector2::zeros()
                };
                let vel = if vel.norm() > p.max_speed {
                    vel * (p.max_speed / vel.norm())
                } else {
                    vel
                };
                Some((p1 + vel * (f.t - t1), (f.t - t1).abs()))
            }
            _ => None,
        };
        let mut best: Option<(usize, f64)> = None;
        let mut why = Vec::new();
        for (i, c) in f.candidates.iter().enumerate() {
            let m = &c.moments;
            if m.area < p.min_area_m2 || m.area > p.max_area_m2 {
                why.push("area");
                continue;
            }
            if let Some(a0) = p.body_area_m2 {
                if m.area < 0.5 * a0 || m.area > 1.8 * a0 {
                    why.push("area against the model's body");
                    continue;
                }
            }
            if c.outside_region {
                why.push("outside the calibrated region");
                continue;
            }
            if c.glare {
                why.push("glare over the robot");
                continue;
            }
            if m.elongation() < p.min_elongation {
                why.push("elongation");
                continue;
            }
            let mut cost = 0.0;
            if let Some(med) = med_area {
                let rel = (m.area / med).ln().abs();
                if rel > (1.0 + p.area_tolerance).ln() {
                    why.push("area change");
                    continue;
                }
                cost += rel / (1.0 + p.area_tolerance).ln();
            }
            if let Some((pred, dt)) = prediction {
                let gate = p.max_speed * dt + p.gate_margin;
                let d = (m.centroid - pred).norm();
                if d > gate {
                    why.push("outside gate");
                    continue;
                }
                cost += d / gate;
            }
            if best.is_none_or(|(_, b)| cost < b) {
                best = Some((i, cost));
            }
        }
        match best {
            Some((i, _)) => {
                let m = &f.candidates[i].moments;
                row.status = Status::Ok;
                row.pose = Some([m.centroid.x, m.centroid.y, m.axis_angle()]);
                row.area = Some(m.area);
                row.axis_length = Some(m.axis_length());
                row.chosen = Some(i);
                fixes.push((f.t, m.centroid));
                areas.push(m.area);
            }
            None => {
                row.status = Status::Rejected;
                why.sort();
                why.dedup();
                row.reason = Some(format!("no blob fits the robot ({})", why.join(", ")));
            }
        }
        rows.push(row);
    }
    rows
}

/// Wrap to (−π, π].
fn wrap(a: f64) -> f64 {
    unwrap_near(a, 0.0, 2.0 * PI)
}

/// Resolve axis → heading over the ok rows (in place), returning flips resolved.
fn resolve_heading(rows: &mut [TrackRow], p: &TrackParams) -> usize {
    let idx: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.status == Status::Ok)
        .map(|(i, _)| i)
        .collect();
    if idx.is_empty() {
        return 0;
    }
    let axis: Vec<f64> = idx
        .iter()
        .map(|&i| rows[i].pose.map_or(0.0, |q| q[2]))
        .collect();
    let pos: Vec<Vector2<f64>> = idx
        .iter()
        .map(|&i| {
            rows[i]
                .pose
                .map_or(Vector2::zeros(), |q| Vector2::new(q[0], q[1]))
        })
        .collect();
    let t: Vec<f64> = idx.iter().map(|&i| rows[i].t).collect();
    let n = idx.len();
    let sign = match p.travel {
        Travel::HeadFirst => 1.0,
        Travel::TailFirst => -1.0,
        Travel::Unknown => 0.0,
    };
    // Emission: velocity over ±3 fixes, projected on each candidate heading.
    const W: usize = 3;
    const V_NOISE: f64 = 0.01; // m/s: a velocity this size counts as one unit of evidence
    let emission = |k: usize, s: usize| -> f64 {
        if sign == 0.0 {
            return 0.0;
        }
        let (a, b) = (k.saturating_sub(W), (k + W).min(n - 1));
        if b == a || t[b] <= t[a] {
            return 0.0;
        }
        let v = (pos[b] - pos[a]) / (t[b] - t[a]);
        let th = axis[k] + s as f64 * PI;
        let along = v.dot(&Vector2::new(th.cos(), th.sin()));
        -(sign * along / V_NOISE).clamp(-3.0, 3.0)
    };
    let transition = |k: usize, s0: usize, s1: usize| -> f64 {
        let dt = (t[k] - t[k - 1]).abs();
        let d = wrap(axis[k] + s1 as f64 * PI - axis[k - 1] - s0 as f64 * PI);
        // A half-turn faster than the robot can turn is impossible, not merely unlikely.
        if d.abs() > PI / 2.0 && p.max_turn_rate * dt < PI / 2.0 {
            return f64::INFINITY;
        }
        let sigma = p.max_turn_rate * dt + 0.05;
        d * d / (2.0 * sigma * sigma)
    };
    let mut back: Vec<[usize; 2]> = Vec::with_capacity(n);
    let mut cur = [emission(0, 0), emission(0, 1)];
    if let Some(h0) = p.initial_heading {
        for (s, c) in cur.iter_mut().enumerate() {
            if wrap(axis[0] + s as f64 * PI - h0).abs() > PI / 2.0 {
                *c = f64::INFINITY;
            }
        }
    }
    back.push([0, 0]);
    for k in 1..n {
        let mut next = [0.0; 2];
        let mut bk = [0; 2];
        for s1 in 0..2 {
            let (c0, c1) = (cur[0] + transition(k, 0, s1), cur[1] + transition(k, 1, s1));
            let (best, arg) = if c0 <= c1 { (c0, 0) } else { (c1, 1) };
            next[s1] = best + emission(k, s1);
            bk[s1] = arg;
        }
        cur = next;
        back.push(bk);
    }
    let mut s = if cur[0] <= cur[1] { 0 } else { 1 };
    let mut states = vec![0; n];
    for k in (0..n).rev() {
        states[k] = s;
        s = back[k][s];
    }
    // Apply, unwrap, and count disagreements with plain continuity.
    let mut flips = 0;
    let mut prev: Option<f64> = None;
    let mut naive: Option<f64> = None;
    for k in 0..n {
        let th = axis[k] + states[k] as f64 * PI;
        let th = match prev {
            Some(q) => unwrap_near(th, q, 2.0 * PI),
            None => th,
        };
        let nv = match naive {
            Some(q) => unwrap_near(axis[k], q, PI),
            None => th,
        };
        if wrap(th - nv).abs() > PI / 2.0 {
            flips += 1;
        }
        naive = Some(nv);
        prev = Some(th);
        if let Some(q) = rows[idx[k]].pose.as_mut() {
            q[2] = th;
        }
    }
    flips
}

/// Linearly interpolate runs of at most `max_gap` non-ok rows between two ok rows.
fn fill_gaps(rows: &mut [TrackRow], max_gap: usize) {
    let ok: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.status == Status::Ok)
        .map(|(i, _)| i)
        .collect();
    for w in ok.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b - a <= 1 || b - a - 1 > max_gap {
            continue;
        }
        let (Some(pa), Some(pb)) = (rows[a].pose, rows[b].pose) else {
            continue;
        };
        let (ta, tb) = (rows[a].t, rows[b].t);
        for r in &mut rows[a + 1..b] {
            let s = if tb > ta { (r.t - ta) / (tb - ta) } else { 0.5 };
            r.pose = Some([
                pa[0] + s * (pb[0] - pa[0]),
                pa[1] + s * (pb[1] - pa[1]),
                pa[2] + s * (pb[2] - pa[2]),
            ]);
            let was = r.status.as_str();
            let why = r.reason.take().unwrap_or_default();
            r.reason = Some(format!("{was}: {why}"));
            r.status = Status::Interpolated;
        }
    }
}

/// The whole tracking stage.
pub fn track(frames: &[FrameObs], p: &TrackParams) -> Track {
    let mut rows = select(frames, p);
    let flips_resolved = resolve_heading(&mut rows, p);
    fill_gaps(&mut rows, p.max_gap);
    Track {
        rows,
        flips_resolved,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polygon_moments;

    fn body_at(x: f64, y: f64, th: f64, len: f64, wid: f64) -> Candidate {
        let (c, s) = (th.cos(), th.sin());
        let pt = |a: f64, b: f64| Vector2::new(x + c * a - s * b, y + s * a + c * b);
        let poly = vec![
            pt(-len / 2.0, -wid / 2.0),
            pt(len / 2.0, -wid / 2.0),
            pt(len / 2.0, wid / 2.0),
            pt(-len / 2.0, wid / 2.0),
        ];
        Candidate {
            moments: polygon_moments(&poly).unwrap(),
            contour_px: vec![],
            glare: false,
            outside_region: false,
            posture: None,
        }
    }

    #[test]
    fn heading_follows_travel_and_glare_is_rejected() {
        // A robot swimming towards −x (heading π), with a round glare blob in frame 10.
        let mut frames = Vec::new();
        for i in 0..60 {
            let t = i as f64 / 15.0;
            let mut cands = vec![body_at(
                2.0 - 0.05 * t,
                1.0,
                0.02 * (t * 3.0).sin(),
                0.5,
                0.04,
            )];
            if i == 10 {
                cands = vec![body_at(1.0, 0.5, 0.0, 0.15, 0.15)];
            }
            if i == 20 {
                cands.push(body_at(0.3, 0.3, 1.0, 0.5, 0.04)); // far away decoy
            }
            frames.push(FrameObs {
                frame: i,
                t,
                lost: None,
                candidates: cands,
            });
        }
        let tr = track(&frames, &TrackParams::default());
        assert_eq!(tr.rows[10].status, Status::Interpolated);
        assert_eq!(tr.rows[20].chosen, Some(0));
        for r in &tr.rows {
            let th = r.pose.unwrap()[2];
            assert!(wrap(th - PI).abs() < 0.1, "frame {}: {th}", r.frame);
        }
    }

    #[test]
    fn a_blob_outside_the_calibrated_region_is_never_the_robot() {
        let frames: Vec<FrameObs> = (0..20)
            .map(|i| {
                let mut c = body_at(1.0 + 0.01 * i as f64, 1.0, 0.0, 0.5, 0.04);
                c.outside_region = i >= 10;
                FrameObs {
                    frame: i,
                    t: i as f64 / 15.0,
                    lost: None,
                    candidates: vec![c],
                }
            })
            .collect();
        let p = TrackParams {
            max_gap: 0,
            ..TrackParams::default()
        };
        let tr = track(&frames, &p);
        assert!(tr.rows[..10].iter().all(|r| r.status == Status::Ok));
        for r in &tr.rows[10..] {
            assert_eq!(r.status, Status::Rejected);
            assert!(r
                .reason
                .as_deref()
                .is_some_and(|w| w.contains("outside the calibrated region")));
        }
    }

    #[test]
    fn initial_heading_overrides_travel() {
        let frames: Vec<_> = (0..30)
            .map(|i| {
                let t = i as f64 / 15.0;
                FrameObs {
                    frame: i,
                    t,
                    lost: None,
                    candidates: vec![body_at(1.0 + 0.05 * t, 1.0, 0.0, 0.5, 0.04)],
                }
            })
            .collect();
        let p = TrackParams {
            initial_heading: Some(PI),
            ..Default::default()
        };
        let tr = track(&frames, &p);
        assert!(tr
            .rows
            .iter()
            .all(|r| wrap(r.pose.unwrap()[2] - PI).abs() < 1e-9));
    }
}
