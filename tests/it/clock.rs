//! The video's clock and the robot's head (issue 26), on renders with a known truth: capture
//! slots removed from the video (the container does not record them, so every later frame is
//! early), found and repaired; the head of a two-wave gait told from the commanded phase.
//! Each run is processed as `eeltrack process` does with no flag: the run description beside
//! the video, its gait's direction of travel, every threshold the default.

use eeltrack::dynamics::effects::EffectSet;
use eeltrack::dynamics::gait::{Gait, GaitKind, Wave};
use eeltrack::dynamics::{simulate, Body, SimConfig, Start};
use eeltrack::jobs::process::{process, ProcessJob, Processed};
use eeltrack::vision::cv::EdgeParams;
use eeltrack::vision::render::{frames_from_simulation, render, Realism, Scene, TruthRow};
use eeltrack::vision::track::{Status, TrackParams};
use std::f64::consts::PI;
use std::path::Path;

struct Rendered {
    truth: Vec<TruthRow>,
    done: Processed,
}

/// Render `kind` from `start` for `duration` s with the capture slots `lost` missing from the
/// file (and a glare and a repeated frame elsewhere), write its run description (with
/// `[sync] max_offset_s` when given), and process it.
fn render_run(
    dir: &Path,
    name: &str,
    kind: GaitKind,
    start: [f64; 3],
    duration: f64,
    lost: &[usize],
    max_offset_s: Option<f64>,
) -> Rendered {
    render_run_in(
        dir,
        name,
        kind,
        start,
        duration,
        lost,
        max_offset_s,
        Realism::default(),
    )
}

/// As [`render_run`], with the footage's realism (`Realism::pool()`: tiles, caustics, shadow,
/// blur, housings, a semi-transparent body, re-encoded repeats).
#[allow(clippy::too_many_arguments)]
fn render_run_in(
    dir: &Path,
    name: &str,
    kind: GaitKind,
    start: [f64; 3],
    duration: f64,
    lost: &[usize],
    max_offset_s: Option<f64>,
    realism: Realism,
) -> Rendered {
    let body = Body::reel2();
    let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), body.n_joints()));
    let n = (duration * 15.0) as usize;
    let free = |mut k: usize| {
        while lost.iter().any(|&l| l.abs_diff(k) < 3) {
            k += 1;
        }
        k
    };
    let scene = Scene {
        lost_slots: lost.to_vec(),
        glare_frames: vec![free(n / 3)],
        dropped_frames: vec![free(2 * n / 3)],
        seed: name.len() as u64 + 17 * lost.len() as u64,
        realism,
        ..Scene::default()
    };
    let cfg = SimConfig {
        duration,
        rate: scene.fps,
        start: Start::Observed(start),
        ..Default::default()
    };
    let sim = simulate(&body, &EffectSet::baseline(&body), &gait, &cfg).unwrap();
    let video = dir.join(format!("{name}.avi"));
    let truth = render(
        &scene,
        &body,
        &frames_from_simulation(&body, &sim),
        &video,
        &dir.join(format!("{name}.truth.csv")),
        &dir.join(format!("{name}.calib.toml")),
    )
    .unwrap();
    let run = dir.join(format!("{name}.run.toml"));
    let mut text = format!(
        "[gait]\nname = \"{}\"\nduration = {duration}\n",
        kind.name()
    );
    if let Some(b) = max_offset_s {
        text.push_str(&format!("[sync]\nmax_offset_s = {b}\n"));
    }
    std::fs::write(&run, text).unwrap();
    let job = ProcessJob {
        input: video,
        calib: dir.join(format!("{name}.calib.toml")),
        output: dir.join(format!("{name}.track.csv")),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams {
            travel: eeltrack::estimate::run::expected_travel(kind.name()),
            ..TrackParams::default()
        },
        fps: None,
        run: Some(eeltrack::estimate::run::RunSpec::load(&run, None).unwrap()),
    };
    let done = process(&job, &|_| {}).unwrap();
    Rendered { truth, done }
}

/// The gaps `lost` slots make, as the file numbers them: (first frame after, slots missed).
fn expected_gaps(lost: &[usize]) -> Vec<(usize, usize)> {
    let mut lost = lost.to_vec();
    lost.sort();
    let mut out: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < lost.len() {
        let mut e = k;
        while e + 1 < lost.len() && lost[e + 1] == lost[e] + 1 {
            e += 1;
        }
        let next_slot = lost[e] + 1;
        out.push((next_slot - (e + 1), e - k + 1));
        k = e + 1;
    }
    out
}

/// Largest |t − truth t| over the frames \[s\] and the head–tail flips against the truth.
fn clock_and_flips(r: &Rendered) -> (f64, usize) {
    let (mut worst, mut flips) = (0.0f64, 0);
    assert_eq!(r.done.track.rows.len(), r.truth.len());
    for (row, t) in r.done.track.rows.iter().zip(&r.truth) {
        assert_eq!(row.frame, t.frame);
        worst = worst.max((row.t - t.t).abs());
        if let (Status::Ok | Status::Interpolated, Some(p)) = (row.status, row.pose) {
            let d = (p[2] - t.theta + PI).rem_euclid(2.0 * PI) - PI;
            if d.abs() > PI / 2.0 {
                flips += 1;
            }
        }
    }
    (worst, flips)
}

fn repaired(r: &Rendered) -> Vec<(usize, usize)> {
    r.done
        .sidecar
        .repaired_gaps
        .iter()
        .map(|g| (g.frame, g.slots_missed))
        .collect()
}

/// The gaps `lost` makes repaired where they are with their counts and nowhere else, every
/// frame's time within 1 ms of the truth, no head–tail flip.
fn assert_clock_repaired(r: &Rendered, lost: &[usize]) {
    let (worst, flips) = clock_and_flips(r);
    eprintln!("{lost:?}: {:?}", r.done.sidecar.repaired_gaps);
    assert_eq!(repaired(r), expected_gaps(lost));
    assert!(worst < 1e-3, "worst time error {worst} s");
    assert_eq!(flips, 0);
}

/// One, two and three slots in a row, near the start and near the end of a forward swim:
/// every gap found where it is with its count, every frame's time within 1 ms of the truth.
#[test]
fn lost_slots_in_a_forward_swim_are_repaired() {
    let dir = tempfile::tempdir().unwrap();
    let lost = [3, 60, 61, 120, 121, 122, 236];
    let r = render_run(
        dir.path(),
        "fwd",
        GaitKind::Forward,
        [0.8, 0.9, 0.2],
        16.0,
        &lost,
        None,
    );
    assert_clock_repaired(&r, &lost);
    // Each repair says why: the motion's χ² falls; the phase, where a second of joint angles
    // lies on either side (not beside the first and last gaps), agrees.
    let mut with_phase = 0;
    for g in &r.done.sidecar.repaired_gaps {
        assert_ne!(
            g.evidence.method, "commanded phase",
            "every frame here is tracked"
        );
        assert!(
            g.evidence.chi2_repaired < 0.5 * g.evidence.chi2_recorded,
            "{g:?}"
        );
        if let Some(ps) = g.evidence.phase_slots {
            assert!((ps - g.slots_missed as f64).abs() < 0.25, "{g:?}");
            with_phase += 1;
        }
    }
    assert!(with_phase >= 2, "{:?}", r.done.sidecar.repaired_gaps);
}

/// During a turn in place the centroid hardly moves: the heading and the joint angles carry
/// the evidence. Slots drawn at random (a fixed seed), and the head told from the phase.
#[test]
fn lost_slots_in_a_turn_in_place_are_repaired() {
    let dir = tempfile::tempdir().unwrap();
    let mut state = 0x2545F4914F6CDD1Du64;
    let mut next = |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let a = 10 + next(60);
    let b = a + 20 + next(60);
    let lost = [a, b, b + 1];
    let r = render_run(
        dir.path(),
        "tip",
        GaitKind::TurnInPlace,
        [1.4, 1.0, 2.0],
        12.0,
        &lost,
        None,
    );
    assert_clock_repaired(&r, &lost);
}

/// The footage's realism (blur, caustics, a semi-transparent body) during a turn in place:
/// some frames around a lost slot are not tracked, and across them no coordinate moves
/// steadily enough for the motion to tell; the joints' lag behind the commands does. Every
/// gap found; every tracked frame's time within 1 ms (an untracked frame between the last
/// tracked one and the lost slot cannot be told from one after it).
#[test]
fn lost_slots_in_realistic_footage_are_repaired() {
    let dir = tempfile::tempdir().unwrap();
    let lost = [41, 101, 161];
    let r = render_run_in(
        dir.path(),
        "real",
        GaitKind::TurnInPlace,
        [1.5, 1.0, 0.7],
        12.0,
        &lost,
        None,
        Realism::pool(),
    );
    eprintln!("{:?}", r.done.sidecar.repaired_gaps);
    let found = repaired(&r);
    assert_eq!(found.len(), expected_gaps(&lost).len(), "{found:?}");
    for ((f, m), (ef, em)) in found.iter().zip(expected_gaps(&lost)) {
        assert_eq!(*m, em);
        // Where the slot was lost among untracked frames, the repair starts at the first
        // tracked frame after them.
        let untracked_between = (ef..*f).all(|k| r.done.track.rows[k].status != Status::Ok);
        assert!(*f == ef || (*f > ef && untracked_between), "{found:?}");
    }
    for (row, t) in r.done.track.rows.iter().zip(&r.truth) {
        if row.status == Status::Ok {
            assert!(
                (row.t - t.t).abs() < 1e-3,
                "frame {}: {} vs {}",
                row.frame,
                row.t,
                t.t
            );
        }
    }
    let (_, flips) = clock_and_flips(&r);
    assert_eq!(flips, 0);
}

/// Runs of every gait without a lost slot (but with a glare frame and a repeated frame): no
/// repair, no time moved.
#[test]
fn no_false_repairs_without_lost_slots() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, start) in [
        (GaitKind::Forward, [0.7, 0.8, 0.3]),
        (GaitKind::Backward, [2.2, 1.0, 0.1]),
        (GaitKind::Circular, [1.2, 0.9, -0.5]),
        (GaitKind::TurnInPlace, [1.5, 1.0, 1.0]),
        (GaitKind::Sideways, [1.5, 0.6, 0.2]),
    ] {
        let r = render_run(dir.path(), kind.name(), kind, start, 12.0, &[], None);
        let (worst, _) = clock_and_flips(&r);
        assert!(
            repaired(&r).is_empty(),
            "{}: {:?}",
            kind.name(),
            r.done.sidecar.repaired_gaps
        );
        assert!(worst < 1e-9, "{}: {worst}", kind.name());
    }
}

/// Turn in place and sideways, each from a start and from the same start turned by π (so
/// that the continuity tracker starts head-for-tail in one of them): the commanded phase
/// decides, never ambiguous, no flip, the lag found within a frame of the truth's (the
/// rendered joints follow their commands exactly).
#[test]
fn the_head_of_a_two_wave_gait_is_told_by_the_phase() {
    let dir = tempfile::tempdir().unwrap();
    let mut turned = 0;
    for (kind, start) in [
        (GaitKind::TurnInPlace, [1.5, 1.0, 0.4]),
        (GaitKind::TurnInPlace, [1.5, 1.0, 0.4 + PI]),
        (GaitKind::Sideways, [1.5, 0.7, 1.2]),
        (GaitKind::Sideways, [1.5, 0.7, 1.2 + PI]),
    ] {
        let r = render_run(dir.path(), "ht", kind, start, 10.0, &[], None);
        let ht = r
            .done
            .sidecar
            .head_tail
            .clone()
            .expect("a head/tail choice");
        let (_, flips) = clock_and_flips(&r);
        eprintln!("{} {start:?}: {ht:?}", kind.name());
        assert_eq!(ht.method, "commanded phase", "{ht:?}");
        assert!(!ht.ambiguous, "{ht:?}");
        assert_eq!(flips, 0, "{ht:?}");
        let lag = ht.lag_s.expect("the lag found");
        assert!(lag.abs() <= 1.0 / 15.0, "{ht:?}");
        turned += ht.flipped as usize;
    }
    // The choice was exercised both ways.
    assert!(turned >= 1, "no run needed turning: the test shows nothing");
}

/// Where the clock cannot decide (the run description allows an offset past half the
/// gait's period, where the turn-in-place wave read from the tail fits as well), the choice
/// is said to be ambiguous.
#[test]
fn a_tie_of_the_two_readings_stays_ambiguous() {
    let dir = tempfile::tempdir().unwrap();
    let r = render_run(
        dir.path(),
        "tie",
        GaitKind::TurnInPlace,
        [1.5, 1.0, 0.4],
        10.0,
        &[],
        Some(1.5),
    );
    let ht = r
        .done
        .sidecar
        .head_tail
        .clone()
        .expect("a head/tail choice");
    eprintln!("{ht:?}");
    assert_eq!(ht.method, "commanded phase");
    assert!(ht.ambiguous, "{ht:?}");
    assert!(!ht.flipped);
    assert!(ht.warning(Path::new("tie.avi")).is_some());
}

/// The shipped experiment's joints follow their commands exactly (rendered so), in a water
/// current the baseline model lacks, which pulls the path fit's time offset away (by about
/// −0.1 s): the joints' lag is measured on the video's clock, so it is within a frame of 0,
/// not the −75 … −95 ms it was against the commands shifted by that offset.
#[test]
fn joint_lags_are_measured_on_the_video_clock() {
    let dir = tempfile::tempdir().unwrap();
    let exp = Path::new(env!("CARGO_MANIFEST_DIR")).join("videos/experiment");
    let job = ProcessJob {
        input: exp.join("forward.mp4"),
        calib: exp.join("forward.calib.toml"),
        output: dir.path().join("forward.track.csv"),
        overlay: None,
        edges: EdgeParams::default(),
        track: TrackParams::default(),
        fps: None,
        run: Some(
            eeltrack::estimate::run::RunSpec::load(&exp.join("forward.run.toml"), None).unwrap(),
        ),
    };
    process(&job, &|_| {}).unwrap();
    let run =
        eeltrack::estimate::run::Run::load_with(&job.output, job.run.as_ref().unwrap()).unwrap();
    let out = eeltrack::jobs::compare::compare(&run, &dir.path().join("r.csv"), None).unwrap();
    let m = &out.comparison.metrics;
    assert!(
        m.time_offset_s.abs() > 0.03,
        "the path fit's offset moved: {}",
        m.time_offset_s
    );
    let joints = m.joints.as_ref().expect("joint figures");
    for j in joints {
        assert!(
            j.lag_ms.abs() <= 1e3 / 15.0,
            "joint {}: {} ms",
            j.joint,
            j.lag_ms
        );
    }
}
