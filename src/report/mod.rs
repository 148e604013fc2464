//! Presentation: figures (plotters), HTML pages, JSON documents and terminal tables made from
//! the typed results of `estimate` and `vision`.

pub mod calib_page;
pub mod diagnosis;
pub mod experiment;
pub mod figure;
pub mod html;
pub mod tables;

use std::path::PathBuf;

/// Errors of the presentation layer: a figure that cannot be drawn, a file that cannot be
/// read back or written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// plotters could not draw (its message).
    #[error("{}: cannot draw: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A figure of a run needs its comparison, which failed.
    #[error(transparent)]
    Estimate(#[from] crate::estimate::EstimateError),
    #[error(transparent)]
    Write(#[from] crate::output::WriteError),
    /// A saved diagnosis document that is not what `diagnose --json` writes.
    #[error("not a diagnosis document: {0}")]
    Doc(String),
}
