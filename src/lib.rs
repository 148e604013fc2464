//! eeltrack: track a robot eel in pool video, simulate its gait with the REEL II model, and
//! compare the two. See ARCHITECTURE.md for the map; the folders are the layers:
//! [`dynamics`] (pure physics) and [`vision`] (frames → track) compute, [`estimate`] fits and
//! diagnoses on typed data, [`report`] formats, [`jobs`] names files and runs the commands.

pub mod dynamics;
pub mod estimate;
pub mod geometry;
pub mod jobs;
pub mod limits;
pub mod loads;
pub mod names;
pub mod output;
pub mod report;
pub mod vision;
