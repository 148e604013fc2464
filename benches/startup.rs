//! Start-up benchmark (issue 13), a hyperfine-style loop: wall time of whole invocations of the
//! built executables, median of 30 after 3 warm-ups. Targets: `eeltrack --version` ≤ 30 ms,
//! `eeltrack simulate --duration 20` ≤ 40 ms. For comparison, `eeltrack-vision --version`: the
//! same command line linked with OpenCV's video and image modules (their Debian dependency
//! closure is what `eeltrack` no longer loads for image-free commands).
//!
//! `cargo bench --bench startup`

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

const WARMUP: usize = 3;
const RUNS: usize = 30;

/// Median, minimum and 90th percentile wall time [ms] of `exe args`.
fn time(exe: &str, args: &[&str]) -> (f64, f64, f64) {
    let once = || {
        let t = Instant::now();
        let status = Command::new(exe)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .expect("the executable starts");
        assert!(status.success(), "{exe} {args:?} failed");
        t.elapsed().as_secs_f64() * 1e3
    };
    for _ in 0..WARMUP {
        once();
    }
    let mut ms: Vec<f64> = (0..RUNS).map(|_| once()).collect();
    ms.sort_by(f64::total_cmp);
    (ms[RUNS / 2], ms[0], ms[(RUNS * 9) / 10])
}

fn report(what: &str, target_ms: Option<f64>, (median, min, p90): (f64, f64, f64)) {
    let verdict = match target_ms {
        Some(t) if median <= t => format!("  (target ≤ {t} ms: met)"),
        Some(t) => format!("  (target ≤ {t} ms: MISSED)"),
        None => String::new(),
    };
    println!("{what:<44} median {median:7.1} ms  min {min:7.1} ms  p90 {p90:7.1} ms{verdict}");
}

fn main() {
    let eeltrack = env!("CARGO_BIN_EXE_eeltrack");
    let vision = env!("CARGO_BIN_EXE_eeltrack-vision");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let out = dir.path().join("sim.csv");
    let out = out.to_str().expect("a UTF-8 path");
    assert!(Path::new(vision).exists());
    report(
        "eeltrack --version",
        Some(30.0),
        time(eeltrack, &["--version"]),
    );
    report(
        "eeltrack simulate --duration 20",
        Some(40.0),
        time(eeltrack, &["simulate", "--duration", "20", "-o", out]),
    );
    report(
        "eeltrack-vision --version (all of OpenCV)",
        None,
        time(vision, &["--version"]),
    );
}
