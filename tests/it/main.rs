//! Integration tests, one binary with topic modules.

mod batch;
mod browser;
mod cli;
mod clock;
mod compare;
mod diagnose;
mod effect_example;
mod experiment;
mod fuzz;
mod physics;
mod practice;
mod realism;
mod stages;
mod reliability;
mod vision;
