//! Vision: frames → blobs → the robot's silhouette in pool coordinates → a trajectory, the
//! camera calibration, and the synthetic renderer that makes frames with a known truth.

pub mod calib;
pub mod clock;
pub mod cv;
pub mod detect;
pub mod layout;
pub mod link_lengths;
pub mod markers;
pub mod phase;
pub mod pipeline;
pub mod posture;
pub mod posture_csv;
pub mod posture_track;
pub mod render;
pub mod sidecar;
pub mod track;
pub mod track_csv;
