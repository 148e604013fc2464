//! The tracker's sidecar, `<stem>.track.json` beside a track: what `process` writes
//! ([`Sidecar`]: provenance, parameters, counts, the clock's repairs, the head/tail decision,
//! every frame not ok, the posture's provenance, the measured body) and what the jobs that
//! read a track take back from it ([`SidecarRead`]), in one place.

use crate::vision::calib::Calibration;
use crate::vision::clock::{RepairedGap, RepeatedFrame};
use crate::vision::cv::EdgeParams;
use crate::vision::link_lengths::BodyMeasurement;
use crate::vision::pipeline::BodyPrior;
use crate::vision::track::{TrackParams, Travel};
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Provenance and summary written beside the track.
#[derive(Debug, Clone, Serialize)]
pub struct Sidecar {
    pub tool: BTreeMap<&'static str, String>,
    pub input: InputInfo,
    pub calibration: Calibration,
    pub parameters: Parameters,
    pub counts: BTreeMap<&'static str, usize>,
    pub dropped_frames: Vec<usize>,
    /// Capture slots missing from the container, found from the motion (the frame numbers
    /// are the file's; every frame from `frame` on is `slots_missed` slots later than its
    /// number says, and its `t` says so).
    pub repaired_gaps: Vec<RepairedGap>,
    /// Frames the motion shows to repeat their predecessor's picture (also in
    /// `dropped_frames`, status `missing`), with the evidence.
    pub repeated_frames: Vec<RepeatedFrame>,
    pub flips_resolved: usize,
    /// How head and tail were told apart when the run's gait gives no direction of travel.
    pub head_tail: Option<HeadTail>,
    pub issues: Vec<Issue>,
    pub output: PathBuf,
    /// The posture CSV and how it was made.
    pub posture: PostureInfo,
    /// The body as the video measured it ([`crate::vision::link_lengths`]): each link's
    /// length head to tail with its 95 % interval, against the model file's; `null` when too
    /// few frames had a posture.
    pub body: Option<BodyMeasurement>,
}

impl Sidecar {
    /// Why no frame was tracked: the commonest reasons of the frames' statuses.
    pub fn nothing_tracked(&self) -> String {
        let mut why: BTreeMap<&str, usize> = BTreeMap::new();
        for i in &self.issues {
            *why.entry(i.reason.as_str()).or_default() += 1;
        }
        let mut why: Vec<(&str, usize)> = why.into_iter().collect();
        why.sort_by_key(|w| std::cmp::Reverse(w.1));
        let top: Vec<String> = why
            .iter()
            .take(3)
            .map(|(r, n)| format!("{n} frames: {r}"))
            .collect();
        format!(
            "no frame of {} was tracked ({}); check the calibration, the thresholds (--config) and that the robot is in view",
            self.input.frames,
            if top.is_empty() { "no frames".into() } else { top.join("; ") }
        )
    }
}

/// Provenance of the posture CSV.
#[derive(Debug, Clone, Serialize)]
pub struct PostureInfo {
    pub output: PathBuf,
    /// `"chain fit to the coverage"` (background detector) or `"none"` (edge detector: no
    /// coverage, every row `missing`).
    pub method: &'static str,
    /// The chain's links' lengths, head to tail \[m\] (the run's model's, or the measured ones when
    /// the posture was re-fitted with them: `body.posture_refit`).
    pub link_lengths_m: Vec<f64>,
    /// Quality gates: largest share of the silhouette farther than a body width from the
    /// chain, largest RMS distance in body widths.
    pub max_outside_share: f64,
    pub max_rms_widths: f64,
    pub counts: BTreeMap<&'static str, usize>,
    /// Median RMS distance of the ok rows to their chain \[m\].
    pub median_residual_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct InputInfo {
    pub path: PathBuf,
    pub sha256: String,
    pub frames: usize,
    pub fps: f64,
    pub width: i32,
    pub height: i32,
}

#[derive(Debug, Clone, Serialize)]
pub struct Parameters {
    pub edges: EdgeParams,
    pub track: TrackParams,
    /// The robot's size the detector and the gates used (from the run's model, else `reel2`).
    pub body: BodyPrior,
    pub fps_override: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Issue {
    pub frame: usize,
    pub status: &'static str,
    pub reason: String,
}

/// How the head was told from the tail by the run's simulation.
#[derive(Debug, Clone, Serialize)]
pub struct HeadTail {
    /// `"simulated travel"` (the simulated body swims mostly head or tail first),
    /// `"commanded phase"` (both readings of the joint angles compared with the commands at
    /// lags within the run's `[sync] max_offset_s`), `"comparison"` (without joint angles:
    /// both assignments compared with the simulation, the better kept), or `"none"`.
    pub method: &'static str,
    /// The direction of travel the simulation showed, when it showed one.
    pub travel: Option<Travel>,
    /// With `"comparison"` or `"commanded phase"`: the track's headings were turned by π.
    pub flipped: bool,
    /// Both assignments fit alike (`"comparison"`: within `jobs::process::HEAD_TAIL_TIE`; `"commanded
    /// phase"`: mean squares within `jobs::process::HEAD_TAIL_PHASE_RATIO`); the motion cannot tell the
    /// head, and the headings may be off by π.
    pub ambiguous: bool,
    /// With `"commanded phase"`: the lag of the measured joint angles behind the commands in
    /// the reading kept \[s\].
    pub lag_s: Option<f64>,
    /// With `"commanded phase"`: the bound on the video–commands offset searched \[s\] (the
    /// run description's `[sync] max_offset_s`).
    pub max_offset_s: Option<f64>,
    /// The numbers behind the choice, in words.
    pub detail: String,
}

impl HeadTail {
    /// The warning a user must see when the head could not be told from the tail.
    pub fn warning(&self, video: &Path) -> Option<String> {
        self.ambiguous.then(|| ambiguous_head_warning(video))
    }
}

/// What to say of a video whose head could not be told from its tail by the motion.
pub const AMBIGUOUS_HEAD: &str = "the gait looks the same from either end, so the motion cannot tell the robot's head from its tail; the headings may be off by π (give --initial-heading or --travel, or mark the head)";

/// [`AMBIGUOUS_HEAD`], of `video`.
pub fn ambiguous_head_warning(video: &Path) -> String {
    format!("{}: {AMBIGUOUS_HEAD}", video.display())
}

/// What a job reading a track takes back from its sidecar. Each part is read on its own: one
/// that is missing or damaged is `None` (or empty) and the others are still read.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct SidecarRead {
    #[serde(default, deserialize_with = "lenient")]
    pub input: Option<PathOf>,
    #[serde(default, deserialize_with = "lenient")]
    pub calibration: Option<PathOf>,
    /// The body as the video measured it.
    #[serde(default, deserialize_with = "lenient")]
    pub body: Option<BodyMeasurement>,
    #[serde(default, deserialize_with = "lenient")]
    pub head_tail: Option<HeadTailRead>,
    #[serde(default, deserialize_with = "lenient")]
    pub issues: Option<Vec<IssueRead>>,
}

/// The `path` of the sidecar's `input` (the video) or `calibration`.
#[derive(Debug, Clone, Deserialize)]
pub struct PathOf {
    pub path: PathBuf,
}

/// The head/tail decision as read back.
#[derive(Debug, Clone, Deserialize)]
pub struct HeadTailRead {
    pub ambiguous: bool,
}

/// A frame that is not ok, as read back.
#[derive(Debug, Clone, Deserialize)]
pub struct IssueRead {
    pub frame: usize,
    pub status: String,
    #[serde(default)]
    pub reason: String,
}

/// A part of the sidecar that does not read as `T` is `None`, not an error of the whole.
fn lenient<'de, D: Deserializer<'de>, T: serde::de::DeserializeOwned>(
    d: D,
) -> Result<Option<T>, D::Error> {
    let v = serde_json::Value::deserialize(d)?;
    Ok(serde_json::from_value(v).ok())
}

impl SidecarRead {
    /// The sidecar at `path`; `None` when there is none or it is not JSON.
    pub fn read(path: &Path) -> Option<SidecarRead> {
        let text = std::fs::read_to_string(path).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// The video and calibration the track was made from, when both are recorded.
    pub fn video(&self) -> Option<(PathBuf, PathBuf)> {
        Some((
            self.input.as_ref()?.path.clone(),
            self.calibration.as_ref()?.path.clone(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_damaged_part_leaves_the_others_readable() {
        let j = r#"{"input": {"path": "v.avi", "sha256": "x", "frames": 3},
                    "calibration": {"path": "v.calib.toml"},
                    "body": {"link_lengths_m": "not a list"},
                    "head_tail": {"method": "comparison", "ambiguous": true},
                    "issues": [{"frame": 3, "status": "missing", "reason": "no blob"}]}"#;
        let r: SidecarRead = serde_json::from_str(j).unwrap();
        assert_eq!(
            r.video(),
            Some((PathBuf::from("v.avi"), PathBuf::from("v.calib.toml")))
        );
        assert!(r.body.is_none(), "a damaged body is no body");
        assert!(r.head_tail.as_ref().unwrap().ambiguous);
        let issues = r.issues.unwrap();
        assert_eq!((issues[0].frame, issues[0].status.as_str()), (3, "missing"));
        let bare: SidecarRead = serde_json::from_str(r#"{"input": {"path": 7}}"#).unwrap();
        assert!(bare.video().is_none() && bare.issues.is_none());
    }
}
