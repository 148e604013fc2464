//! The tracker on our own renders with each condition of real pool footage switched on alone,
//! then all together (issue 10): tiles with grout, sharp moving caustics, the robot's shadow,
//! motion blur, joint housings, a semi-transparent body, click noise on the calibration,
//! re-encoded repeats for dropped frames. Ground truth is the renderer's exact silhouette
//! (with housings: the union's moments). These renders come from this project: they check
//! that each condition is handled, the practice tests (`practice.rs`) check the truth.

use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::render::{frames_from_simulation, render, Realism, Scene};
use eeltrack::vision::track::{Status, TrackParams, Travel};
use std::f64::consts::PI;

#[derive(Debug)]
struct Figures {
    coverage: f64,
    position_rmse_m: f64,
    heading_rmse_rad: f64,
    flips: usize,
    dropped_found: usize,
    /// Worst joint's angle RMSE [rad] and the share of frames with a posture.
    joint_rmse_rad: f64,
    posture_coverage: f64,
}

fn render_and_track(realism: Realism, seed: u64) -> Figures {
    let dir = tempfile::tempdir().unwrap();
    let body = Body::reel2();
    let kind = GaitKind::Circular;
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), body.n_joints()));
    let mut scene = Scene {
        realism,
        seed,
        quality: 70,
        ..Scene::default()
    };
    let cfg = SimConfig {
        duration: 8.0,
        rate: scene.fps,
        start: Start::Observed([1.2, 0.8, 0.4]),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let frames = frames_from_simulation(&body, &sim);
    let n = frames.len();
    scene.glare_frames = vec![n / 4, 3 * n / 4];
    scene.dropped_frames = vec![n / 3, 2 * n / 3];
    let video = dir.path().join("r.avi");
    let calib = dir.path().join("r.calib.toml");
    let truth = render(
        &scene,
        &body,
        &frames,
        &video,
        &dir.path().join("r.truth.csv"),
        &calib,
    )
    .unwrap();
    let job = ProcessJob {
        input: video,
        calib,
        output: dir.path().join("r.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams {
            travel: Travel::HeadFirst,
            ..Default::default()
        },
        fps: None,
        run: None,
    };
    let done = process(&job, &|_| {}).unwrap();
    let (mut se, mut sh, mut k, mut good, mut flips) = (0.0, 0.0, 0, 0, 0);
    for (r, t) in done.track.rows.iter().zip(&truth) {
        assert_eq!(r.frame, t.frame);
        if !matches!(r.status, Status::Ok | Status::Interpolated) {
            continue;
        }
        good += 1;
        let p = r.pose.unwrap();
        se += (p[0] - t.x).powi(2) + (p[1] - t.y).powi(2);
        let dh = (p[2] - t.theta + PI).rem_euclid(2.0 * PI) - PI;
        if dh.abs() > PI / 2.0 {
            flips += 1;
        } else {
            sh += dh * dh;
        }
        k += 1;
    }
    let (mut sq, mut with) = (vec![0.0; body.n_joints()], 0);
    for (p, t) in done.postures.iter().zip(&truth) {
        let Some(phi) = &p.phi else { continue };
        with += 1;
        for j in 0..sq.len() {
            sq[j] += eeltrack::vision::posture::wrap(phi[j] - t.phi[j]).powi(2);
        }
    }
    let dropped_truth: Vec<usize> = truth
        .iter()
        .filter(|t| t.dropped == 1)
        .map(|t| t.frame)
        .collect();
    let f = Figures {
        coverage: good as f64 / truth.len() as f64,
        position_rmse_m: (se / k as f64).sqrt(),
        heading_rmse_rad: (sh / (k - flips).max(1) as f64).sqrt(),
        flips,
        dropped_found: done
            .detections
            .dropped
            .iter()
            .filter(|d| dropped_truth.contains(&d.0))
            .count(),
        joint_rmse_rad: sq
            .iter()
            .map(|s| (s / with.max(1) as f64).sqrt())
            .fold(0.0, f64::max),
        posture_coverage: with as f64 / truth.len() as f64,
    };
    eprintln!("{realism:?}: {f:?}");
    f
}

/// The figures (≥ 98 % ok or interpolated, ≤ 2 mm, ≤ 0.5°, no flip) and every
/// dropped frame found; joint angles on ≥ 95 % of frames within 3° RMSE per joint (issue 15).
fn assert_holds(realism: Realism, seed: u64) {
    let f = render_and_track(realism, seed);
    assert!(f.posture_coverage >= 0.95, "{f:?}");
    assert!(f.joint_rmse_rad <= 3f64.to_radians(), "{f:?}");
    assert!(f.coverage >= 0.98, "{f:?}");
    assert_eq!(f.flips, 0, "{f:?}");
    assert!(f.heading_rmse_rad <= 0.5f64.to_radians(), "{f:?}");
    assert!(f.position_rmse_m <= 0.002, "{f:?}");
    assert_eq!(f.dropped_found, 2, "{f:?}");
}

fn only(f: impl Fn(&mut Realism, &Realism)) -> Realism {
    let mut r = Realism::default();
    f(&mut r, &Realism::pool());
    r
}

#[test]
fn tiles_with_grout() {
    assert_holds(
        only(|r, p| {
            r.tile_m = p.tile_m;
            r.grout_m = p.grout_m;
            r.grout_darkness = p.grout_darkness;
        }),
        11,
    );
}

#[test]
fn sharp_moving_caustics() {
    assert_holds(only(|r, p| r.caustic_lines = p.caustic_lines), 12);
}

#[test]
fn the_robots_shadow() {
    assert_holds(
        only(|r, p| {
            r.shadow_offset_m = p.shadow_offset_m;
            r.shadow_opacity = p.shadow_opacity;
        }),
        13,
    );
}

#[test]
fn motion_blur() {
    assert_holds(only(|r, p| r.exposure_s = p.exposure_s), 14);
}

#[test]
fn joint_housings() {
    assert_holds(only(|r, p| r.housing_radius_m = p.housing_radius_m), 15);
}

#[test]
fn semi_transparent_body() {
    assert_holds(only(|r, p| r.body_opacity = p.body_opacity), 16);
}

#[test]
fn click_noise_on_the_calibration() {
    assert_holds(only(|r, p| r.click_noise_px = p.click_noise_px), 17);
}

#[test]
fn reencoded_repeats_for_drops() {
    assert_holds(only(|r, p| r.reencode_drops = p.reencode_drops), 18);
}

#[test]
fn every_condition_together() {
    assert_holds(Realism::pool(), 19);
}
