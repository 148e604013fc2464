//! Integration tests, one binary with topic modules.

mod cli;
mod physics;
mod vision;
