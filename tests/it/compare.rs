//! Model against measurement (issue 4): round trip through the whole pipeline, phase
//! alignment, the indistinguishable-parameters warning, the HTML report in a browser, bad
//! inputs.

use crate::browser::chromium;
use assert_cmd::Command;
use eeltrack::dynamics::effects::catalog::{build, EffectInstance};
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::estimate::fit::Loss;
use eeltrack::estimate::run::Run;
use eeltrack::jobs::compare::compare;
use eeltrack::jobs::fit::{fit_runs, parse_params};
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::render::{frames_from_simulation, render, Scene};
use eeltrack::vision::track::TrackParams;
use std::path::{Path, PathBuf};

/// Simulate `kind` on `body` (gait started `time_offset` s into its cycle), render, track; write
/// the run description (without a model: the baseline reel2). Returns the track CSV.
pub fn make_run(
    dir: &Path,
    name: &str,
    body: &Body,
    kind: GaitKind,
    start: [f64; 3],
    time_offset: f64,
    duration: f64,
) -> PathBuf {
    make_run_with(dir, name, body, &[], kind, start, time_offset, duration)
}

/// As [`make_run`] with hidden effects in the truth model.
#[allow(clippy::too_many_arguments)]
pub fn make_run_with(
    dir: &Path,
    name: &str,
    body: &Body,
    hidden: &[&str],
    kind: GaitKind,
    start: [f64; 3],
    time_offset: f64,
    duration: f64,
) -> PathBuf {
    make_run_detected(
        dir,
        name,
        body,
        hidden,
        kind,
        start,
        time_offset,
        duration,
        EdgeParams::default(),
    )
}

/// As [`make_run_with`], tracked with the given detector settings.
#[allow(clippy::too_many_arguments)]
pub fn make_run_detected(
    dir: &Path,
    name: &str,
    body: &Body,
    hidden: &[&str],
    kind: GaitKind,
    start: [f64; 3],
    time_offset: f64,
    duration: f64,
    edges: EdgeParams,
) -> PathBuf {
    let effects: Vec<EffectInstance> = hidden
        .iter()
        .map(|s| EffectInstance::parse(s).unwrap())
        .collect();
    let (body, fx) = build(body, &effects);
    make_run_from(
        dir,
        name,
        &body,
        &fx,
        kind,
        start,
        time_offset,
        duration,
        edges,
    )
}

/// As [`make_run_detected`], with the truth's body and effect set as given (a force law from
/// outside the library).
#[allow(clippy::too_many_arguments)]
pub fn make_run_from(
    dir: &Path,
    name: &str,
    body: &Body,
    fx: &eeltrack::dynamics::EffectSet,
    kind: GaitKind,
    start: [f64; 3],
    time_offset: f64,
    duration: f64,
    edges: EdgeParams,
) -> PathBuf {
    let mut p = kind.paper_params();
    p.time_offset = time_offset;
    let gait = Gait::Wave(Wave::named(kind, p, body.n_joints()));
    let scene = Scene {
        glare_frames: vec![17, 90],
        dropped_frames: vec![40],
        seed: name.len() as u64,
        ..Scene::default()
    };
    let cfg = SimConfig {
        duration,
        rate: scene.fps,
        start: Start::Observed(start),
        ..Default::default()
    };
    let sim = simulate(body, fx, &gait, &cfg).unwrap();
    let video = dir.join(format!("{name}.avi"));
    render(
        &scene,
        body,
        &frames_from_simulation(body, &sim),
        &video,
        &dir.join(format!("{name}.truth.csv")),
        &dir.join(format!("{name}.calib.toml")),
    )
    .unwrap();
    let track = dir.join(format!("{name}.track.csv"));
    let job = ProcessJob {
        input: video,
        calib: dir.join(format!("{name}.calib.toml")),
        output: track.clone(),
        overlay: None,
        edges,
        track: TrackParams {
            travel: eeltrack::estimate::run::expected_travel(kind.name()),
            ..TrackParams::default()
        },
        fps: None,
        run: None,
    };
    process(&job, &|_| {}).unwrap();
    std::fs::write(
        dir.join(format!("{name}.run.toml")),
        format!(
            "[gait]\nname = \"{}\"\nduration = {duration}\n",
            kind.name()
        ),
    )
    .unwrap();
    track
}

fn body_with_mu(mu: f64) -> Body {
    let mut b = Body::reel2();
    b.fluid.mu_w = mu;
    b
}

/// The issue's round trip: one gait simulated with a known μ_w, rendered, tracked, fitted from
/// 3× off.
#[test]
fn round_trip_recovers_mu_w_from_three_times_off() {
    let dir = tempfile::tempdir().unwrap();
    let truth = 1.2;
    let body = body_with_mu(truth);
    // Tracked by the edge detector, whose gray-level refinement is exact on our opaque
    // renders: this is the fit's round trip. With the default background detector (made for
    // semi-transparent bodies on textured floors) the estimate is 1.1991 (0.075 % off) with an
    // interval of ±0.0005 that misses 1.2: a sub-pixel bias on these renders that the
    // residual-based interval cannot see (issue 10's closing note).
    let a = make_run_detected(
        dir.path(),
        "fwd",
        &body,
        &[],
        GaitKind::Forward,
        [0.6, 0.5, 0.3],
        0.0,
        20.0,
        EdgeParams {
            detector: eeltrack::vision::cv::DetectorKind::Edges,
            ..EdgeParams::default()
        },
    );
    let runs: Vec<Run> = [a]
        .iter()
        .map(|t| Run::load(t, None, None).unwrap())
        .collect();
    let out = fit_runs(
        &runs,
        &[],
        parse_params(&["mu_w".into()]).unwrap(),
        &[("mu_w".into(), 3.0 * truth)],
        Loss::Squared,
        Some(&dir.path().join("report")),
    )
    .unwrap();
    let e = &out.result.estimates[0];
    let ci = e.ci95.unwrap();
    eprintln!(
        "mu_w = {} ± {:?}, ci {:?}; warnings {:?}",
        e.value, e.stderr, ci, out.result.warnings
    );
    assert!(
        (e.value - truth).abs() <= 0.05 * truth,
        "mu_w {} vs {truth}",
        e.value
    );
    assert!(
        ci[0] <= truth && truth <= ci[1],
        "95 % interval {ci:?} misses {truth}"
    );
    for c in &out.train {
        assert!(
            c.metrics.position_rmse_m <= 5e-3,
            "{}: RMSE {}",
            c.metrics.name,
            c.metrics.position_rmse_m
        );
    }
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("report/report.json")).unwrap(),
    )
    .unwrap();
    assert!(json["params"]["mu_w"]["ci95"].is_array());
    assert!(json["runs"][0]["position_rmse_m"].is_number());
}

#[test]
fn a_track_starting_mid_gait_is_aligned_within_one_frame() {
    let dir = tempfile::tempdir().unwrap();
    let tau = 0.77;
    let t = make_run(
        dir.path(),
        "late",
        &Body::reel2(),
        GaitKind::Forward,
        [0.6, 0.6, 0.2],
        tau,
        12.0,
    );
    let run = Run::load(&t, None, None).unwrap();
    let out = compare(&run, &dir.path().join("late.residuals.csv"), None).unwrap();
    let period = run.gait.period();
    let got = out.comparison.metrics.time_offset_s.rem_euclid(period);
    let err = (got - tau).abs().min(period - (got - tau).abs());
    assert!(err <= 1.0 / 15.0, "time offset {got} s vs {tau} s");
    assert!(out.comparison.metrics.position_rmse_m < 5e-3);
    let csv = std::fs::read_to_string(dir.path().join("late.residuals.csv")).unwrap();
    assert!(csv.starts_with("t,along,cross,heading\n"));
}

#[test]
fn parameters_that_cannot_be_told_apart_are_flagged() {
    let dir = tempfile::tempdir().unwrap();
    let t = make_run(
        dir.path(),
        "pair",
        &body_with_mu(1.5),
        GaitKind::Forward,
        [0.6, 0.6, 0.2],
        0.0,
        8.0,
    );
    let run = Run::load(&t, None, None).unwrap();
    let out = fit_runs(
        &[run],
        &[],
        parse_params(&["mu_w".into(), "drag_factor".into()]).unwrap(),
        &[],
        Loss::Squared,
        None,
    )
    .unwrap();
    assert!(
        out.result
            .warnings
            .iter()
            .any(|w| w.contains("mu_w and drag_factor cannot be told apart")),
        "{:?}",
        out.result.warnings
    );
}

#[test]
fn the_html_report_opens_in_a_browser_with_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let t = make_run(
        dir.path(),
        "rep",
        &Body::reel2(),
        GaitKind::Forward,
        [0.6, 0.6, 0.2],
        0.0,
        6.0,
    );
    let report = dir.path().join("report");
    let ghost = dir.path().join("ghost.avi");
    Command::cargo_bin("eeltrack")
        .unwrap()
        .args([
            "compare",
            t.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
            "--overlay",
            ghost.to_str().unwrap(),
        ])
        .assert()
        .success();
    // The ghost overlay has every frame of the run's video.
    let video = eeltrack::vision::pipeline::probe(&dir.path().join("rep.avi")).unwrap();
    assert_eq!(
        eeltrack::vision::pipeline::probe(&ghost)
            .unwrap()
            .frame_count,
        video.frame_count
    );
    let html = report.join("report.html");
    assert!(report.join("report.md").exists() && report.join("report.json").exists());
    assert!(report.join("rep.path.svg").exists());
    let browser = chromium()
        .expect("Debian's chromium is needed for this test: scripts/setup.sh installs it");
    let flags = crate::browser::FLAGS;
    let profile = dir.path().join("profile");
    let url = format!("file://{}", html.display());
    let dom = std::process::Command::new(browser)
        .args(flags)
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--virtual-time-budget=5000", "--dump-dom", &url])
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&dom.stdout);
    // Path, heading, position, residuals and the joints (the track has a posture).
    assert!(
        dom.contains("data-images-decoded=\"5/5\""),
        "the figures did not all decode: {}",
        &dom[..dom.len().min(400)]
    );
    let shot = dir.path().join("shot.png");
    let s = std::process::Command::new(browser)
        .args(flags)
        .arg(format!("--user-data-dir={}", profile.display()))
        .args([
            "--window-size=1100,1600",
            &format!("--screenshot={}", shot.display()),
            &url,
        ])
        .output()
        .unwrap();
    assert!(
        shot.exists(),
        "no screenshot: {}",
        String::from_utf8_lossy(&s.stderr)
    );
    // The screenshot shows figures: many distinct colours, not a blank page.
    let img = image::open(&shot).unwrap().to_rgb8();
    let mut colours = std::collections::HashSet::new();
    for p in img.pixels().step_by(7) {
        colours.insert(p.0);
    }
    assert!(
        colours.len() > 50,
        "screenshot looks blank ({} colours)",
        colours.len()
    );
}

#[test]
fn bad_inputs_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |args: &[&str]| {
        let o = Command::cargo_bin("eeltrack")
            .unwrap()
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // A track without ok rows.
    let none = d.join("none.track.csv");
    std::fs::write(
        &none,
        "frame,t,x,y,theta,u,v,area,status\n0,0.0,,,,,,,missing\n1,0.066667,,,,,,,rejected\n",
    )
    .unwrap();
    std::fs::write(d.join("none.run.toml"), "[gait]\nname = \"forward\"\n").unwrap();
    let (code, err) = run(&["compare", none.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("none.track.csv") && err.contains("no `ok` rows"),
        "{err}"
    );
    // A run file naming an unknown gait.
    let t = make_run(
        d,
        "short",
        &Body::reel2(),
        GaitKind::Forward,
        [0.6, 0.6, 0.2],
        0.0,
        1.0,
    );
    std::fs::write(d.join("short.run.toml"), "[gait]\nname = \"moonwalk\"\n").unwrap();
    let (code, err) = run(&["compare", t.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("short.run.toml") && err.contains("unknown gait `moonwalk`"),
        "{err}"
    );
    // Unknown keys are refused.
    std::fs::write(
        d.join("short.run.toml"),
        "[gait]\nname = \"forward\"\nampltude = 0.3\n",
    )
    .unwrap();
    let (_, err) = run(&["compare", t.to_str().unwrap()]);
    assert!(
        err.contains("short.run.toml") && err.contains("ampltude"),
        "{err}"
    );
    // A track shorter than one gait period (1 s of a 2 s period).
    std::fs::write(d.join("short.run.toml"), "[gait]\nname = \"forward\"\n").unwrap();
    let (code, err) = run(&["compare", t.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("short.track.csv") && err.contains("shorter than one gait period"),
        "{err}"
    );
}

/// Two gaits fitted jointly (shared μ_w, nuisance per run). The estimate is within 5 %; its
/// interval is not asserted: the tracker's sub-millimetre systematic error is common to both
/// runs (−0.13 % in μ_w on each, seen here), which no residual-based interval can reveal.
#[test]
fn joint_fit_over_two_gaits_recovers_mu_w() {
    let dir = tempfile::tempdir().unwrap();
    let truth = 1.2;
    let body = body_with_mu(truth);
    // Tracked by the edge detector, whose gray-level refinement is exact on our opaque
    // renders: this is the fit's round trip. With the default background detector (made for
    // semi-transparent bodies on textured floors) the estimate is 1.1991 (0.075 % off) with an
    // interval of ±0.0005 that misses 1.2: a sub-pixel bias on these renders that the
    // residual-based interval cannot see (issue 10's closing note).
    let a = make_run_detected(
        dir.path(),
        "fwd",
        &body,
        &[],
        GaitKind::Forward,
        [0.6, 0.5, 0.3],
        0.0,
        20.0,
        EdgeParams {
            detector: eeltrack::vision::cv::DetectorKind::Edges,
            ..EdgeParams::default()
        },
    );
    let b = make_run(
        dir.path(),
        "circ",
        &body,
        GaitKind::Circular,
        [1.2, 1.4, 0.0],
        0.0,
        20.0,
    );
    let runs: Vec<Run> = [a, b]
        .iter()
        .map(|t| Run::load(t, None, None).unwrap())
        .collect();
    let out = fit_runs(
        &runs[..1],
        &runs[1..],
        parse_params(&["mu_w".into()]).unwrap(),
        &[("mu_w".into(), 0.4)],
        Loss::Huber(0.01),
        None,
    )
    .unwrap();
    assert!((out.result.estimates[0].value - truth).abs() <= 0.05 * truth);
    // Train on forward, test on circular: the held-out run is predicted at the noise floor.
    assert!(
        out.test[0].metrics.position_rmse_m <= 5e-3,
        "{}",
        out.test[0].metrics.position_rmse_m
    );
    let joint = fit_runs(
        &runs,
        &[],
        parse_params(&["mu_w".into()]).unwrap(),
        &[("mu_w".into(), 3.6)],
        Loss::Squared,
        None,
    )
    .unwrap();
    assert!((joint.result.estimates[0].value - truth).abs() <= 0.05 * truth);
    assert!(joint
        .train
        .iter()
        .all(|c| c.metrics.position_rmse_m <= 5e-3));
}

/// A hidden water current is estimated through the effect's parameters (`current.V_x`,
/// `current.V_y`), and the fit's error falls to the noise floor.
#[test]
fn a_hidden_current_is_fitted_through_its_effect_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let t = make_run_with(
        dir.path(),
        "cur",
        &Body::reel2(),
        &["current:V_x=0.006,V_y=-0.012"],
        GaitKind::Forward,
        [0.8, 1.0, 0.2],
        0.0,
        20.0,
    );
    let run = Run::load(&t, None, None).unwrap();
    let before = compare(&run, &dir.path().join("a.csv"), None)
        .unwrap()
        .comparison
        .metrics
        .position_rmse_m;
    let out = fit_runs(
        &[run],
        &[],
        parse_params(&["current.V_x".into(), "current.V_y".into()]).unwrap(),
        &[],
        Loss::Squared,
        None,
    )
    .unwrap();
    let (vx, vy) = (out.result.estimates[0].value, out.result.estimates[1].value);
    assert!(
        (vx - 0.006).abs() < 0.15 * 0.006 && (vy + 0.012).abs() < 0.15 * 0.012,
        "current ({vx}, {vy})"
    );
    let after = out.train[0].metrics.position_rmse_m;
    assert!(
        after <= 5e-3 && after < before / 5.0,
        "RMSE {before} → {after}"
    );
}

/// The fit's initial-pose Jacobian columns: for a model without a current they are a rigid
/// motion of the prediction (no simulation); with a current the translation columns still are
/// (a uniform current moves with the origin), the heading column is simulated — unless the
/// current's components are fitted too: then the heading column is the rigid turn's plus
/// V_y ∂/∂V_x − V_x ∂/∂V_y (no simulation either), checked on a run with a hidden current
/// (without the current's terms the column misses its differences by half its size), and the
/// fit is asserted to take that path (`heading_from_current`) there and only there. All
/// must equal central differences of the residuals (integrator steps replayed, so that the
/// differences are smooth — a servo lag's too, its joints solved apart from the body).
#[test]
fn initial_pose_columns_equal_finite_differences() {
    use eeltrack::dynamics::{Plan, StepPlan};
    use eeltrack::estimate::fit::{
        fit, heading_from_current, run_residuals_planned, FitSetup, FIT_EVALUATIONS, FIT_TOL,
    };
    use eeltrack::estimate::model::Param;
    let dir = tempfile::tempdir().unwrap();
    let load = |name: &str, hidden: &[&str]| {
        let t = make_run_with(
            dir.path(),
            name,
            &Body::reel2(),
            hidden,
            GaitKind::Circular,
            [1.5, 1.0, 0.3],
            0.0,
            6.0,
        );
        Run::load(&t, None, None).unwrap()
    };
    let still = load("r", &[]);
    let drifting = load("c", &["current:V_x=0.03,V_y=-0.02"]);
    let current = || vec![EffectInstance::parse("current:V_x=0.01,V_y=0.005").unwrap()];
    let cases = [
        (&still, vec![], vec!["mu_w"]),
        (&still, current(), vec!["mu_w"]),
        (
            &still,
            vec![EffectInstance::parse("asymmetric").unwrap()],
            vec!["mu_w"],
        ),
        (
            &still,
            vec![EffectInstance::parse("servo_lag:tau=0.05").unwrap()],
            vec!["mu_w"],
        ),
        (
            &drifting,
            current(),
            vec!["mu_w", "current.V_x", "current.V_y"],
        ),
    ];
    for (run, effects, names) in cases {
        let has_current = effects.iter().any(|e| e.def.name == "current");
        let mut model = run.model();
        model.effects = effects;
        let rigid = model.frame_invariant();
        let params: Vec<Param> = names.iter().map(|n| Param::parse(n).unwrap()).collect();
        let f = fit(&FitSetup {
            initial: params.iter().map(|p| p.get(&model)).collect(),
            params: params.clone(),
            loss: Loss::Squared,
            runs: std::slice::from_ref(run),
            models: vec![model],
            start: None,
            tol: FIT_TOL,
            max_evaluations: FIT_EVALUATIONS,
            uncertainties: true,
        })
        .unwrap();
        if names.len() > 1 {
            let v = [f.estimates[1].value, f.estimates[2].value];
            assert!(
                (v[0] - 0.03).abs() < 0.01 && (v[1] + 0.02).abs() < 0.01,
                "the hidden current fitted: {v:?}"
            );
        }
        assert_eq!(
            heading_from_current(&f.models[0], &params),
            names.len() > 1,
            "{names:?}: the heading column from the current's"
        );
        let j = f.jacobian.as_ref().unwrap();
        let n0 = f.nuisance[0];
        let mut plan = StepPlan::default();
        run_residuals_planned(&f.models[0], run, &n0, Plan::Record(&mut plan)).unwrap();
        for c in 0..3 {
            let h = 1e-6;
            let at = |d: f64| {
                let mut n = n0;
                n.initial_pose[c] += d;
                run_residuals_planned(&f.models[0], run, &n, Plan::Replay(&plan)).unwrap()
            };
            let (p, m) = (at(h), at(-h));
            let col = j.column(params.len() + 1 + c);
            let scale = col.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            let err = p
                .iter()
                .zip(&m)
                .zip(col.iter())
                .map(|((a, b), v)| ((a - b) / (2.0 * h) - v).abs())
                .fold(0.0, f64::max);
            assert!(
                err <= 1e-3 * scale,
                "{names:?}, rigid {rigid}, pose component {c}: error {err} of {scale}"
            );
        }
        assert_eq!(rigid, !has_current);
        assert!(f.models[0].translation_invariant());
    }
}

/// Issue 15: a robot whose joint 2 is stuck at 0° while the commands ask for the forward
/// wave. Rendered, tracked at default settings; the measured posture shows joint 2 flat
/// (found as stuck, within 3° of 0°), the other joints following their commands.
#[test]
fn a_joint_stuck_at_zero_is_found_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let body = Body::reel2();
    let nj = body.n_joints();
    let kind = GaitKind::Forward;
    let wave = Wave::named(kind, kind.paper_params(), nj);
    let mut js = eeltrack::dynamics::gait::JointState::zeros(nj);
    let (mut cmd, mut stuck) = (String::from("t"), String::from("t"));
    for j in 1..=nj {
        cmd.push_str(&format!(",phi{j}"));
        stuck.push_str(&format!(",phi{j}"));
    }
    cmd.push('\n');
    stuck.push('\n');
    let duration = 10.0;
    for i in 0..=(duration * 100.0) as usize {
        let t = i as f64 / 100.0;
        Gait::Wave(wave.clone()).eval(t, &mut js);
        cmd.push_str(&format!("{t}"));
        stuck.push_str(&format!("{t}"));
        for (j, p) in js.phi.iter().enumerate() {
            cmd.push_str(&format!(",{p}"));
            stuck.push_str(&format!(",{}", if j == 1 { 0.0 } else { *p }));
        }
        cmd.push('\n');
        stuck.push('\n');
    }
    std::fs::write(d.join("commands.csv"), &cmd).unwrap();
    std::fs::write(d.join("stuck.csv"), &stuck).unwrap();
    let actual =
        Gait::Replay(eeltrack::dynamics::gait::Replay::from_csv(&d.join("stuck.csv"), nj).unwrap());
    let scene = Scene::default();
    let cfg = SimConfig {
        duration,
        rate: scene.fps,
        start: Start::Observed([1.0, 1.0, 0.2]),
        ..Default::default()
    };
    let (b, fx) = build(&body, &[]);
    let sim = simulate(&b, &fx, &actual, &cfg).unwrap();
    let video = d.join("s.avi");
    let truth = render(
        &scene,
        &b,
        &frames_from_simulation(&b, &sim),
        &video,
        &d.join("s.truth.csv"),
        &d.join("s.calib.toml"),
    )
    .unwrap();
    std::fs::write(
        d.join("s.run.toml"),
        format!("[gait]\nname = \"replay\"\ncommands = \"commands.csv\"\nduration = {duration}\n"),
    )
    .unwrap();
    let track = d.join("s.track.csv");
    let done = process(
        &ProcessJob {
            input: video,
            calib: d.join("s.calib.toml"),
            output: track.clone(),
            overlay: None,
            edges: EdgeParams::default(),
            track: TrackParams::default(),
            fps: None,
            run: Some(eeltrack::estimate::run::RunSpec::load(&d.join("s.run.toml"), None).unwrap()),
        },
        &|_| {},
    )
    .unwrap();
    // Joint 2 measured flat at 0° on the rendered truth.
    let flat: Vec<f64> = done
        .postures
        .iter()
        .filter_map(|p| p.phi.as_ref().map(|v| v[1]))
        .collect();
    assert!(flat.len() as f64 >= 0.95 * truth.len() as f64);
    let rms = (flat.iter().map(|x| x * x).sum::<f64>() / flat.len() as f64).sqrt();
    assert!(rms.to_degrees() < 3.0, "joint 2 RMS {}°", rms.to_degrees());
    let run = Run::load(&track, None, None).unwrap();
    assert!(
        run.posture.is_some(),
        "the posture CSV is read beside the track"
    );
    let out = compare(&run, &d.join("s.residuals.csv"), None).unwrap();
    let joints = out.comparison.metrics.joints.expect("joint figures");
    for j in &joints {
        assert_eq!(j.stuck, j.joint == 2, "{j:?}");
    }
    assert!(
        joints[0].amplitude_ratio > 0.9 && joints[0].amplitude_ratio < 1.1,
        "{:?}",
        joints[0]
    );
    let findings = out.json["joint_findings"].as_array().unwrap();
    assert!(
        findings
            .iter()
            .any(|f| f.as_str().unwrap().contains("joint 2 hardly moves")),
        "{findings:?}"
    );
}
