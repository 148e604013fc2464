//! Errors of the estimation: runs that cannot be compared, fits that cannot run, searches that
//! were asked for nothing.

use crate::dynamics::DynError;
use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EstimateError {
    /// The track has no `ok` row.
    #[error("{}: the track has no `ok` rows: nothing was tracked (see its .track.json for why)", track.display())]
    NothingTracked { track: PathBuf },
    /// The track is shorter than one period of its gait.
    #[error("{}: the track covers {covered_s:.2} s, shorter than one gait period ({period_s:.2} s of `{gait}`): too short to compare", track.display())]
    TooShort {
        track: PathBuf,
        covered_s: f64,
        period_s: f64,
        gait: String,
    },
    /// Fewer than three tracked rows.
    #[error("{}: only {ok_rows} ok rows; nothing to compare", track.display())]
    TooFewRows { track: PathBuf, ok_rows: usize },
    #[error("no runs to fit")]
    NoRuns,
    /// A search or a cross-validation that needs more (different) runs than it was given.
    #[error("{0}")]
    TooFewRuns(String),
    /// A request that would search nothing.
    #[error("{0}")]
    NothingToSearch(String),
    #[error("the simulation fails at the initial parameters")]
    InitialSimulation,
    #[error("the simulation failed at the optimum")]
    OptimumSimulation,
    #[error("the baseline fit failed")]
    BaselineFit,
    /// A self-test run whose injected model cannot be simulated.
    #[error("{run}: the injected model cannot be simulated: {source}")]
    Injected { run: String, source: DynError },
    /// Noise of a self-test with an impossible spread.
    #[error("{0}")]
    Noise(#[from] rand_distr::NormalError),
    #[error(transparent)]
    Dynamics(#[from] DynError),
}
