//! Integration tests, one binary with topic modules.

mod batch;
mod cli;
mod compare;
mod diagnose;
mod physics;
mod vision;
