//! The posture along a track: each tracked frame's blob chain ([`super::posture`]) turned head
//! first with the track's heading, judged against the silhouette, interpolated where the track
//! is — the rows of `<stem>.posture.csv`.

use super::posture::wrap;
use super::track::{FrameObs, Track};
use nalgebra::Vector2;

/// Status of a posture row: as the track's, and `rejected` also when the chain does not
/// explain the silhouette.
pub use super::track::Status;

/// The posture of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PostureRow {
    pub frame: usize,
    /// \[s\]
    pub t: f64,
    /// Joint angles φ₁…φ_{N−1}, head to tail \[rad\].
    pub phi: Option<Vec<f64>>,
    /// Silhouette length along the chain \[m\].
    pub length: Option<f64>,
    /// Silhouette area \[m²\].
    pub area: Option<f64>,
    /// RMS distance of the silhouette to the chain \[m\].
    pub residual: Option<f64>,
    pub status: Status,
    /// The chain from the head, in the pool \[m\] (for the overlay).
    pub chain: Option<Vec<Vector2<f64>>>,
}

/// Share of the silhouette's area farther than a body width from the chain above which the
/// chain is not the body's posture (a fold the fit missed, something merged with the robot).
pub const MAX_OUTSIDE_SHARE: f64 = 0.05;
/// Largest RMS distance to the chain, in body widths: an evenly covered link gives 1/√12 ≈
/// 0.29 of its width, blur a little more; half a width means pixels the chain does not pass
/// through.
pub const MAX_RMS_WIDTHS: f64 = 0.5;

/// Per-frame postures along a track: the chosen blob's chain turned head first with the
/// track's heading; interpolated track rows get joint angles interpolated between the `ok`
/// postures around them (none when either side is not `ok`).
pub fn posture_rows(frames: &[FrameObs], track: &Track, width_m: f64) -> Vec<PostureRow> {
    let by_frame: std::collections::HashMap<usize, &FrameObs> =
        frames.iter().map(|f| (f.frame, f)).collect();
    let mut rows: Vec<PostureRow> = track
        .rows
        .iter()
        .map(|r| {
            let mut row = PostureRow {
                frame: r.frame,
                t: r.t,
                phi: None,
                length: None,
                area: None,
                residual: None,
                status: r.status,
                chain: None,
            };
            if r.status != Status::Ok {
                return row;
            }
            let cand = r
                .chosen
                .and_then(|i| by_frame.get(&r.frame).and_then(|f| f.candidates.get(i)));
            let (Some(c), Some(pose)) = (cand, r.pose) else {
                row.status = Status::Missing;
                return row;
            };
            row.area = Some(c.moments.area);
            let Some(bp) = &c.posture else {
                row.status = Status::Missing;
                return row;
            };
            let chain = bp.head_first(pose[2]);
            row.residual = Some(chain.rms_m);
            row.length = Some(chain.length_m);
            if chain.outside_share > MAX_OUTSIDE_SHARE || chain.rms_m > MAX_RMS_WIDTHS * width_m {
                row.status = Status::Rejected;
                return row;
            }
            row.phi = Some(chain.joint_angles());
            row.chain = Some(chain.points);
            row
        })
        .collect();
    // Interpolated track rows between two ok postures.
    let ok: Vec<usize> = (0..rows.len())
        .filter(|&i| rows[i].status == Status::Ok)
        .collect();
    for w in ok.windows(2) {
        let (a, b) = (w[0], w[1]);
        for i in a + 1..b {
            if rows[i].status != Status::Interpolated {
                continue;
            }
            let (pa, pb) = (rows[a].phi.clone(), rows[b].phi.clone());
            if let (Some(pa), Some(pb)) = (pa, pb) {
                let s = (rows[i].t - rows[a].t) / (rows[b].t - rows[a].t);
                rows[i].phi = Some(
                    pa.iter()
                        .zip(&pb)
                        .map(|(x, y)| x + s * wrap(y - x))
                        .collect(),
                );
            }
        }
    }
    for r in &mut rows {
        if r.status == Status::Interpolated && r.phi.is_none() {
            r.status = Status::Missing;
        }
    }
    rows
}
