//! `eeltrack`, the command line users run. Exit codes: 0 success, 1 a failure with its
//! message, 2 a usage error (from clap).
//!
//! Dispatch only. The commands that never touch an image (`simulate`, `fit`, `diagnose`,
//! `--help`, `--version`) run here; this executable does not link OpenCV's video and
//! image-codec modules, whose dependency closure on Debian (FFmpeg, GStreamer, GDAL, …: 240
//! shared libraries) costs 0.3 s of dynamic loading at every start. The commands that read or
//! write frames (`process`, `compare`, `batch`, `render`, `calibrate`) replace this process
//! with `eeltrack-vision`, the same command line linked with all of it, installed beside this
//! executable.

mod cli;
#[allow(dead_code)]
mod hiargs;
#[allow(dead_code)]
mod progress;
// Both executables share the commands; this one calls only those that need no OpenCV module
// beyond the core, so the linker leaves the others (and their libraries) out.
#[allow(dead_code)]
mod commands;

use clap::Parser;
use cli::{Cli, Command};
use std::process::ExitCode;

/// The executable that runs the commands reading or writing frames.
const VISION_EXE: &str = "eeltrack-vision";

fn main() -> ExitCode {
    // An interrupted job removes the temporaries it was writing (`output`).
    let _ = eeltrack::output::remove_temporaries_on_signal();
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate(a) => cli::finish(commands::run_simulate(a)),
        Command::Fit(a) => cli::finish(commands::run_fit(a)),
        Command::Diagnose(a) => cli::finish(commands::run_diagnose(a)),
        _ => hand_over(),
    }
}

/// Replace this process by `eeltrack-vision` with the same arguments, telling it which sources
/// this executable was built from (it refuses to run for another build).
fn hand_over() -> ExitCode {
    let exe = match std::env::current_exe() {
        Ok(p) => p.with_file_name(VISION_EXE),
        Err(e) => {
            eprintln!("eeltrack: error: cannot locate this executable to find {VISION_EXE}: {e}");
            return ExitCode::from(1);
        }
    };
    if !exe.is_file() {
        eprintln!(
            "eeltrack: error: this command runs in `{VISION_EXE}`, which is missing beside this \
             executable ({}); build both with `cargo build --release` (or install both with \
             `cargo install --path .`)",
            exe.display()
        );
        return ExitCode::from(1);
    }
    let mut cmd = std::process::Command::new(&exe);
    cmd.args(std::env::args_os().skip(1))
        .env(cli::SOURCE_ID_VAR, cli::SOURCE_ID);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        let e = cmd.exec();
        eprintln!("eeltrack: error: cannot start {}: {e}", exe.display());
        ExitCode::from(1)
    }
    #[cfg(not(unix))]
    match cmd.status() {
        Ok(s) => ExitCode::from(s.code().unwrap_or(1).clamp(0, 255) as u8),
        Err(e) => {
            eprintln!("eeltrack: error: cannot start {}: {e}", exe.display());
            ExitCode::from(1)
        }
    }
}
