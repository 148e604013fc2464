//! Bad input through the command line: a non-zero exit, one clear message naming the file and
//! the problem, no panic, and no output file (or temporary) left behind.

use assert_cmd::Command;
use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::vision::render::{frames_from_simulation, render, Scene};
use std::path::{Path, PathBuf};

fn eeltrack() -> Command {
    Command::cargo_bin("eeltrack").unwrap()
}

/// A short valid video (2 s) with its calibration in `dir`.
pub fn small_video(dir: &Path, stem: &str) -> PathBuf {
    small_video_secs(dir, stem, 2.0, 1)
}

/// A valid video of `secs` seconds (scene seed `seed`) with its calibration in `dir`.
pub fn small_video_secs(dir: &Path, stem: &str, secs: f64, seed: u64) -> PathBuf {
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(
        GaitKind::Forward,
        GaitKind::Forward.paper_params(),
        4,
    ));
    let scene = Scene {
        seed,
        ..Scene::default()
    };
    let cfg = SimConfig {
        duration: secs,
        rate: scene.fps,
        start: Start::Observed([1.0, 1.0, 0.0]),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let video = dir.join(format!("{stem}.avi"));
    render(
        &scene,
        &body,
        &frames_from_simulation(&body, &sim),
        &video,
        &dir.join(format!("{stem}.truth.csv")),
        &dir.join(format!("{stem}.calib.toml")),
    )
    .unwrap();
    video
}

/// Run `process` and check the failure: exit 1, stderr names `names` and says `says`, no
/// panic, and nothing at `output` nor any temporary file in its folder.
fn fails(args: &[&str], output: &Path, names: &str, says: &str) {
    let out = eeltrack().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code for {args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(names), "message should name `{names}`: {err}");
    assert!(
        err.to_lowercase().contains(says),
        "message should say `{says}`: {err}"
    );
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("eeltrack: error"))
            .count(),
        1,
        "{err}"
    );
    assert!(!output.exists(), "{} was left behind", output.display());
    if let Some(dir) = output.parent().filter(|d| d.is_dir()) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            assert!(!n.starts_with(".eeltrack-"), "temporary {n} left behind");
        }
    }
}

#[test]
fn missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("nothing.avi");
    fails(
        &["process", v.to_str().unwrap()],
        &dir.path().join("nothing.track.csv"),
        "nothing.avi",
        "no such file",
    );
}

#[test]
fn text_file_named_avi() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("notes.avi");
    std::fs::write(&v, "this is not a video\n").unwrap();
    std::fs::write(
        dir.path().join("calib.toml"),
        Scene::default().calibration_toml().unwrap(),
    )
    .unwrap();
    fails(
        &["process", v.to_str().unwrap()],
        &dir.path().join("notes.track.csv"),
        "notes.avi",
        "cannot open as a video",
    );
}

#[test]
fn truncated_video() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "cut");
    let bytes = std::fs::read(&v).unwrap();
    std::fs::write(&v, &bytes[..bytes.len() / 2]).unwrap();
    fails(
        &["process", v.to_str().unwrap()],
        &dir.path().join("cut.track.csv"),
        "cut.avi",
        "truncated",
    );
}

#[test]
fn video_with_no_frames() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("empty.avi");
    let w = eeltrack::vision::cv::VideoOut::create(&v, 15.0, 640, 480, 90).unwrap();
    w.finish().unwrap();
    std::fs::write(
        dir.path().join("empty.calib.toml"),
        Scene::default().calibration_toml().unwrap(),
    )
    .unwrap();
    let out = eeltrack()
        .args(["process", v.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("empty.avi") && (err.contains("no frames") || err.contains("cannot open")),
        "{err}"
    );
    assert!(!dir.path().join("empty.track.csv").exists());
}

#[test]
fn no_calibration_says_where_it_looked() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    std::fs::remove_file(dir.path().join("run.calib.toml")).unwrap();
    fails(
        &["process", v.to_str().unwrap()],
        &dir.path().join("run.track.csv"),
        "run.calib.toml",
        "no calibration found",
    );
    // It says which command makes one.
    let out = eeltrack()
        .args(["process", v.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("eeltrack calibrate"), "{err}");
}

/// `calibrate` through the command line: the calibration and its picture written and
/// printed, nothing replaced without --force, a bad hint a usage error (2), a layout that
/// names no such marker or has a bad field an error naming the file, and nothing left behind.
#[test]
fn calibrate_writes_once_and_refuses_bad_layouts_and_hints() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let calib = dir.path().join("run.calib.toml");
    let layout = dir.path().join("pool.layout.toml");
    let text: String = std::fs::read_to_string(&calib)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("pixel"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&layout, &text).unwrap();
    std::fs::remove_file(&calib).unwrap();
    let run = |args: &[&str]| eeltrack().args(args).output().unwrap();
    let (vs, ls) = (v.to_str().unwrap(), layout.to_str().unwrap());
    let out = run(&["calibrate", vs, "--layout", ls]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        said.contains("8 of 8 markers") && said.contains("run.calib.png"),
        "{said}"
    );
    assert!(calib.is_file() && dir.path().join("run.calib.png").is_file());
    let before = std::fs::read(&calib).unwrap();
    let out = run(&["calibrate", vs, "--layout", ls]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read(&calib).unwrap(), before);
    assert!(run(&["calibrate", vs, "--layout", ls, "--force"])
        .status
        .success());
    // The made calibration is the one `process` finds, and it tracks.
    assert!(run(&["process", vs]).status.success());
    let o = dir.path().join("o.calib.toml");
    let os = o.to_str().unwrap();
    for (hint, code, says) in [
        ("M1", 2, "NAME=U,V"),
        ("M1=1,x", 2, "two numbers"),
        ("NOPE=10,10", 1, "no marker `NOPE`"),
        ("M1=-5,10", 1, "outside"),
    ] {
        let out = run(&["calibrate", vs, "--layout", ls, "-o", os, "--hint", hint]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{hint}: {err}");
        assert!(err.contains(says), "{hint}: {err}");
        assert!(!o.exists());
    }
    for (bad, says) in [
        (
            text.replace("units = \"m\"", "units = \"inch\""),
            "unknown unit",
        ),
        (format!("{text}image_up = \"north\"\n"), "image_up"),
        (
            text.replace("world = [0.1200, 0.1200]", "world = [0.12]"),
            "two",
        ),
        ("units = \"m\"\n".to_string(), "at least 4"),
    ] {
        let l2 = dir.path().join("bad.layout.toml");
        std::fs::write(&l2, bad).unwrap();
        let out = run(&["calibrate", vs, "--layout", l2.to_str().unwrap(), "-o", os]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains("bad.layout.toml") && err.contains(says),
            "{says}: {err}"
        );
        assert!(!o.exists());
    }
    // The output may not be an input.
    let out = run(&["calibrate", vs, "--layout", ls, "-o", ls, "--force"]);
    assert_eq!(out.status.code(), Some(1));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".eeltrack-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn degenerate_calibrations_are_refused_naming_file_and_point() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let good = std::fs::read_to_string(dir.path().join("run.calib.toml")).unwrap();
    let point = |name: &str, px: &str, w: &str| {
        format!("[[point]]\nname = \"{name}\"\npixel = {px}\nworld = {w}\n")
    };
    let cases: Vec<(String, &str, &str)> = vec![
        (
            format!(
                "units = \"m\"\n{}{}{}",
                point("A", "[10.0, 10.0]", "[0.0, 0.0]"),
                point("B", "[100.0, 10.0]", "[1.0, 0.0]"),
                point("C", "[100.0, 100.0]", "[1.0, 1.0]")
            ),
            "calib.toml",
            "at least 4",
        ),
        (
            format!(
                "units = \"m\"\n{}{}{}{}",
                point("A", "[10.0, 10.0]", "[0.0, 0.0]"),
                point("B", "[100.0, 10.0]", "[1.0, 0.0]"),
                point("C", "[190.0, 10.0]", "[2.0, 0.0]"),
                point("D", "[100.0, 100.0]", "[1.0, 1.0]")
            ),
            "`C`",
            "collinear",
        ),
        (
            format!(
                "units = \"m\"\n{}{}{}{}",
                point("A", "[10.0, 10.0]", "[0.0, 0.0]"),
                point("B", "[100.0, 10.0]", "[1.0, 0.0]"),
                point("C", "[100.0, 10.0]", "[1.0, 1.0]"),
                point("D", "[10.0, 100.0]", "[0.0, 1.0]")
            ),
            "`C`",
            "duplicates",
        ),
        (
            format!(
                "units = \"m\"\n{}{}{}{}",
                point("A", "[10.0, 10.0]", "[0.0, 0.0]"),
                point("B", "[100.0, nan]", "[1.0, 0.0]"),
                point("C", "[100.0, 100.0]", "[1.0, 1.0]"),
                point("D", "[10.0, 100.0]", "[0.0, 1.0]")
            ),
            "`B`",
            "nan",
        ),
        (
            good.replace("units = \"m\"", "units = \"furlong\""),
            "calib.toml",
            "unknown unit",
        ),
    ];
    for (text, names, says) in cases {
        let c = dir.path().join("bad.calib.toml");
        std::fs::write(&c, text).unwrap();
        let out = dir.path().join("bad.track.csv");
        fails(
            &[
                "process",
                v.to_str().unwrap(),
                "--calib",
                c.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ],
            &out,
            names,
            says,
        );
        let err = String::from_utf8_lossy(
            &eeltrack()
                .args([
                    "process",
                    v.to_str().unwrap(),
                    "--calib",
                    c.to_str().unwrap(),
                    "-o",
                    out.to_str().unwrap(),
                ])
                .output()
                .unwrap()
                .stderr,
        )
        .into_owned();
        assert!(err.contains("bad.calib.toml"), "{err}");
    }
}

#[test]
fn unwritable_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let blocker = dir.path().join("afile");
    std::fs::write(&blocker, "x").unwrap();
    let out = blocker.join("out.csv");
    fails(
        &["process", v.to_str().unwrap(), "-o", out.to_str().unwrap()],
        &out,
        "out.csv",
        "cannot write",
    );
}

#[test]
fn an_existing_output_is_kept_when_processing_fails() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let out = dir.path().join("keep.csv");
    std::fs::write(&out, "precious\n").unwrap();
    let c = dir.path().join("bad.calib.toml");
    std::fs::write(&c, "units = \"m\"\n").unwrap();
    let r = eeltrack()
        .args([
            "process",
            v.to_str().unwrap(),
            "--calib",
            c.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious\n");
}

/// Issue 12: `-o` or `--overlay` naming the input video (or its calibration) is refused before
/// any work, and the input is untouched.
#[test]
fn an_output_naming_an_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let before = std::fs::read(&v).unwrap();
    let calib = dir.path().join("run.calib.toml");
    for args in [
        vec!["-o", v.to_str().unwrap()],
        vec!["--overlay", v.to_str().unwrap()],
        vec!["-o", calib.to_str().unwrap()],
    ] {
        let r = eeltrack()
            .arg("process")
            .arg(&v)
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains("would overwrite the input"), "{args:?}: {err}");
    }
    assert_eq!(std::fs::read(&v).unwrap(), before, "the video was touched");
}

#[test]
fn process_writes_track_sidecar_and_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let ov = dir.path().join("qa.avi");
    eeltrack()
        .args([
            "process",
            v.to_str().unwrap(),
            "--overlay",
            ov.to_str().unwrap(),
        ])
        .assert()
        .success();
    let csv = std::fs::read_to_string(dir.path().join("run.track.csv")).unwrap();
    assert!(csv.starts_with("frame,t,x,y,theta,u,v,area,status,axis_length\n"));
    assert_eq!(csv.lines().count(), 32);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run.track.json")).unwrap())
            .unwrap();
    assert_eq!(json["counts"]["ok"], 31);
    assert!(json["input"]["sha256"].as_str().unwrap().len() == 64);
    assert!(json["calibration"]["reprojection_rms_px"].as_f64().unwrap() < 0.01);
    let info = eeltrack::vision::pipeline::probe(&ov).unwrap();
    assert_eq!(info.frame_count, 31);
}

#[test]
fn simulate_rejects_bad_gaits_and_models() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim.csv");
    let o = out.to_str().unwrap();
    let run = |args: &[&str]| {
        let r = eeltrack().args(args).output().unwrap();
        (
            r.status.code(),
            String::from_utf8_lossy(&r.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["simulate", "--gait", "moonwalk", "-o", o]);
    assert_eq!(code, Some(1));
    assert!(err.contains("unknown gait `moonwalk`"), "{err}");
    let model = dir.path().join("m.toml");
    std::fs::write(&model, "[defaults]\nmass = -0.1\n").unwrap();
    let (code, err) = run(&["simulate", "--model", model.to_str().unwrap(), "-o", o]);
    assert_eq!(code, Some(1));
    assert!(err.contains("m.toml") && err.contains("mass"), "{err}");
    std::fs::write(&model, "[[link]]\nmass = 0.2\n").unwrap();
    let (_, err) = run(&["simulate", "--model", model.to_str().unwrap(), "-o", o]);
    assert!(
        err.contains("m.toml") && err.contains("index"),
        "missing field: {err}"
    );
    std::fs::write(&model, "n_links = 2\n").unwrap();
    let (_, err) = run(&["simulate", "--model", model.to_str().unwrap(), "-o", o]);
    assert!(err.contains("n_links"), "{err}");
    let g = dir.path().join("cmd.csv");
    std::fs::write(&g, "t,phi1,phi2,phi3,phi4\n0,0,0,0,0\n0.1,0,0,0\n").unwrap();
    let (_, err) = run(&["simulate", "--gait-csv", g.to_str().unwrap(), "-o", o]);
    assert!(err.contains("cmd.csv") && err.contains("line 3"), "{err}");
    std::fs::write(
        &g,
        "t,phi1,phi2,phi3,phi4\n0,0,0,0,0\n0.2,0,0,0,0\n0.1,0,0,0,0\n",
    )
    .unwrap();
    let (_, err) = run(&["simulate", "--gait-csv", g.to_str().unwrap(), "-o", o]);
    assert!(
        err.contains("cmd.csv") && err.contains("line 4") && err.contains("does not increase"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn simulate_writes_the_documented_columns_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim.csv");
    let png = dir.path().join("path.png");
    eeltrack()
        .args([
            "simulate",
            "--gait",
            "forward",
            "--duration",
            "4",
            "--rate",
            "10",
            "-o",
            out.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ])
        .assert()
        .success();
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(
        csv.starts_with("t,x,y,theta,x_mid,y_mid,theta_mid,phi1,phi2,phi3,phi4\n"),
        "{csv}"
    );
    assert_eq!(csv.lines().count(), 42);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1000, 700));
    // Beside the path: heading and joint angles against time.
    for companion in ["path.heading.png", "path.joints.png"] {
        let img = image::open(dir.path().join(companion)).unwrap();
        assert_eq!((img.width(), img.height()), (1000, 450), "{companion}");
    }
    // A commanded-angle CSV replays.
    let g = dir.path().join("cmd.csv");
    let mut text = String::from("t,phi1,phi2,phi3,phi4\n");
    for i in 0..=40 {
        let t = i as f64 * 0.1;
        text.push_str(&format!(
            "{t},{},{},{},{}\n",
            (3.0 * t).sin() * 0.5,
            (3.0 * t - 1.0).sin() * 0.5,
            (3.0 * t - 2.0).sin() * 0.5,
            (3.0 * t - 3.0).sin() * 0.5
        ));
    }
    std::fs::write(&g, text).unwrap();
    eeltrack()
        .args([
            "simulate",
            "--gait-csv",
            g.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .assert()
        .success();
}

/// Issue 30: a run description whose gait cannot be compared says so, naming the run file
/// and the key, instead of "shorter than one gait period" about the track; a track whose `t`
/// starts after the commanded gait ends says its clock is offset, not "no ok rows".
#[test]
fn gaits_that_cannot_be_compared_and_offset_clocks_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video_secs(dir.path(), "run", 3.0, 2);
    let track = dir.path().join("run.track.csv");
    let out = eeltrack()
        .args(["process", v.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = dir.path().join("run.run.toml");
    let report = dir.path().join("run.compare.json");
    let ts = track.to_str().unwrap();
    let args = ["compare", ts, "--json", report.to_str().unwrap()];
    for (gait, says) in [
        ("name = \"forward\"\nomega = 0\n", "omega = 0"),
        (
            "name = \"forward\"\nduration = 0.01\n",
            "shorter than one period of the gait",
        ),
    ] {
        std::fs::write(&run, format!("[gait]\n{gait}")).unwrap();
        fails(&args, &report, "run.run.toml", says);
    }
    // The track's clock 3000 s late, against a gait commanded for 3 s.
    std::fs::write(&run, "[gait]\nname = \"forward\"\nduration = 3.0\n").unwrap();
    let text = std::fs::read_to_string(&track).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let t_col = header.split(',').position(|c| c == "t").unwrap();
    let mut shifted = vec![header];
    for l in lines {
        let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
        if let Ok(t) = f[t_col].parse::<f64>() {
            f[t_col] = format!("{}", t + 3000.0);
        }
        shifted.push(f.join(","));
    }
    std::fs::write(&track, shifted.join("\n") + "\n").unwrap();
    fails(
        &args,
        &report,
        "run.track.csv",
        "after the commanded gait ends",
    );
}

/// Issue 30: `mu_w = 1e12` in a model file is refused at once as a unit error, naming the
/// field and the drag coefficient it implies (it used to run out of integration steps after
/// 90 s and blame the gait).
#[test]
fn an_implausible_drag_coefficient_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.toml");
    std::fs::write(&model, "[fluid]\nmu_w = 1e12\n").unwrap();
    let out_csv = dir.path().join("s.csv");
    fails(
        &[
            "simulate",
            "--gait",
            "forward",
            "--model",
            model.to_str().unwrap(),
            "-o",
            out_csv.to_str().unwrap(),
        ],
        &out_csv,
        "fluid.mu_w",
        "drag coefficient",
    );
    // The paper's value and a hundred times it load.
    for v in ["2.5", "250"] {
        std::fs::write(&model, format!("[fluid]\nmu_w = {v}\n")).unwrap();
        let out = eeltrack()
            .args([
                "simulate",
                "--gait",
                "forward",
                "--duration",
                "1",
                "--model",
            ])
            .arg(&model)
            .arg("-o")
            .arg(&out_csv)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{v}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// Issue 30: a video FFmpeg cannot open says why, from the file itself: an MP4 cut off
/// before its index is "truncated" (not "not a video"), an empty file is empty.
#[test]
fn unopenable_videos_say_why() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("videos/experiment/forward.mp4"),
    )
    .unwrap();
    let calib = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("videos/experiment/forward.calib.toml"),
    )
    .unwrap();
    for (stem, bytes, says) in [
        ("cut", &src[..src.len() / 2], "truncated"),
        ("empty", &src[..0], "empty"),
    ] {
        let v = dir.path().join(format!("{stem}.mp4"));
        std::fs::write(&v, bytes).unwrap();
        std::fs::write(dir.path().join(format!("{stem}.calib.toml")), &calib).unwrap();
        fails(
            &["process", v.to_str().unwrap()],
            &dir.path().join(format!("{stem}.track.csv")),
            &format!("{stem}.mp4"),
            says,
        );
    }
}

/// Issue 30: `render` with the robot at the pool's corner (the simulation's origin, the old
/// default) or swimming out of the pool is refused before any frame is written, saying when
/// and where; by default the robot starts in the pool's middle.
#[test]
fn render_refuses_a_robot_outside_the_pool_and_starts_in_its_middle() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("r.avi");
    let vs = v.to_str().unwrap();
    for args in [
        vec![
            "render",
            "--duration",
            "1",
            "--x0",
            "0",
            "--y0",
            "0",
            "-o",
            vs,
        ],
        vec![
            "render",
            "--duration",
            "30",
            "--x0",
            "2.8",
            "--y0",
            "1",
            "-o",
            vs,
        ],
    ] {
        fails(&args, &v, "pool", "outside");
    }
    let out = eeltrack()
        .args(["render", "--duration", "1", "-o", vs])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let truth = std::fs::read_to_string(dir.path().join("r.truth.csv")).unwrap();
    let first: Vec<f64> = truth
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (first[2] - 1.5).abs() < 0.2 && (first[3] - 1.0).abs() < 0.2,
        "{first:?}"
    );
}

/// Issue 30: a `[pool] outline` away from every reference point is refused at once, naming
/// the outline (it used to end in "no blob" after the whole video).
#[test]
fn an_outline_away_from_every_point_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let v = small_video(dir.path(), "run");
    let calib = dir.path().join("run.calib.toml");
    let good = std::fs::read_to_string(&calib).unwrap();
    std::fs::write(
        &calib,
        format!("{good}\n[pool]\noutline = [[30, 20], [33, 20], [33, 22], [30, 22]]\n"),
    )
    .unwrap();
    fails(
        &["process", v.to_str().unwrap()],
        &dir.path().join("run.track.csv"),
        "run.calib.toml",
        "outline lies away from every reference point",
    );
    // The pool's own outline is fine.
    std::fs::write(
        &calib,
        format!("{good}\n[pool]\noutline = [[0, 0], [3, 0], [3, 2], [0, 2]]\n"),
    )
    .unwrap();
    let out = eeltrack()
        .args(["process", v.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Issue 31: a job reads its run description and its model file once. `process` used to parse
/// the run description 3–4 times (the travel direction, the body prior, the commands, the
/// head/tail simulation) and again for its comparison; now `ProcessRequest::job` reads it and
/// every stage, the comparison included, uses what it read. Counted by path (`eeltrack::loads`).
#[test]
fn a_job_reads_its_run_description_and_model_once() {
    use eeltrack::jobs::compare::{compare_fresh_track, run_compare, CompareJob};
    use eeltrack::jobs::process::{process, ProcessConfigFile, ProcessRequest};
    use eeltrack::loads::times_parsed;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let video = small_video_secs(d, "once", 3.0, 2);
    let model = d.join("once.model.toml");
    std::fs::write(&model, "name = \"once\"\n").unwrap();
    let run = d.join("once.run.toml");
    std::fs::write(
        &run,
        "[gait]\nname = \"forward\"\nduration = 3.0\n[model]\nfile = \"once.model.toml\"\n",
    )
    .unwrap();
    let job = ProcessRequest {
        input: video,
        config: ProcessConfigFile::default(),
        travel_given: false,
        run: None,
        calib: None,
        output: None,
        overlay: None,
        fps: None,
    }
    .job()
    .unwrap();
    let spec = job
        .run
        .as_ref()
        .expect("the run description beside the video");
    assert_eq!(spec.model_path.as_deref(), Some(model.as_path()));
    let done = process(&job, &|_| {}).unwrap();
    assert!(done.sidecar.counts["ok"] > 0);
    let lines = compare_fresh_track(&job.output, spec).unwrap();
    assert!(
        lines.iter().any(|l| l.starts_with("compared with")),
        "{lines:?}"
    );
    assert_eq!(times_parsed(&run), 1, "the run description, by process");
    assert_eq!(times_parsed(&model), 1, "the model file, by process");
    // `compare` is another job: it reads each once more.
    run_compare(&CompareJob {
        track: job.output.clone(),
        run: None,
        model: None,
        effects: Vec::new(),
        json: None,
        report: None,
        residuals: Some(d.join("once.r.csv")),
        overlay: None,
    })
    .unwrap();
    assert_eq!(times_parsed(&run), 2, "the run description, by compare");
    assert_eq!(times_parsed(&model), 2, "the model file, by compare");
}

/// `eeltrack` runs the commands that read no frame itself (`diagnose` among them: it reads
/// tracks and postures) and hands the others to `eeltrack-vision`: alone in a folder, it
/// answers `diagnose` with that command's own error and `process` with the missing
/// `eeltrack-vision`. A `diagnose` handed over would say `eeltrack-vision` is missing.
#[test]
fn diagnose_runs_without_the_vision_executable() {
    let dir = tempfile::tempdir().unwrap();
    let alone = dir.path().join("eeltrack");
    std::fs::copy(assert_cmd::cargo::cargo_bin("eeltrack"), &alone).unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(&alone)
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = run(&["diagnose", "a.track.csv", "b.track.csv"]);
    assert!(err.contains("a.track.csv"), "{err}");
    assert!(!err.contains("eeltrack-vision"), "{err}");
    let err = run(&["process", "a.avi"]);
    assert!(err.contains("eeltrack-vision"), "{err}");
}
