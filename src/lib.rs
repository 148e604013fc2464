//! eeltrack: track a robot eel in pool video, simulate its gait with the REEL II model, and
//! compare the two. See ARCHITECTURE.md for the map.

pub mod dynamics;
pub mod geometry;
