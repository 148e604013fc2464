//! Diagnose benchmark (issue 5), a bench command (one run is minutes, too long for criterion's
//! repeated sampling): RUNS synthetic runs (default 10) of DURATION s (default 20) over the
//! three gaits, with a hidden current (`HIDDEN=NAME:P=V,...` hides another effect), and
//! `diagnose` over every candidate of the library.
//! Prints the wall time of the diagnosis alone. `cargo bench --bench diagnose`. A second case
//! (issue 11): the six practice runs of `../shared/practice` (independent physics and footage),
//! tracked at default settings, diagnosed together as `eeltrack diagnose p?.track.csv` does.

use eeltrack::dynamics::effects::catalog::{build, EffectInstance};
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::estimate::diagnose::{diagnose_with, Options};
use eeltrack::estimate::model::Param;
use eeltrack::estimate::run::Run;
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::render::{frames_from_simulation, render, Scene};
use eeltrack::vision::track::TrackParams;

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
    let mut runs = Vec::new();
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
        if p("run.toml").exists() {
            runs.push(Run::load(&p("track.csv"), None, None).unwrap());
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
        let job = ProcessJob {
            input: p("avi"),
            calib: p("calib.toml"),
            output: p("track.csv"),
            overlay: None,
            edges: Default::default(),
            track: TrackParams {
                travel: eeltrack::estimate::run::expected_travel(kind.name()),
                ..Default::default()
            },
            fps: None,
            run: None,
        };
        process(&job, &|_| {}).unwrap();
        std::fs::write(
            p("run.toml"),
            format!("[gait]\nname = \"{}\"\nduration = {secs}\n", kind.name()),
        )
        .unwrap();
        runs.push(Run::load(&p("track.csv"), None, None).unwrap());
    }
    let t = std::time::Instant::now();
    // REFIT=all fits every candidate in full (default: those the score test finds could be
    // decisive).
    let refit = match std::env::var("REFIT").as_deref() {
        Ok("all") => usize::MAX,
        Ok(v) => v.parse().unwrap_or(2),
        Err(_) => 2,
    };
    let opts = Options {
        max_steps: 2,
        refit,
    };
    let d = diagnose_with(&runs, &[Param::parse("mu_w").unwrap()], &opts).unwrap();
    let wall = t.elapsed().as_secs_f64();
    println!("diagnose: {n} runs of {secs} s, hidden {hidden}, every candidate: {wall:.1} s (target ≤ 10 s); selected {:?}; stages {:?}", d.selected, d.timing_s);
    for s in &d.steps {
        for c in &s.candidates {
            println!(
                "  {:?} {} {}: ΔBIC {:.1} (screen {:.1}) cv {:?} decisive {} evaluations {:?}",
                s.effect,
                c.effect,
                c.method,
                c.delta_bic,
                c.score_delta_bic,
                c.cv_position_rmse_m,
                c.decisive,
                c.scored.fit.as_ref().map(|f| f.iterations)
            );
        }
    }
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
    let mut runs = Vec::new();
    for k in 1..=6 {
        let name = format!("p{k}");
        let dir = root.join(&name);
        let track = out.join(format!("{name}.track.csv"));
        let run = dir.join(format!("{name}.run.toml"));
        if !track.is_file() {
            let job = ProcessJob {
                input: dir.join(format!("{name}.avi")),
                calib: dir.join(format!("{name}.calib.toml")),
                output: track.clone(),
                overlay: None,
                edges: Default::default(),
                track: TrackParams::default(),
                fps: None,
                run: Some(run.clone()),
            };
            process(&job, &|_| {}).unwrap();
        }
        runs.push(Run::load(&track, Some(&run), None).unwrap());
    }
    let t = std::time::Instant::now();
    let d = diagnose_with(&runs, &[Param::parse("mu_w").unwrap()], &Options::default()).unwrap();
    println!(
        "diagnose: the six practice runs (12 s each): {:.1} s; selected {:?}; stages {:?}",
        t.elapsed().as_secs_f64(),
        d.selected,
        d.timing_s
    );
    for v in &d.verdict {
        println!("  {v}");
    }
}
