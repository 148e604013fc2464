//! The vision against ground truth from synthetic rendered frames (issue 2).

use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::process::{process, ProcessJob};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::render::{frames_from_simulation, read_truth_csv, render, Scene, TruthRow};
use eeltrack::vision::track::{Status, TrackParams, Travel};
use std::f64::consts::PI;
use std::path::Path;

pub struct Outcome {
    pub truth: Vec<TruthRow>,
    pub rows: Vec<eeltrack::vision::track::TrackRow>,
    pub postures: Vec<eeltrack::vision::posture_track::PostureRow>,
}

/// Render `kind` for `duration` s in the default scene (3.0 × 2.0 m pool, 640×480, 15 fps,
/// tilted camera, noise σ = 3, caustics) with glare and dropped frames, then track it.
pub fn scenario(
    dir: &Path,
    kind: GaitKind,
    start: [f64; 3],
    duration: f64,
    travel: Travel,
) -> Outcome {
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), body.n_joints()));
    let mut scene = Scene::default();
    let cfg = SimConfig {
        duration,
        rate: scene.fps,
        start: Start::Observed(start),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let frames = frames_from_simulation(&body, &sim);
    let n = frames.len();
    scene.glare_frames = (0..12).map(|i| 5 + i * n / 12).collect();
    scene.dropped_frames = (0..6).map(|i| 11 + i * n / 6).collect();
    let video = dir.join("run.avi");
    let truth = render(
        &scene,
        &body,
        &frames,
        &video,
        &dir.join("run.truth.csv"),
        &dir.join("run.calib.toml"),
    )
    .unwrap();
    let job = ProcessJob {
        input: video.clone(),
        calib: dir.join("run.calib.toml"),
        output: dir.join("run.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams {
            travel,
            ..Default::default()
        },
        fps: None,
        run: None,
    };
    let done = process(&job, &|_| {}).unwrap();
    Outcome {
        truth,
        rows: done.track.rows,
        postures: done.postures,
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Position and heading RMSE over the frames not reported missing, share ok/interpolated,
/// head–tail flips, and the worst error on a glare frame that was tracked.
pub fn score(o: &Outcome) -> (f64, f64, f64, usize, f64) {
    let (mut se, mut sh, mut n, mut good, mut flips, mut glare_worst) = (0.0, 0.0, 0, 0, 0, 0.0f64);
    for (r, t) in o.rows.iter().zip(&o.truth) {
        assert_eq!(r.frame, t.frame);
        if matches!(r.status, Status::Ok | Status::Interpolated) {
            good += 1;
        }
        let Some(p) = r.pose else { continue };
        let e = ((p[0] - t.x).powi(2) + (p[1] - t.y).powi(2)).sqrt();
        let h = wrap(p[2] - t.theta);
        if h.abs() > PI / 2.0 {
            flips += 1;
        }
        se += e * e;
        sh += h * h;
        n += 1;
        if t.glare == 1 && r.status == Status::Ok {
            glare_worst = glare_worst.max(e);
        }
    }
    (
        (se / n as f64).sqrt(),
        (sh / n as f64).sqrt(),
        good as f64 / o.rows.len() as f64,
        flips,
        glare_worst,
    )
}

/// Joint-angle RMSE per joint [rad] over the frames with a posture, and their share.
pub fn posture_score(o: &Outcome) -> (Vec<f64>, f64) {
    let n_joints = o.truth[0].phi.len();
    let mut sq = vec![0.0; n_joints];
    let mut n = 0;
    for (p, t) in o.postures.iter().zip(&o.truth) {
        assert_eq!(p.frame, t.frame);
        let Some(phi) = &p.phi else { continue };
        n += 1;
        for j in 0..n_joints {
            sq[j] += wrap(phi[j] - t.phi[j]).powi(2);
        }
    }
    (
        sq.iter().map(|s| (s / n.max(1) as f64).sqrt()).collect(),
        n as f64 / o.truth.len() as f64,
    )
}

fn check(o: &Outcome, what: &str) {
    let (joints, with_posture) = posture_score(o);
    eprintln!(
        "{what}: joint-angle RMSE {:?}°, posture on {:.1} % of frames",
        joints
            .iter()
            .map(|e| (e.to_degrees() * 100.0).round() / 100.0)
            .collect::<Vec<_>>(),
        with_posture * 100.0
    );
    assert!(with_posture >= 0.95, "{what}: posture on {with_posture}");
    for (j, e) in joints.iter().enumerate() {
        assert!(
            e.to_degrees() <= 3.0,
            "{what}: joint {} RMSE {}°",
            j + 1,
            e.to_degrees()
        );
    }
    let (pos, head, good, flips, glare) = score(o);
    eprintln!("{what}: position RMSE {:.3} mm, heading RMSE {:.3}°, {:.1} % good, {flips} flips, glare worst {:.2} mm", pos * 1e3, head.to_degrees(), good * 100.0, glare * 1e3);
    assert!(pos <= 2e-3, "{what}: position RMSE {pos} m");
    assert!(
        head.to_degrees() <= 0.5,
        "{what}: heading RMSE {}°",
        head.to_degrees()
    );
    assert!(
        good >= 0.95,
        "{what}: only {:.1} % ok or interpolated",
        good * 100.0
    );
    assert_eq!(flips, 0, "{what}: head–tail flips");
    // The silhouette's area and equivalent length (what `diagnose` compares a model's body
    // with): median relative errors over the ok rows, where the truth has them.
    let (mut da, mut dl) = (Vec::new(), Vec::new());
    for (r, t) in o.rows.iter().zip(&o.truth) {
        if let (Status::Ok, Some(a), Some(l), true) =
            (r.status, r.area, r.axis_length, t.axis_length > 0.0)
        {
            da.push((a / t.area - 1.0).abs());
            dl.push((l / t.axis_length - 1.0).abs());
        }
    }
    if !dl.is_empty() {
        da.sort_by(f64::total_cmp);
        dl.sort_by(f64::total_cmp);
        let (ma, ml) = (da[da.len() / 2], dl[dl.len() / 2]);
        eprintln!(
            "{what}: silhouette area off by {:.2} %, equivalent length by {:.3} % (medians)",
            100.0 * ma,
            100.0 * ml
        );
        assert!(ma <= 0.05, "{what}: area off by {ma}");
        assert!(ml <= 0.01, "{what}: equivalent length off by {ml}");
    }
    // A glare frame is rejected, or the robot (not the glare) is tracked, within 5 mm.
    assert!(glare <= 5e-3, "{what}: a glare frame tracked {glare} m off");
    let dropped: Vec<_> = o
        .truth
        .iter()
        .filter(|t| t.dropped == 1)
        .map(|t| t.frame)
        .collect();
    for f in dropped {
        assert_ne!(
            o.rows[f].status,
            Status::Ok,
            "dropped frame {f} reported ok"
        );
    }
}

#[test]
fn forward_swim_is_tracked_to_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let o = scenario(
        dir.path(),
        GaitKind::Forward,
        [0.6, 0.5, 0.3],
        20.0,
        Travel::HeadFirst,
    );
    assert_eq!(o.rows.len(), 301);
    check(&o, "forward");
}

#[test]
fn a_turning_swim_keeps_its_heading_continuous() {
    let dir = tempfile::tempdir().unwrap();
    let o = scenario(
        dir.path(),
        GaitKind::Circular,
        [1.3, 1.3, 0.0],
        20.0,
        Travel::HeadFirst,
    );
    check(&o, "circular");
    // θ is unwrapped: consecutive rows never jump by more than the turn rate allows.
    let th: Vec<f64> = o.rows.iter().filter_map(|r| r.pose.map(|p| p[2])).collect();
    assert!(th.windows(2).all(|w| (w[1] - w[0]).abs() < 0.5));
    assert!(
        (th.last().unwrap() - th[0]).abs() > PI,
        "the circular gait turned {}",
        th.last().unwrap() - th[0]
    );
}

#[test]
fn backward_swim_with_tail_first_travel_has_no_flips() {
    let dir = tempfile::tempdir().unwrap();
    let o = scenario(
        dir.path(),
        GaitKind::Backward,
        [2.2, 1.2, 0.2],
        20.0,
        Travel::TailFirst,
    );
    check(&o, "backward");
}

/// The shipped sample (scripts/make_sample.sh) tracks to its ground truth.
#[test]
fn shipped_sample_tracks_to_its_ground_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let job = ProcessJob {
        input: root.join("videos/pool_run.avi"),
        calib: root.join("calib/pool_run.calib.toml"),
        output: dir.path().join("pool_run.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams::default(),
        fps: None,
        run: None,
    };
    let done = process(&job, &|_| {}).unwrap();
    let truth = read_truth_csv(&root.join("fixtures/pool_run.truth.csv")).unwrap();
    // The truth has the joint angles and the silhouette's length: the per-joint and silhouette
    // checks below have something to check (they looped over nothing before the fixture had
    // those columns).
    assert_eq!(
        truth[0].phi.len(),
        4,
        "the sample's truth has its 4 joint angles"
    );
    assert!(truth.iter().all(|t| t.axis_length > 0.0));
    check(
        &Outcome {
            truth,
            rows: done.track.rows,
            postures: done.postures,
        },
        "shipped sample",
    );
}

/// The luma-only decoder (Motion-JPEG frames decoded to their gray plane alone) gives, frame
/// for frame, what the colour decode turned gray gives, within JPEG rounding, with the same
/// frame count and timestamps; a folder of images is read in colour as before.
///
/// OpenCV's own MJPG writer (our renders, the shipped sample) ends some frames' entropy data a
/// few bits early: FFmpeg and the JPEG decoders fill the last row of blocks differently there,
/// so that row (the frame's bottom 8 px) is left out of the largest difference.
#[test]
fn luma_decoding_matches_the_colour_decode_in_gray() {
    use eeltrack::vision::cv::{to_gray, FrameSource};
    use opencv::prelude::*;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut videos = vec![root.join("videos/pool_run.avi")];
    let practice = root.join("../shared/practice/p1/p1.avi");
    if practice.is_file() {
        videos.push(practice);
    } else if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!(
            "{} is missing (CI=true: the practice runs must be there)",
            practice.display()
        );
    } else {
        eprintln!(
            "skipped the practice video: {} is missing",
            practice.display()
        );
    }
    for video in videos {
        let (mut colour, info) = FrameSource::open(&video).unwrap();
        let (mut luma, linfo) = FrameSource::open_luma(&video).unwrap();
        assert!(matches!(luma, FrameSource::Luma { .. }), "an MJPG AVI");
        assert_eq!(
            (info.width, info.height, info.frame_count),
            (linfo.width, linfo.height, linfo.frame_count)
        );
        let above_last_block_row = (info.width * (info.height - 8)) as usize;
        let (mut n, mut worst_mean, mut worst_max) = (0usize, 0.0f64, 0u8);
        loop {
            let (c, l) = (colour.next_frame().unwrap(), luma.next_frame().unwrap());
            let (Some(c), Some(l)) = (c, l) else {
                assert!(
                    colour.next_frame().unwrap().is_none() && luma.next_frame().unwrap().is_none(),
                    "both end together"
                );
                break;
            };
            assert_eq!(l.image.channels(), 1);
            let (tc, tl) = (c.timestamp.unwrap(), l.timestamp.unwrap());
            assert!((tc - tl).abs() < 1e-9, "frame {n}: {tc} s against {tl} s");
            let g = to_gray(&c.image).unwrap();
            let (a, b) = (g.data_bytes().unwrap(), l.image.data_bytes().unwrap());
            assert_eq!(a.len(), b.len());
            let sum: u64 = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y) as u64).sum();
            worst_mean = worst_mean.max(sum as f64 / a.len() as f64);
            let max = a[..above_last_block_row]
                .iter()
                .zip(b)
                .map(|(x, y)| x.abs_diff(*y))
                .max()
                .unwrap();
            worst_max = worst_max.max(max);
            n += 1;
        }
        let what = video.display();
        assert_eq!(n, info.frame_count, "{what}");
        assert!(
            worst_mean < 1.5,
            "{what}: mean gray difference {worst_mean}"
        );
        assert!(
            worst_max <= 8,
            "{what}: largest gray difference {worst_max}"
        );
    }
    // A folder is not a Motion-JPEG stream: colour frames, as `open` gives.
    let dir = tempfile::tempdir().unwrap();
    let img = opencv::core::Mat::new_rows_cols_with_default(
        8,
        8,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::all(90.0),
    )
    .unwrap();
    opencv::imgcodecs::imwrite(
        dir.path().join("f0001.png").to_str().unwrap(),
        &img,
        &opencv::core::Vector::new(),
    )
    .unwrap();
    let (mut folder, _) = FrameSource::open_luma(dir.path()).unwrap();
    assert!(matches!(folder, FrameSource::Images { .. }));
    assert_eq!(folder.next_frame().unwrap().unwrap().image.channels(), 3);
}

/// A damaged frame in the middle of an MJPG AVI (its JPEG start marker overwritten) is one lost
/// frame, named with its reason; the frames before and after it are tracked as usual.
#[test]
fn a_damaged_frame_is_lost_not_the_end_of_the_video() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(root.join("videos/pool_run.avi")).unwrap();
    // The 100th JPEG image of the file: its SOI marker (FF D8 FF) made unreadable.
    let starts: Vec<usize> = bytes
        .windows(3)
        .enumerate()
        .filter(|(_, w)| *w == [0xff, 0xd8, 0xff])
        .map(|(i, _)| i)
        .collect();
    assert!(starts.len() > 200, "{} JPEG images", starts.len());
    let at = starts[100];
    bytes[at] = 0;
    bytes[at + 1] = 0;
    let video = dir.path().join("damaged.avi");
    std::fs::write(&video, &bytes).unwrap();
    let job = ProcessJob {
        input: video,
        calib: root.join("calib/pool_run.calib.toml"),
        output: dir.path().join("damaged.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams::default(),
        fps: None,
        run: None,
    };
    let done = process(&job, &|_| {}).unwrap();
    let rows = &done.track.rows;
    assert_eq!(rows.len(), 301, "every frame has a row");
    let bad: Vec<_> = rows
        .iter()
        .filter(|r| {
            r.reason
                .as_deref()
                .is_some_and(|w| w.contains("undecodable frame"))
        })
        .collect();
    assert_eq!(bad.len(), 1, "one damaged frame");
    assert_eq!(bad[0].frame, 100);
    let ok = rows.iter().filter(|r| r.status == Status::Ok).count();
    assert!(ok >= 280, "{ok} frames ok of 301");
}
