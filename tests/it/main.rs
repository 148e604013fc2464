//! Integration tests, one binary with topic modules.

mod batch;
mod browser;
mod calibrate;
mod cli;
mod clock;
mod compare;
mod coverage;
mod diagnose;
mod docs;
mod effect_example;
mod experiment;
mod fuzz;
mod physics;
mod practice;
mod realism;
mod reliability;
mod stages;
mod vision;
