//! `eeltrack-vision`: the whole command line, linked with OpenCV's video and image modules.
//! `eeltrack` hands every command that reads or writes frames to this executable (see
//! `src/bin/eeltrack/main.rs`); run directly, it behaves exactly like `eeltrack`.

#[path = "../eeltrack/cli.rs"]
mod cli;
#[path = "../eeltrack/commands.rs"]
mod commands;
#[path = "../eeltrack/hiargs.rs"]
mod hiargs;
#[path = "../eeltrack/progress.rs"]
mod progress;

use clap::Parser;
use cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
    // An interrupted job removes the temporaries it was writing (`output`).
    let _ = eeltrack::output::remove_temporaries_on_signal();
    if let Some(id) = std::env::var_os(cli::SOURCE_ID_VAR) {
        if id != cli::SOURCE_ID {
            eprintln!(
                "eeltrack: error: `eeltrack` and `eeltrack-vision` come from different builds; \
                 rebuild both with `cargo build --release`"
            );
            return ExitCode::from(1);
        }
    }
    let cli = Cli::parse();
    let r = match cli.command {
        Command::Process(a) => commands::run_process(a),
        Command::Simulate(a) => commands::run_simulate(a),
        Command::Render(a) => commands::run_render(a),
        Command::Compare(a) => commands::run_compare(a),
        Command::Fit(a) => commands::run_fit(a),
        Command::Batch(a) => commands::run_batch(a),
        Command::Diagnose(a) => commands::run_diagnose(a),
        Command::Calibrate(a) => commands::run_calibrate(a),
    };
    cli::finish(r)
}
