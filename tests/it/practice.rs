//! Tracking independent footage at default settings (issue 10): the six practice runs of
//! `../shared/practice/`, made by a simulator and a renderer nobody on this project wrote
//! (tiled floor, moving caustics, shadow, motion blur, glare, a semi-transparent body with
//! joint housings, MJPG), against their `pN.truth.csv`. Only the input paths are given:
//! every threshold is the default, the run description is found beside the video.

use eeltrack::compare::run::locate_run;
use eeltrack::process::{process, ProcessJob};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::track::{Status, TrackParams, Travel};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

fn practice_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/practice")
}

#[derive(Debug)]
struct Figures {
    coverage: f64,
    position_rmse_m: f64,
    heading_rmse_rad: f64,
    flips: usize,
}

/// Track run `name` as `eeltrack process` does with no flag (the gait's direction of travel
/// from the run description, outputs into a temporary folder) and score it.
fn track_practice(name: &str) -> Figures {
    let dir = practice_dir().join(name);
    let video = dir.join(format!("{name}.avi"));
    let out = tempfile::tempdir().unwrap();
    let run = locate_run(&video, None).ok();
    let mut track = TrackParams::default();
    if let Some(g) = run
        .as_deref()
        .and_then(eeltrack::compare::run::gait_name_of)
    {
        track.travel = eeltrack::compare::run::expected_travel(&g);
    }
    assert_eq!(
        track.travel,
        Travel::Unknown,
        "{name}: a replay gives no direction"
    );
    let job = ProcessJob {
        input: video,
        calib: dir.join(format!("{name}.calib.toml")),
        output: out.path().join(format!("{name}.track.csv")),
        overlay: None,
        edges: EdgeParams::default(),
        track,
        fps: None,
        run,
    };
    let done = process(&job, &|_| {}).unwrap();
    let truth = std::fs::read_to_string(dir.join(format!("{name}.truth.csv"))).unwrap();
    let mut rdr = csv::Reader::from_reader(truth.as_bytes());
    let (mut se, mut sh, mut n, mut good, mut rows, mut flips) = (0.0, 0.0, 0, 0, 0, 0);
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let f = |i: usize| rec[i].parse::<f64>().unwrap();
        let frame = f(0) as usize;
        rows += 1;
        let Some(r) = done.track.rows.iter().find(|r| r.frame == frame) else {
            continue;
        };
        if !matches!(r.status, Status::Ok | Status::Interpolated) {
            continue;
        }
        good += 1;
        let p = r.pose.unwrap();
        se += (p[0] - f(3)).powi(2) + (p[1] - f(4)).powi(2);
        let dh = (p[2] - f(5) + PI).rem_euclid(2.0 * PI) - PI;
        if dh.abs() > PI / 2.0 {
            flips += 1;
        } else {
            sh += dh * dh;
        }
        n += 1;
    }
    let fig = Figures {
        coverage: good as f64 / rows as f64,
        position_rmse_m: (se / n as f64).sqrt(),
        heading_rmse_rad: (sh / (n - flips).max(1) as f64).sqrt(),
        flips,
    };
    eprintln!("{name}: {fig:?}");
    fig
}

/// The issue's figures: ≥ 98 % of frames ok or interpolated, position RMSE ≤ 2 mm, heading
/// RMSE ≤ 0.5°, no head–tail flip, over all tracked frames (glare frames included).
fn assert_issue_figures(name: &str) {
    let f = track_practice(name);
    assert!(f.coverage >= 0.98, "{name}: {f:?}");
    assert_eq!(f.flips, 0, "{name}: {f:?}");
    assert!(f.heading_rmse_rad <= 0.5f64.to_radians(), "{name}: {f:?}");
    assert!(f.position_rmse_m <= 0.002, "{name}: {f:?}");
}

#[test]
fn practice_p1_forward_replay() {
    assert_issue_figures("p1");
}

#[test]
fn practice_p2_turn_in_place_with_glare() {
    assert_issue_figures("p2");
}

#[test]
fn practice_p3_circular() {
    assert_issue_figures("p3");
}

#[test]
fn practice_p4_sideways() {
    assert_issue_figures("p4");
}

#[test]
fn practice_p5_forward_slew_limited() {
    assert_issue_figures("p5");
}

#[test]
fn practice_p6_backward_replay_tail_first() {
    assert_issue_figures("p6");
}
