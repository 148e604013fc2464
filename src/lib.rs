//! eeltrack: track a robot eel in pool video, simulate its gait with the REEL II model, and
//! compare the two. See ARCHITECTURE.md for the map.

pub mod batch;
pub mod calib;
pub mod compare;
pub mod dynamics;
pub mod geometry;
pub mod limits;
pub mod output;
pub mod plot;
pub mod process;
pub mod render;
pub mod vision;
