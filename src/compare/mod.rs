//! Model against measurement: runs, the fit, the metrics, the report.

pub mod cmd;
pub mod diagnose;
pub mod fit;
pub mod metrics;
pub mod model;
pub mod report;
pub mod resid;
pub mod run;
pub mod selftest;
