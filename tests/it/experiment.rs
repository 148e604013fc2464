//! The shipped experiment (videos/experiment, truth in fixtures/experiment): the main job
//! finds its hidden effect and writes a report that opens in a browser with every figure, and
//! every command of docs/tutorial.md runs.

use assert_cmd::Command;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The hidden effect's amounts, from fixtures/experiment/hidden.toml.
fn hidden_current() -> (f64, f64) {
    let text = std::fs::read_to_string(root().join("fixtures/experiment/hidden.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    let e = &v["effect"][0];
    assert_eq!(e["name"].as_str(), Some("current"));
    (e["V_x"].as_float().unwrap(), e["V_y"].as_float().unwrap())
}

/// Copy the experiment's inputs (videos, calibrations, run descriptions) into `dir`.
fn copy_inputs(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for e in std::fs::read_dir(root().join("videos/experiment")).unwrap() {
        let p = e.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
        }
    }
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

fn within(a: f64, truth: f64, rel: f64) -> bool {
    (a - truth).abs() <= rel * truth.abs()
}

/// What `bash scripts/sample.sh` runs, into a temporary folder: the verdict names the current
/// with both components within 10 % of the truth, the last line is the report's path, and
/// the report opens in headless Chromium with every figure decoded and nothing sticking out.
#[test]
fn the_main_job_names_the_hidden_current_and_writes_a_report_that_opens() {
    let tmp = tempfile::tempdir().unwrap();
    let videos = tmp.path().join("experiment");
    copy_inputs(&videos);
    let out = tmp.path().join("batch");
    let report = out.join("report");
    let o = Command::cargo_bin("eeltrack")
        .unwrap()
        .arg("batch")
        .arg(&videos)
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    let n = lines.len();
    assert!(n >= 2, "{stdout}");
    assert!(
        lines[n - 2].starts_with("verdict: current: "),
        "the verdict line: {stdout}"
    );
    assert_eq!(
        lines[n - 1],
        format!("report: {}", report.join("report.html").display())
    );
    // Every video tracked on (nearly) every frame, and the truth recovered.
    let summary = json(&out.join("summary.json"));
    for v in summary["videos"].as_array().unwrap() {
        let frames = v["frames"].as_f64().unwrap();
        let tracked = v["ok"].as_f64().unwrap() + v["interpolated"].as_f64().unwrap();
        assert!(tracked >= 0.97 * frames, "{v}");
    }
    let d = json(&out.join("diagnosis.json"));
    assert_eq!(
        d["selected"],
        serde_json::json!(["current"]),
        "{}",
        d["verdict"]
    );
    let step = &d["steps"][0]["params"];
    let (vx, vy) = hidden_current();
    let fx = step["current.V_x"]["value"].as_f64().unwrap();
    let fy = step["current.V_y"]["value"].as_f64().unwrap();
    assert!(
        within(fx, vx, 0.10) && within(fy, vy, 0.10),
        "V = ({fx}, {fy}), truth ({vx}, {vy})"
    );
    // Issue 28: the intervals hold the truth (they were printed as ± 0.0000 around it) and
    // say how they were made.
    for (k, truth) in [("current.V_x", vx), ("current.V_y", vy)] {
        let ci = step[k]["ci95"].as_array().expect("an interval");
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(
            lo <= truth && truth <= hi,
            "{k}: [{lo}, {hi}] misses {truth}"
        );
        assert!(step[k]["ci95_method"].is_string(), "{}", step[k]);
    }
    // The error falls by more than ten times, to within a few noise floors.
    let ladder = d["ladder"].as_array().unwrap();
    let (before, after) = (
        ladder[0]["position_rmse_m"].as_f64().unwrap(),
        ladder[ladder.len() - 1]["position_rmse_m"]
            .as_f64()
            .unwrap(),
    );
    assert!(after < before / 10.0, "{before} → {after}");
    assert!(d["unexplained"].is_null(), "{}", d["unexplained"]);

    // The report: the sections in order, every figure and still there.
    let html = std::fs::read_to_string(report.join("report.html")).unwrap();
    // The turn in place's two-wave gait looks the same from either end in its path; its
    // joint angles against the commands tell the head (issue 26): decided, right, and no
    // ambiguity warning in the report.
    let sidecar = json(&out.join("turn_in_place.track.json"));
    assert_eq!(
        sidecar["head_tail"]["method"], "commanded phase",
        "{}",
        sidecar["head_tail"]
    );
    assert_eq!(sidecar["head_tail"]["ambiguous"], serde_json::json!(false));
    let truth = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/experiment/turn_in_place.truth.csv"),
    )
    .unwrap();
    let track = std::fs::read_to_string(out.join("turn_in_place.track.csv")).unwrap();
    let theta_of = |text: &str, col: &str| -> std::collections::HashMap<String, f64> {
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let i = r.headers().unwrap().iter().position(|h| h == col).unwrap();
        r.records()
            .map(|x| x.unwrap())
            .filter(|x| !x[i].is_empty())
            .map(|x| (x[0].to_string(), x[i].parse().unwrap()))
            .collect()
    };
    let (want, got) = (theta_of(&truth, "theta"), theta_of(&track, "theta"));
    let flips = got
        .iter()
        .filter(|(f, th)| {
            let d = (*th - want[*f] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            d.abs() > std::f64::consts::FRAC_PI_2
        })
        .count();
    assert_eq!(flips, 0, "turn in place read head for tail");
    assert!(!html.contains("turn_in_place.mp4: the gait looks the same from either end"));
    for other in ["forward", "backward", "circular"] {
        let s = json(&out.join(format!("{other}.track.json")));
        // (their gaits name a direction of travel: no comparison, no `head_tail`)
        assert_ne!(
            s["head_tail"]["ambiguous"],
            serde_json::json!(true),
            "{other}"
        );
    }
    let order = [
        "1. Tracking quality",
        "2. Measured against simulated",
        "3. Where the model fails",
        "4. Diagnosis",
        "5. Error ladder",
        "6. Before and after, on the video",
    ];
    let mut at = 0;
    for h in order {
        let i = html[at..]
            .find(h)
            .unwrap_or_else(|| panic!("section {h:?} missing or out of order"));
        at += i;
    }
    for stem in ["forward", "backward", "circular", "turn_in_place"] {
        for f in ["qa.png", "path.png", "heading.png", "models.png"] {
            assert!(report.join(format!("{stem}.{f}")).exists(), "{stem}.{f}");
        }
    }
    // 4 QA frames, 4 × (path, heading), the ladder, 4 stills; on a wide window and on half a
    // laptop's screen (wide tables scroll in their own box there).
    for width in [1100, 700] {
        let (decoded, overflowing) =
            crate::browser::open(&report.join("report.html"), tmp.path(), width);
        assert_eq!(decoded, "17/17", "figures decoded at {width} px");
        assert_eq!(
            overflowing, 0,
            "elements sticking out of the page at {width} px"
        );
    }
}

/// Every ```sh block of docs/tutorial.md, in order, from a copy of the repository's
/// experiment, with `eeltrack` on the PATH; then what the page says happens does.
#[test]
fn every_command_of_the_tutorial_runs_and_the_error_falls() {
    let text = std::fs::read_to_string(root().join("docs/tutorial.md")).unwrap();
    let mut blocks = Vec::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        match (&mut current, line.trim_end()) {
            (None, "```sh") => current = Some(String::new()),
            (Some(b), "```") => {
                blocks.push(std::mem::take(b));
                current = None;
            }
            (Some(b), l) => {
                b.push_str(l);
                b.push('\n');
            }
            _ => {}
        }
    }
    assert!(blocks.len() >= 8, "{} command blocks", blocks.len());
    let tmp = tempfile::tempdir().unwrap();
    copy_inputs(&tmp.path().join("videos/experiment"));
    std::fs::create_dir_all(tmp.path().join("layouts")).unwrap();
    std::fs::copy(
        root().join("layouts/experiment.layout.toml"),
        tmp.path().join("layouts/experiment.layout.toml"),
    )
    .unwrap();
    let bin = assert_cmd::cargo::cargo_bin("eeltrack");
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    for b in &blocks {
        let o = std::process::Command::new("bash")
            .args(["-euo", "pipefail", "-c", b])
            .current_dir(tmp.path())
            .env("PATH", &path)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "tutorial block failed:\n{b}\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let x = tmp.path().join("my_experiment");
    // Step 1: the calibrations were made by `calibrate` from the layout, not shipped.
    let made = std::fs::read_to_string(x.join("forward.calib.toml")).unwrap();
    assert!(made.contains("Written by `eeltrack calibrate`"), "{made}");
    assert!(x.join("forward.calib.png").is_file());
    // Step 2: the paper's model misses the forward run far above the noise floor.
    let first = json(&x.join("forward.compare.json"));
    let rmse0 = first["runs"][0]["position_rmse_m"].as_f64().unwrap();
    assert!(first["runs"][0]["error_over_floor"].as_f64().unwrap() > 10.0);
    assert!(x.join("forward_report/report.html").exists());
    // Step 4: the current named; step 5: measured within 10 % of the truth.
    let d = json(&x.join("diagnosis.json"));
    assert_eq!(d["selected"], serde_json::json!(["current"]));
    let (vx, vy) = hidden_current();
    let fit = json(&x.join("fit.json"));
    let fx = fit["params"]["current.V_x"]["value"].as_f64().unwrap();
    let fy = fit["params"]["current.V_y"]["value"].as_f64().unwrap();
    assert!(within(fx, vx, 0.10) && within(fy, vy, 0.10), "({fx}, {fy})");
    // Step 6: with the current in the model the error falls more than five times, and the
    // batch on the edited run descriptions finds nothing more.
    let second = json(&x.join("forward.with_current.json"));
    let rmse1 = second["runs"][0]["position_rmse_m"].as_f64().unwrap();
    assert!(rmse1 < rmse0 / 5.0, "{rmse0} → {rmse1}");
    let s = json(&x.join("eeltrack-batch/summary.json"));
    assert_eq!(
        s["diagnosis"]["selected"],
        serde_json::json!([]),
        "{}",
        s["diagnosis"]
    );
    assert!(x.join("report/report.html").exists());
}
