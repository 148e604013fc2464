//! Every input checked at the boundary (issue 12): each case a careless or hostile user tried
//! is a test named after what it protects. A bad value is a clear error (exit 2 for a flag
//! clap refuses, exit 1 for a file or a combination, naming the file/line/field, never a
//! panic) or a correct result; no input is ever overwritten; nothing hangs.

use super::cli::small_video;
use assert_cmd::Command;
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use std::path::{Path, PathBuf};

fn eeltrack() -> Command {
    Command::cargo_bin("eeltrack").unwrap()
}

/// Run the binary: exit code, stderr.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let r = eeltrack().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr).into_owned();
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    (r.status.code(), err)
}

/// Expect exit `code` and a message containing every one of `says`.
fn refused(args: &[&str], code: i32, says: &[&str]) {
    let (c, err) = run(args);
    assert_eq!(c, Some(code), "exit code for {args:?}: {err}");
    for s in says {
        assert!(err.contains(s), "{args:?}: message should say `{s}`: {err}");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A simulated run of `kind` written as a track CSV (15 Hz, as `process` writes it) with its
/// run description, `secs` long; `seen` maps each simulated pose to the measured one.
fn simulated_track(
    dir: &Path,
    stem: &str,
    kind: GaitKind,
    secs: f64,
    seen: &dyn Fn([f64; 3]) -> [f64; 3],
) -> PathBuf {
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), 4));
    let cfg = SimConfig {
        duration: secs,
        rate: 15.0,
        start: Start::Observed([1.0, 1.0, 0.2]),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let mut csv = String::from("frame,t,x,y,theta,u,v,area,status\n");
    for (i, smp) in sim.samples.iter().enumerate() {
        let p = seen(smp.obs);
        csv.push_str(&format!(
            "{i},{:.6},{:.6},{:.6},{:.6},,,0.0154,ok\n",
            smp.t, p[0], p[1], p[2]
        ));
    }
    let track = dir.join(format!("{stem}.track.csv"));
    std::fs::write(&track, csv).unwrap();
    std::fs::write(
        dir.join(format!("{stem}.run.toml")),
        format!("[gait]\nname = \"{}\"\n", kind.name()),
    )
    .unwrap();
    track
}

/// A simulated forward run, seen as simulated.
fn sim_track(dir: &Path, stem: &str, secs: f64) -> PathBuf {
    simulated_track(dir, stem, GaitKind::Forward, secs, &|p| p)
}

#[test]
fn no_command_overwrites_one_of_its_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "a", 4.0);
    let t2 = simulated_track(d, "b", GaitKind::Circular, 4.0, &|p| p);
    let run_file = d.join("a.run.toml");
    let cmd = d.join("cmd.csv");
    std::fs::write(
        &cmd,
        "t,phi1,phi2,phi3,phi4\n0,0,0,0,0\n1,0.1,0,0,0\n2,0,0,0,0\n",
    )
    .unwrap();
    let model = d.join("m.toml");
    std::fs::write(&model, "name = \"m\"\n").unwrap();
    let inputs = [&t, &t2, &run_file, &cmd, &model];
    let before: Vec<Vec<u8>> = inputs.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let cases: Vec<Vec<&str>> = vec![
        vec!["compare", s(&t), "--json", s(&t)],
        vec!["compare", s(&t), "--residuals", s(&t)],
        vec!["compare", s(&t), "--json", s(&run_file)],
        vec!["fit", s(&t), s(&t2), "--param", "mu_w", "--json", s(&t2)],
        vec!["diagnose", s(&t), s(&t2), "--json", s(&t)],
        vec!["simulate", "--gait-csv", s(&cmd), "-o", s(&cmd)],
        vec!["simulate", "--model", s(&model), "-o", s(&model)],
        vec!["simulate", "-o", s(&t), "--plot", s(&t)],
    ];
    for args in &cases {
        let (code, err) = run(args);
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(
            err.contains("would overwrite the input") || err.contains("name the same file"),
            "{args:?}: {err}"
        );
    }
    let video = d.join("r.avi");
    refused(
        &[
            "render",
            "--duration",
            "1",
            "-o",
            s(&video),
            "--truth",
            s(&video),
        ],
        1,
        &["name the same file"],
    );
    refused(
        &[
            "render",
            "--duration",
            "1",
            "-o",
            s(&video),
            "--calib",
            s(&model),
            "--model",
            s(&model),
        ],
        1,
        &["would overwrite the input"],
    );
    assert!(!video.exists());
    for (p, b) in inputs.iter().zip(&before) {
        assert_eq!(&std::fs::read(p).unwrap(), b, "{} was touched", p.display());
    }
}

/// Issue 30: the tracker's sidecar is an input of every command that reads the track (its
/// body and video): `--json X.track.json` is refused, and the sidecar is untouched.
#[test]
fn no_command_overwrites_the_trackers_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "a", 4.0);
    let t2 = simulated_track(d, "b", GaitKind::Circular, 4.0, &|p| p);
    let sidecar = d.join("a.track.json");
    std::fs::write(&sidecar, "{}").unwrap();
    for args in [
        vec!["compare", s(&t), "--json", s(&sidecar)],
        vec!["compare", s(&t), "--residuals", s(&sidecar)],
        vec![
            "fit",
            s(&t),
            s(&t2),
            "--param",
            "mu_w",
            "--json",
            s(&sidecar),
        ],
        vec!["diagnose", s(&t), s(&t2), "--json", s(&sidecar)],
    ] {
        refused(&args, 1, &["would overwrite the input"]);
    }
    assert_eq!(std::fs::read_to_string(&sidecar).unwrap(), "{}");
}

/// Issue 30: one measurement is one experiment. The same track twice (or a copy nudged by a
/// micrometre, within the noise floor) would count as two runs in `fit` — every interval
/// narrower by √2 — and a test run that is also a training run reports a training error;
/// `diagnose` counts such copies once.
#[test]
fn a_run_given_twice_is_one_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "a", 4.0);
    let copy = simulated_track(d, "a2", GaitKind::Forward, 4.0, &|p| p);
    let nudged = simulated_track(d, "a3", GaitKind::Forward, 4.0, &|p| {
        [p[0] + 1e-6, p[1], p[2]]
    });
    let other = simulated_track(d, "b", GaitKind::Circular, 4.0, &|p| p);
    for dup in [&copy, &nudged] {
        refused(
            &["fit", s(&t), s(dup), "--param", "mu_w"],
            1,
            &["are the same track", "give it once"],
        );
        refused(
            &["fit", s(&t), "--test", s(dup), "--param", "mu_w"],
            1,
            &["must not be trained on"],
        );
    }
    refused(
        &["diagnose", s(&t), s(&nudged)],
        1,
        &["at least two different runs", "counted once"],
    );
    // Different runs still fit together.
    let (code, err) = run(&["fit", s(&t), s(&other), "--param", "mu_w"]);
    assert_eq!(code, Some(0), "{err}");
}

/// Issue 30: an effect named twice (two `--effect`s, two `[[effect]]` tables, or one of each)
/// or a parameter given twice in one spec is refused, not summed or silently taken.
#[test]
fn an_effect_or_a_parameter_named_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "a", 4.0);
    refused(
        &[
            "compare",
            s(&t),
            "--effect",
            "current",
            "--effect",
            "current:V_x=0.02",
        ],
        1,
        &["`current` is named twice"],
    );
    refused(
        &["compare", s(&t), "--effect", "current:V_x=0.01,V_x=0.02"],
        1,
        &["`V_x` is given twice"],
    );
    let two = d.join("two.toml");
    std::fs::write(
        &two,
        "name = \"two\"\n[[effect]]\nname = \"current\"\nV_x = 0.01\n[[effect]]\nname = \"current\"\nV_y = 0.01\n",
    )
    .unwrap();
    refused(
        &["compare", s(&t), "--model", s(&two)],
        1,
        &["two.toml", "`current` is named twice"],
    );
    let one = d.join("one.toml");
    std::fs::write(
        &one,
        "name = \"one\"\n[[effect]]\nname = \"current\"\nV_x = 0.01\n",
    )
    .unwrap();
    refused(
        &[
            "compare",
            s(&t),
            "--model",
            s(&one),
            "--effect",
            "current:V_y=0.01",
        ],
        1,
        &["`current` is named twice"],
    );
    let out = d.join("sim.csv");
    refused(
        &[
            "simulate",
            "--duration",
            "1",
            "--model",
            s(&two),
            "-o",
            s(&out),
        ],
        1,
        &["`current` is named twice"],
    );
    assert!(!out.exists());
}

#[test]
fn an_output_replaces_only_a_regular_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let folder = d.join("sim.csv");
    std::fs::create_dir(&folder).unwrap();
    refused(
        &["simulate", "--duration", "1", "-o", s(&folder)],
        1,
        &["is a folder"],
    );
    assert!(folder.is_dir());
    let fifo = d.join("pipe.csv");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.is_ok_and(|st| st.success()) {
        refused(
            &["simulate", "--duration", "1", "-o", s(&fifo)],
            1,
            &["not a regular file"],
        );
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
    }
    let target = d.join("real.csv");
    std::fs::write(&target, "keep\n").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    refused(
        &["simulate", "--duration", "1", "-o", s(&link)],
        1,
        &["symbolic link"],
    );
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep\n");
    for e in std::fs::read_dir(d).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        assert!(!n.starts_with(".eeltrack-"), "temporary {n} left behind");
    }
}

#[test]
fn impossible_numbers_on_the_command_line_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("x.csv");
    let o = s(&o);
    let v = dir.path().join("v.avi");
    let v = s(&v);
    let t = dir.path().join("t.track.csv");
    let t = s(&t);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["simulate", "--omega", "nan", "-o", o], "--omega"),
        (
            vec!["simulate", "--amplitude", "inf", "-o", o],
            "--amplitude",
        ),
        (
            vec!["simulate", "--amplitude", "1e9", "-o", o],
            "--amplitude",
        ),
        (vec!["simulate", "--omega", "3e5", "-o", o], "--omega"),
        (vec!["simulate", "--x0", "1e300", "-o", o], "--x0"),
        (
            vec!["simulate", "--time-offset", "nan", "-o", o],
            "--time-offset",
        ),
        (vec!["simulate", "--phase", "1e308", "-o", o], "--phase"),
        (
            vec!["simulate", "--method", "rk4", "--dt", "0", "-o", o],
            "--dt",
        ),
        (
            vec!["simulate", "--method", "rk4", "--dt", "1e-12", "-o", o],
            "--dt",
        ),
        (vec!["simulate", "--duration", "1e9", "-o", o], "--duration"),
        (vec!["simulate", "--duration", "-3", "-o", o], "--duration"),
        (vec!["simulate", "--rate", "1e9", "-o", o], "--rate"),
        (vec!["simulate", "--rtol", "-1", "-o", o], "--rtol"),
        (vec!["render", "--duration", "1e9", "-o", v], "--duration"),
        (vec!["render", "--noise", "nan", "-o", v], "--noise"),
        (vec!["render", "--quality", "200", "-o", v], "--quality"),
        (vec!["process", v, "--fps", "0"], "--fps"),
        (vec!["process", v, "--fps", "nan"], "--fps"),
        (vec!["process", v, "--fps", "-15"], "--fps"),
        (vec!["process", v, "--fps", "1e-9"], "--fps"),
        (vec!["process", v, "--close-px", "100000"], "--close-px"),
        (vec!["process", v, "--blur-sigma", "1e6"], "--blur-sigma"),
        (vec!["process", v, "--blur-sigma", "nan"], "--blur-sigma"),
        (
            vec!["process", v, "--initial-heading", "nan"],
            "--initial-heading",
        ),
        (
            vec!["diagnose", t, t, "--self-test", "--repeats", "0"],
            "--repeats",
        ),
        (
            vec!["batch", dir.path().to_str().unwrap(), "--jobs", "0"],
            "--jobs",
        ),
    ];
    for (args, flag) in cases {
        refused(&args, 2, &[flag]);
    }
    for scale in ["0", "-1", "nan"] {
        let fit = ["fit", t, "--param", "mu_w", "--loss", "huber"];
        refused(
            &[&fit[..], &["--huber-scale", scale]].concat(),
            2,
            &["--huber-scale"],
        );
    }
    assert!(!dir.path().join("x.csv").exists());
}

#[test]
fn what_one_job_may_allocate_or_integrate_is_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = d.join("x.csv");
    refused(
        &[
            "simulate",
            "--duration",
            "3000",
            "--rate",
            "1000",
            "-o",
            s(&o),
        ],
        1,
        &["samples", "2000000"],
    );
    let m = d.join("m.toml");
    for n in ["100000000", "1000000000000"] {
        std::fs::write(&m, format!("n_links = {n}\n")).unwrap();
        refused(
            &["simulate", "--model", s(&m), "-o", s(&o)],
            1,
            &["m.toml", "n_links"],
        );
    }
    std::fs::write(
        &m,
        "[[link]]\nindex = 2\nmass = 0.2\n[[link]]\nindex = 2\nwidth = 0.05\n",
    )
    .unwrap();
    refused(
        &["simulate", "--model", s(&m), "-o", s(&o)],
        1,
        &["m.toml", "link.index", "twice"],
    );
    assert!(!o.exists());
}

#[test]
fn run_files_with_impossible_gaits_are_refused_by_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "r", 4.0);
    let run_file = d.join("r.run.toml");
    let cases = [
        ("amplitude = 1e9", "amplitude"),
        ("omega = 3e5", "omega"),
        ("phase = 1e308", "phase"),
        ("duration = -3.0", "duration"),
        ("duration = 0.0", "duration"),
        ("duration = 1e9", "duration"),
        ("commands = \"c.csv\"", "commands is only for"),
    ];
    for (line, key) in cases {
        std::fs::write(&run_file, format!("[gait]\nname = \"forward\"\n{line}\n")).unwrap();
        refused(&["compare", s(&t)], 1, &["r.run.toml", key]);
    }
}

#[test]
fn a_track_is_refused_at_the_row_and_field_that_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "r", 4.0);
    let good = std::fs::read_to_string(&t).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let edit = |row: usize, f: &dyn Fn(&str) -> String| {
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        v[row] = f(&v[row]);
        v.join("\n") + "\n"
    };
    let field = |l: &str, k: usize, val: &str| {
        let mut c: Vec<String> = l.split(',').map(String::from).collect();
        c[k] = val.to_string();
        c.join(",")
    };
    let cases: Vec<(String, &str, &str)> = vec![
        (edit(10, &|l| field(l, 2, "nan")), "line 11", "`x`"),
        (edit(10, &|l| field(l, 2, "1e300")), "line 11", "`x`"),
        (
            edit(10, &|l| field(l, 1, "0.1")),
            "line 11",
            "does not follow",
        ),
        (edit(1, &|l| field(l, 1, "-100")), "line 2", "negative"),
        (edit(20, &|l| field(l, 2, "50.0")), "line 21", "m/s"),
        (edit(5, &|l| field(l, 0, "4.5")), "line 6", "`frame`"),
        (
            edit(30, &|l| field(l, 1, "2000000")),
            "line 31",
            "at most 3600 s",
        ),
    ];
    for (text, line, what) in cases {
        std::fs::write(&t, text).unwrap();
        refused(&["compare", s(&t)], 1, &["r.track.csv", line, what]);
        refused(
            &["fit", s(&t), "--param", "mu_w"],
            1,
            &["r.track.csv", line],
        );
    }
}

#[test]
fn fit_refuses_an_init_or_a_param_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let t = sim_track(dir.path(), "r", 4.0);
    refused(
        &["fit", s(&t), "--param", "mu_w", "--init", "drag_factor=2"],
        1,
        &["--init drag_factor=2", "not fitted"],
    );
    refused(
        &["fit", s(&t), "--param", "mu_w", "--param", "mu_w"],
        1,
        &["--param mu_w is given twice"],
    );
    refused(
        &["fit", s(&t), "--param", "mu_w", "--init", "mu_w=nan"],
        1,
        &["--init mu_w=NaN", "finite"],
    );
}

#[test]
fn a_replay_log_much_shorter_than_the_track_is_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = sim_track(d, "r", 6.0);
    // 2.5 s of commands (ω = 2π: a period of 1 s) for a 6 s track.
    let mut cmd = String::from("t,phi1,phi2,phi3,phi4\n");
    for i in 0..=250 {
        let tt = i as f64 * 0.01;
        let w = |k: f64| {
            format!(
                "{:.6}",
                std::f64::consts::FRAC_PI_6
                    * (2.0 * std::f64::consts::PI * tt - k * std::f64::consts::FRAC_PI_3).sin()
            )
        };
        cmd.push_str(&format!(
            "{tt},{},{},{},{}\n",
            w(1.0),
            w(2.0),
            w(3.0),
            w(4.0)
        ));
    }
    std::fs::write(d.join("c.csv"), cmd).unwrap();
    std::fs::write(
        d.join("r.run.toml"),
        "[gait]\nname = \"replay\"\ncommands = \"c.csv\"\n",
    )
    .unwrap();
    let (code, err) = run(&["compare", s(&t)]);
    assert!(
        err.contains("warning") && err.contains("past the end of the commands"),
        "exit {code:?}: {err}"
    );
}

/// The small video's calibration with `edit` applied to every point's (pixel, world).
/// A point's (pixel, world).
type PointEdit<'a> = dyn Fn(&str, [f64; 2], [f64; 2]) -> ([f64; 2], [f64; 2]) + 'a;

fn edited_calibration(dir: &Path, edit: &PointEdit<'_>) {
    let p = dir.join("run.calib.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    let c = eeltrack::vision::calib::Calibration::from_toml(&text, &p).unwrap();
    let pts: Vec<eeltrack::vision::calib::RefPoint> = c
        .points
        .iter()
        .map(|q| {
            let (px, w) = edit(&q.name, q.pixel, q.world_m);
            eeltrack::vision::calib::RefPoint {
                name: q.name.clone(),
                pixel: px,
                world_m: w,
            }
        })
        .collect();
    std::fs::write(&p, eeltrack::vision::calib::Calibration::to_toml(&pts)).unwrap();
}

#[test]
fn calibrations_that_no_camera_above_the_pool_could_have_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = small_video(d, "run");
    let good = std::fs::read_to_string(d.join("run.calib.toml")).unwrap();
    let out = d.join("run.track.csv");
    // Mirrored: x measured from the other wall.
    edited_calibration(d, &|_, px, w| (px, [3.0 - w[0], w[1]]));
    refused(&["process", s(&v)], 1, &["run.calib.toml", "mirrored"]);
    // Every pixel 2000 px off the image.
    std::fs::write(d.join("run.calib.toml"), &good).unwrap();
    edited_calibration(d, &|_, px, w| ([px[0] + 2000.0, px[1] - 2000.0], w));
    refused(
        &["process", s(&v)],
        1,
        &["run.calib.toml", "outside the 640×480 image"],
    );
    // A bow-tie: the four corner markers, two of them with their world positions exchanged
    // (the homography folds the pool over itself).
    let c = eeltrack::vision::calib::Calibration::from_toml(&good, &d.join("x")).unwrap();
    let corner = |n: &str| c.points.iter().find(|p| p.name == n).unwrap().clone();
    let (m5, m7) = (corner("M5"), corner("M7"));
    let mut pts = vec![corner("M1"), corner("M3"), m5.clone(), m7.clone()];
    pts[2].world_m = m7.world_m;
    pts[3].world_m = m5.world_m;
    std::fs::write(
        d.join("run.calib.toml"),
        eeltrack::vision::calib::Calibration::to_toml(&pts),
    )
    .unwrap();
    let (code, err) = run(&["process", s(&v)]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("run.calib.toml"), "{err}");
    assert!(
        !out.exists(),
        "a track was written from an impossible calibration"
    );
}

#[test]
fn a_calibration_of_thousands_of_points_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.calib.toml");
    let pts: Vec<eeltrack::vision::calib::RefPoint> = (0..5000)
        .map(|i| {
            let (x, y) = ((i % 100) as f64 * 0.03, (i / 100) as f64 * 0.04);
            eeltrack::vision::calib::RefPoint {
                name: format!("P{i}"),
                pixel: [50.0 + 180.0 * x, 430.0 - 180.0 * y],
                world_m: [x, y],
            }
        })
        .collect();
    std::fs::write(&p, eeltrack::vision::calib::Calibration::to_toml(&pts)).unwrap();
    let started = std::time::Instant::now();
    let e = eeltrack::vision::calib::Calibration::load(&p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("5000 reference points") && e.contains("at most"),
        "{e}"
    );
    // A generous bound: the check comes before any quadratic work.
    assert!(started.elapsed().as_secs() < 10);
    // 900 points (under the limit) calibrate: the geometry checks are linear.
    let p2 = dir.path().join("many.calib.toml");
    std::fs::write(
        &p2,
        eeltrack::vision::calib::Calibration::to_toml(&pts[..900]),
    )
    .unwrap();
    let c = eeltrack::vision::calib::Calibration::load(&p2).unwrap();
    assert!(c.reprojection_rms_px < 0.01);
}

#[test]
fn a_calibration_point_with_three_numbers_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.toml");
    let mut text = String::from("units = \"m\"\n");
    for (i, (u, v, x, y)) in [
        (10.0, 400.0, 0.0, 0.0),
        (600.0, 400.0, 3.0, 0.0),
        (600.0, 20.0, 3.0, 2.0),
        (10.0, 20.0, 0.0, 2.0),
    ]
    .iter()
    .enumerate()
    {
        let px = if i == 2 {
            format!("[{u}, {v}, 7.0]")
        } else {
            format!("[{u}, {v}]")
        };
        text.push_str(&format!(
            "[[point]]\nname = \"M{i}\"\npixel = {px}\nworld = [{x}, {y}]\n"
        ));
    }
    std::fs::write(&p, &text).unwrap();
    let e = eeltrack::vision::calib::Calibration::load(&p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("c.toml") && e.contains("`M2`") && e.contains("3 numbers"),
        "{e}"
    );
    // The same for a corner of the pool outline.
    let fixed = text.replace(", 7.0]", "]");
    std::fs::write(
        &p,
        format!("{fixed}[pool]\noutline = [[0, 0], [3, 0, 1], [3, 2], [0, 2]]\n"),
    )
    .unwrap();
    let e = eeltrack::vision::calib::Calibration::load(&p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("c.toml") && e.contains("corner 2") && e.contains("3 numbers"),
        "{e}"
    );
}

#[test]
fn thresholds_that_contradict_each_other_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    refused(
        &["process", s(&v), "--canny-low", "80", "--canny-high", "20"],
        1,
        &["Canny thresholds are reversed"],
    );
    refused(
        &["process", s(&v), "--min-area", "0.1", "--max-area", "0.01"],
        1,
        &["area bounds are reversed"],
    );
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[edges]\nclose_px = 100000\n").unwrap();
    refused(
        &["process", s(&v), "--config", s(&cfg)],
        1,
        &["c.toml", "close_px"],
    );
    assert!(!dir.path().join("run.track.csv").exists());
}

#[test]
fn a_process_that_tracks_nothing_fails_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    // No blob of the robot's size can pass gates of 5–6 m².
    refused(
        &["process", s(&v), "--min-area", "5", "--max-area", "6"],
        1,
        &["no frame of", "was tracked", "area"],
    );
}

#[test]
fn frames_of_another_size_are_an_error_naming_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    small_video(d, "ref"); // for its calibration
    let frames = d.join("frames");
    std::fs::create_dir(&frames).unwrap();
    std::fs::copy(d.join("ref.calib.toml"), d.join("frames.calib.toml")).unwrap();
    for i in 0..12u32 {
        let (w, h) = if i < 6 { (640, 480) } else { (800, 600) };
        let img = image::GrayImage::from_pixel(w, h, image::Luma([120u8]));
        img.save(frames.join(format!("{i:04}.png"))).unwrap();
    }
    refused(
        &["process", s(&frames), "--fps", "15"],
        1,
        &["frame 6", "800×600", "640×480"],
    );
}

#[test]
fn render_to_an_unknown_container_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("x.txt");
    refused(
        &["render", "--duration", "1", "-o", s(&o)],
        1,
        &["x.txt", ".avi"],
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn the_library_checks_a_simulation_request_before_any_step() {
    // A library user can ask for what no flag allows: the request is checked all the same.
    use eeltrack::dynamics::Method;
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(
        GaitKind::Forward,
        GaitKind::Forward.paper_params(),
        4,
    ));
    let cfg = SimConfig {
        duration: 1.0,
        method: Method::Rk4 { dt: 1e-9 },
        ..Default::default()
    };
    let e = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap_err();
    assert!(e.to_string().contains("dt = 0.000000001 s"), "{e}");
    let cfg = SimConfig {
        duration: 1.0,
        start: Start::Observed([f64::NAN, 0.0, 0.0]),
        ..Default::default()
    };
    let e = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap_err();
    assert!(e.to_string().contains("x0"), "{e}");
}

#[test]
fn reference_points_ransac_left_out_are_named_on_the_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = small_video(d, "run");
    // Two of eight points with their world positions exchanged: RANSAC leaves both out.
    let text = std::fs::read_to_string(d.join("run.calib.toml")).unwrap();
    let c = eeltrack::vision::calib::Calibration::from_toml(&text, &d.join("x")).unwrap();
    let (a, b) = (c.points[1].clone(), c.points[5].clone());
    edited_calibration(d, &|n, px, w| {
        if n == a.name {
            (px, b.world_m)
        } else if n == b.name {
            (px, a.world_m)
        } else {
            (px, w)
        }
    });
    let (code, err) = run(&["process", s(&v)]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("RANSAC left out") && err.contains(&a.name) && err.contains(&b.name),
        "{err}"
    );
}

#[test]
fn a_robot_turning_the_other_way_has_a_negative_turn_rate_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The measured robot is the simulated one seen in a mirror: it turns the other way.
    let t = simulated_track(d, "m", GaitKind::Circular, 12.0, &|p| {
        [p[0], 2.0 - p[1], -p[2]]
    });
    let j = d.join("m.json");
    let (code, err) = run(&["compare", s(&t), "--json", s(&j)]);
    assert_eq!(code, Some(0), "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let r = v["runs"][0]["turn_rate_ratio"].as_f64().unwrap();
    assert!(
        r < -0.5,
        "turn-rate ratio {r}: the opposite turn must show as negative"
    );
    let o = eeltrack().args(["compare", s(&t)]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.lines()
            .any(|l| l.starts_with("FAILS:") && l.contains("turns the other way")),
        "{text}"
    );
}

/// Issue 30: Ctrl-C or SIGTERM while a video is being written (`render`, `process
/// --overlay`) removes the hidden temporary and exits 130 / 143; no output appears.
#[test]
fn an_interrupted_writer_leaves_no_temporary_behind() {
    for (signal, code) in [("-INT", 130), ("-TERM", 143)] {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let out = d.join("r.avi");
        let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("eeltrack"))
            .args([
                "render",
                "--gait",
                "turn_in_place",
                "--duration",
                "120",
                "-o",
            ])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let temporaries = || -> Vec<String> {
            std::fs::read_dir(d)
                .unwrap()
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(".eeltrack-"))
                .collect()
        };
        // Wait until the video's temporary is being written (at most 60 s).
        let t0 = std::time::Instant::now();
        while temporaries().is_empty() && t0.elapsed().as_secs() < 60 {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        assert!(!temporaries().is_empty(), "render never started writing");
        std::thread::sleep(std::time::Duration::from_millis(300));
        let killed = std::process::Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(code), "{signal}");
        assert!(temporaries().is_empty(), "{signal}: {:?}", temporaries());
        assert!(!out.exists(), "{signal}");
    }
}

/// Issue 30: a replay says nothing past its command log's end: `simulate` and `render` with a
/// `--duration` beyond it are refused (they replayed the log from its start again), naming
/// the log and its length; without `--duration` the log's length is used.
#[test]
fn a_replay_is_never_run_past_its_log() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = d.join("c.csv");
    std::fs::write(
        &log,
        "t,phi1,phi2,phi3,phi4\n0,0,0,0,0\n1,0.1,0,0,0\n2,0,0,0,0\n",
    )
    .unwrap();
    let out = d.join("s.csv");
    refused(
        &[
            "simulate",
            "--gait-csv",
            s(&log),
            "--duration",
            "30",
            "-o",
            s(&out),
        ],
        1,
        &["c.csv", "2.000 s long", "--duration 2.000 or less"],
    );
    assert!(!out.exists());
    let video = d.join("r.avi");
    refused(
        &[
            "render",
            "--gait-csv",
            s(&log),
            "--duration",
            "30",
            "-o",
            s(&video),
        ],
        1,
        &["2.000 s long"],
    );
    assert!(!video.exists());
    let (code, err) = run(&["simulate", "--gait-csv", s(&log), "-o", s(&out)]);
    assert_eq!(code, Some(0), "{err}");
}

/// Issue 30: a calibration whose `units` disagree with its values (metres declared as `cm`)
/// is refused before any work, saying which unit looks wrong — it used to spend minutes in
/// the detector and end in "no blob".
#[test]
fn a_calibration_in_the_wrong_units_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = small_video(d, "u");
    let calib = d.join("u.calib.toml");
    let text = std::fs::read_to_string(&calib).unwrap();
    assert!(text.contains("units = \"m\""), "{text}");
    let cm = d.join("cm.calib.toml");
    std::fs::write(&cm, text.replace("units = \"m\"", "units = \"cm\"")).unwrap();
    refused(
        &["process", s(&v), "--calib", s(&cm)],
        1,
        &["cm.calib.toml", "smaller than the robot", "units"],
    );
    assert!(!d.join("u.track.csv").exists(), "refused before tracking");
}

/// Issue 30: a video that cannot be written whole — a full disk; here a file-size limit, which
/// fails the writes the same way — is an error naming the file, and nothing is left behind.
/// OpenCV's writers do not report a failed write: without reading the file back, `render` and
/// `process --overlay` exited 0 with a truncated, unreadable video.
#[test]
fn a_video_that_cannot_be_written_whole_is_an_error_not_a_truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bin = assert_cmd::cargo::cargo_bin("eeltrack");
    // Writes past 300 KiB fail (EFBIG, the signal ignored) as they would on a full disk.
    let limited = |args: &str| {
        let o = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!(
                "trap '' XFSZ; ulimit -f 300; exec '{}' {args}",
                bin.display()
            ))
            .current_dir(d)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let leftovers = || -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(".eeltrack-"))
            .collect()
    };
    let (code, err) = limited("render --gait forward --duration 6 -o big.avi");
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("big") && err.contains("does not read back whole"),
        "{err}"
    );
    assert!(!d.join("big.avi").exists(), "no truncated video is kept");
    assert!(leftovers().is_empty(), "{:?}", leftovers());
    // The same for the overlay `process` draws (the track itself fits).
    let big = super::cli::small_video_secs(d, "long", 8.0, 3);
    let (code, err) = limited(&format!(
        "process {} --overlay long_over.avi",
        big.file_name().unwrap().to_string_lossy()
    ));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("does not read back whole"), "{err}");
    assert!(!d.join("long_over.avi").exists());
    assert!(leftovers().is_empty(), "{:?}", leftovers());
}
