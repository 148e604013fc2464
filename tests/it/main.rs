//! Integration tests, one binary with topic modules.

mod physics;
mod cli;
mod vision;
