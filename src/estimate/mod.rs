//! Model against measurement on typed data: runs, the model and its parameters, the fit, the
//! metrics, the residual tests, the diagnosis and its self-test. Nothing here names a file of
//! its own, formats a report or touches OpenCV (the run loader reads the files it is given).

pub mod coverage;
pub mod diagnose;
pub mod error;
pub mod figures;
pub mod fit;
pub mod intervals;
pub mod joints;
pub mod lm;
pub mod metrics;
pub mod model;
pub mod noise;
pub mod resid;
pub mod run;
pub mod selftest;
pub mod silhouette;

pub use error::EstimateError;
