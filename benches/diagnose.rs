//! Diagnose benchmark (issues 5, 11, 27), a bench command (one run is seconds to minutes, too
//! long for criterion's repeated sampling), measuring what a user runs: the `eeltrack
//! diagnose` command, with its defaults, on tracks and postures that `eeltrack process`
//! wrote at its defaults (with the run description beside each video, as a user has it).
//! Case 1: RUNS synthetic runs (default 10) of DURATION s (default 20) over the three gaits,
//! with a hidden current (`HIDDEN=NAME:P=V,...` hides another effect). Case 2: the six
//! practice runs of `../shared/practice` (independent physics and footage) together.
//! Prints the wall time of the `diagnose` command alone (processing is not timed; BENCH_DIR
//! keeps the processed runs between invocations). `cargo bench --bench diagnose`.

use eeltrack::dynamics::effects::catalog::{build, EffectInstance};
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::vision::render::{frames_from_simulation, render, Scene};

fn main() {
    let n: usize = std::env::var("RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let secs: f64 = std::env::var("DURATION")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20.0);
    // BENCH_DIR keeps the rendered runs between invocations (rendering is not what is timed).
    let tmp = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("BENCH_DIR").map(std::path::PathBuf::from);
    let root = keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());
    // HIDDEN: the effect hidden in the runs (default the current, whose renders keep
    // their untagged directory).
    const CURRENT: &str = "current:V_x=0.008,V_y=-0.006";
    let hidden = std::env::var("HIDDEN").unwrap_or_else(|_| CURRENT.to_string());
    let tag = if hidden == CURRENT {
        String::new()
    } else {
        format!("-{}", hidden.replace([':', ',', '='], "_"))
    };
    let dir = root.join(format!("runs{n}x{secs}{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    let (body, fx) = build(
        &Body::reel2(),
        &[EffectInstance::parse(&hidden).expect("HIDDEN: an effect as NAME:P=V,...")],
    );
    let gaits = [
        (GaitKind::Forward, [0.5, 0.6, 0.2]),
        (GaitKind::Circular, [1.5, 1.3, 0.0]),
        (GaitKind::Backward, [2.4, 1.2, 0.1]),
    ];
    let mut tracks = Vec::new();
    for i in 0..n {
        let (kind, start) = gaits[i % 3];
        let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), 4));
        let scene = Scene {
            seed: i as u64 + 1,
            ..Scene::default()
        };
        let cfg = SimConfig {
            duration: secs,
            rate: scene.fps,
            start: Start::Observed(start),
            ..Default::default()
        };
        let sim = simulate(&body, &fx, &gait, &cfg).unwrap();
        let p = |ext: &str| dir.join(format!("r{i}.{ext}"));
        if p("track.csv").exists() {
            tracks.push(p("track.csv"));
            continue;
        }
        render(
            &scene,
            &body,
            &frames_from_simulation(&body, &sim),
            &p("avi"),
            &p("truth.csv"),
            &p("calib.toml"),
        )
        .unwrap();
        std::fs::write(
            p("run.toml"),
            format!("[gait]\nname = \"{}\"\nduration = {secs}\n", kind.name()),
        )
        .unwrap();
        process_as_user(&p("avi"));
        tracks.push(p("track.csv"));
    }
    let (wall, d) = diagnose_as_user(&tracks, &dir.join("diagnosis.json"));
    println!(
        "diagnose: {n} runs of {secs} s, hidden {hidden}: `eeltrack diagnose` {wall:.1} s (target ≤ 10 s); selected {}; timing {}",
        d["selected"], d["timing_s"]
    );
    practice(keep.as_deref());
}

/// The practice set: six 12 s runs, tracked by `process` at default settings (not timed), then
/// diagnosed with the default options (timed).
fn practice(keep: Option<&std::path::Path>) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/practice");
    if !root.join("p1/p1.avi").is_file() {
        println!("practice: ../shared/practice not found, case skipped");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = keep.map_or_else(|| tmp.path().to_path_buf(), |k| k.join("practice"));
    std::fs::create_dir_all(&out).unwrap();
    let mut tracks = Vec::new();
    for k in 1..=6 {
        let name = format!("p{k}");
        let dir = root.join(&name);
        let local = out.join(&name);
        std::fs::create_dir_all(&local).unwrap();
        // The user's copy of the run: video, calibration, run description, model, commands.
        for f in std::fs::read_dir(&dir).unwrap() {
            let f = f.unwrap().path();
            let target = local.join(f.file_name().unwrap());
            if !target.exists() && !f.to_string_lossy().contains("truth") {
                std::fs::copy(&f, &target).unwrap();
            }
        }
        let track = local.join(format!("{name}.track.csv"));
        if !track.is_file() {
            process_as_user(&local.join(format!("{name}.avi")));
        }
        tracks.push(track);
    }
    let (wall, d) = diagnose_as_user(&tracks, &out.join("diagnosis.json"));
    println!(
        "diagnose: the six practice runs (12 s each): `eeltrack diagnose` {wall:.1} s (target ≤ 10 s); selected {}; timing {}",
        d["selected"], d["timing_s"]
    );
    for v in d["verdict"].as_array().into_iter().flatten() {
        println!("  {}", v.as_str().unwrap_or_default());
    }
}

/// `eeltrack process VIDEO` with no flag (the run description beside it).
fn process_as_user(video: &std::path::Path) {
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_eeltrack"))
        .arg("process")
        .arg(video)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "process {}", video.display());
}

/// `eeltrack diagnose TRACKS --json OUT` timed; its wall time [s] and the JSON.
fn diagnose_as_user(
    tracks: &[std::path::PathBuf],
    json: &std::path::Path,
) -> (f64, serde_json::Value) {
    let _ = std::fs::remove_file(json);
    let t = std::time::Instant::now();
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_eeltrack"))
        .arg("diagnose")
        .args(tracks)
        .arg("--json")
        .arg(json)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    assert!(st.success(), "diagnose");
    let d = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (wall, d)
}
