//! Errors of the dynamics: bad model or gait files, and integration failures.

use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DynError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: field `{field}`: {message}", path.display())]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{}: line {line}: {message}", path.display())]
    Csv {
        path: PathBuf,
        line: u64,
        message: String,
    },
    #[error("unknown gait `{name}`; expected one of {}, replay", known.join(", "))]
    UnknownGait {
        name: String,
        known: Vec<&'static str>,
    },
    #[error("gait: {0}")]
    Gait(String),
    /// A gait value outside its range.
    #[error("gait: {0}")]
    GaitValue(crate::limits::LimitError),
    /// A setting outside its range.
    #[error("{0}")]
    Range(#[from] crate::limits::LimitError),
    #[error("simulation diverged at t = {time:.6} s: link {link} has a non-finite {quantity}; try a smaller step or tolerance, or check the model's parameters")]
    NonFinite {
        time: f64,
        link: usize,
        quantity: &'static str,
    },
    #[error("integrator: step size underflow at t = {time:.6} s (h = {step:e} s) after {rejections} rejected steps")]
    StepUnderflow {
        time: f64,
        step: f64,
        rejections: usize,
    },
    /// A request beyond what one job may ask (see `crate::limits`) or an invalid setting.
    #[error("{0}")]
    Limit(String),
    #[error("the integration needs more than {limit} steps (at t = {time:.3} s): the gait is too fast, the tolerance too tight or the step too small for this duration")]
    StepBudget { time: f64, limit: usize },
    #[error("effect `{effect}`: {message}")]
    Effect { effect: String, message: String },
}
