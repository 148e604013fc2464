//! Vision: frames → blobs → the robot's silhouette in pool coordinates → a trajectory.

pub mod cv;
pub mod detect;
pub mod pipeline;
pub mod posture;
pub mod track;
