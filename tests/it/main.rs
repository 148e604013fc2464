//! Integration tests, one binary with topic modules.

mod cli;
mod compare;
mod physics;
mod vision;
