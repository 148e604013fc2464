//! The commands as library functions: the only code that decides file names, writes outputs
//! beside their inputs, and turns errors into messages for the terminal. Each command is a job
//! here with a typed configuration (`ProcessJob`, `CompareJob`, `FitJob`, `DiagnoseJob`,
//! `BatchJob`, `SimulateJob`, `RenderJob`, `CalibrateJob`); the binary turns its arguments into
//! one, runs it and prints what it returns. Every job checks its outputs against its inputs
//! (and against each other) with [`check_outputs`] before any work.

pub mod batch;
pub mod calibrate;
pub mod compare;
pub mod diagnose;
pub mod fit;
pub mod overlay;
pub mod process;
pub mod render;
pub mod simulate;

use std::path::{Path, PathBuf};

/// Refuse, before any work, outputs that would overwrite one of the job's inputs or another
/// of its outputs, or replace anything but a regular file. Each output comes with its flag;
/// an output not asked for is `None`.
pub fn check_outputs(
    outputs: &[(Option<&Path>, &str)],
    inputs: &[&Path],
) -> Result<(), crate::output::WriteError> {
    let outs: Vec<(&Path, &str)> = outputs
        .iter()
        .filter_map(|(p, f)| p.map(|p| (p, *f)))
        .collect();
    crate::output::check_outputs(&outs, inputs)
}

/// The files every run of a job was read from (tracks, sidecars, postures, run descriptions,
/// model files, command logs).
pub fn run_inputs(runs: &[crate::estimate::run::Run]) -> Vec<&Path> {
    runs.iter()
        .flat_map(|r| r.inputs.iter().map(PathBuf::as_path))
        .collect()
}

/// `--effect`s added to a model's effects; an effect named twice (two `--effect`s, or one the
/// model file has already) is refused.
pub fn add_effects(
    list: &mut Vec<crate::dynamics::effects::catalog::EffectInstance>,
    extra: &[crate::dynamics::effects::catalog::EffectInstance],
) -> Result<(), crate::dynamics::effects::catalog::EffectError> {
    list.extend(extra.iter().cloned());
    crate::dynamics::effects::catalog::check_unique(list)
}
