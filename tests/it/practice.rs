//! Tracking independent footage at default settings (issue 10): the six practice runs of
//! `../shared/practice/`, made by a simulator and a renderer nobody on this project wrote
//! (tiled floor, moving caustics, shadow, motion blur, glare, a semi-transparent body with
//! joint housings, MJPG), against their `pN.truth.csv`. Only the input paths are given:
//! every threshold is the default, the run description is found beside the video.

use eeltrack::jobs::process::{process, ProcessConfigFile, ProcessJob, ProcessRequest};
use eeltrack::vision::track::{Status, Travel};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

pub(crate) fn practice_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/practice")
}

/// Whether the practice runs are there. A clone on its own has no `../shared` beside it:
/// outside CI the test says so in one line and is skipped; with `CI=true` a missing folder
/// is a failure (CI must test against the independent data).
pub(crate) fn practice_available() -> bool {
    let dir = practice_dir();
    if dir.join("p1/p1.avi").is_file() {
        return true;
    }
    let msg = format!(
        "the practice runs are missing ({} has no p1/p1.avi): this test needs ../shared/practice",
        dir.display()
    );
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{msg} (CI=true: a failure)");
    }
    eprintln!("skipped: {msg}");
    false
}

#[derive(Debug)]
pub(crate) struct Figures {
    coverage: f64,
    pub(crate) position_rmse_m: f64,
    heading_rmse_rad: f64,
    flips: usize,
    /// Share of frames with joint angles (posture ok or interpolated).
    posture_coverage: f64,
    /// Joint-angle RMSE per joint, head to tail [rad], at the track's own times.
    joint_rmse_rad: Vec<f64>,
    /// Largest |t − the truth's t| over the frames [s].
    max_time_error_s: f64,
    /// The gaps the sidecar says it repaired, and those the truth has (first frame after,
    /// capture slots missed: where `nominal_frame − frame` grows).
    repaired: Vec<(usize, usize)>,
    true_gaps: Vec<(usize, usize)>,
    head_tail: Option<eeltrack::jobs::process::HeadTail>,
    body: Option<eeltrack::vision::link_lengths::BodyMeasurement>,
}

/// The job `eeltrack process pN.avi -o OUT/pN.track.csv` runs: every threshold the default,
/// the run description found beside the video (a replay: no direction of travel given).
fn practice_job(name: &str, out: &Path) -> ProcessJob {
    let dir = practice_dir().join(name);
    let video = dir.join(format!("{name}.avi"));
    let job = ProcessRequest {
        input: video,
        config: ProcessConfigFile::default(),
        travel_given: false,
        run: None,
        calib: Some(dir.join(format!("{name}.calib.toml"))),
        output: Some(out.join(format!("{name}.track.csv"))),
        overlay: None,
        fps: None,
    }
    .job()
    .unwrap();
    assert!(job.run.is_some(), "{name}: its run description is found");
    assert_eq!(
        job.track.travel,
        Travel::Unknown,
        "{name}: a replay gives no direction"
    );
    job
}

/// Track run `name` as `eeltrack process` does with no flag (the gait's direction of travel
/// from the run description, outputs into a temporary folder) and score it.
fn track_practice(name: &str) -> Figures {
    track_practice_with(name, None)
}

/// As [`track_practice`], with another calibration than the shipped `pN.calib.toml`.
pub(crate) fn track_practice_with(name: &str, calib: Option<&Path>) -> Figures {
    let out = tempfile::tempdir().unwrap();
    let mut job = practice_job(name, out.path());
    if let Some(c) = calib {
        job.calib = c.to_path_buf();
    }
    let done = process(&job, &|_| {}).unwrap();
    let dir = practice_dir().join(name);
    let truth = std::fs::read_to_string(dir.join(format!("{name}.truth.csv"))).unwrap();
    let mut rdr = csv::Reader::from_reader(truth.as_bytes());
    let (mut se, mut sh, mut n, mut good, mut rows, mut flips) = (0.0, 0.0, 0, 0, 0, 0);
    let (mut max_time_error_s, mut true_gaps, mut behind) = (0.0f64, Vec::new(), 0usize);
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let f = |i: usize| rec[i].parse::<f64>().unwrap();
        let frame = f(0) as usize;
        let slot = f(1) as usize;
        if slot - frame > behind {
            true_gaps.push((frame, slot - frame - behind));
            behind = slot - frame;
        }
        rows += 1;
        let Some(r) = done.track.rows.iter().find(|r| r.frame == frame) else {
            continue;
        };
        max_time_error_s = max_time_error_s.max((r.t - f(2)).abs());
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
    // Joint angles against the actual ones of the 100 Hz truth, at each frame's time as the
    // track gives it (a time base off by a lost slot shows here); its joints are numbered
    // from the tail: φ_j = −q_{5−j}.
    let hz = std::fs::read_to_string(dir.join(format!("{name}.truth_100hz.csv"))).unwrap();
    let mut rdr = csv::Reader::from_reader(hz.as_bytes());
    let q: Vec<[f64; 5]> = rdr
        .records()
        .map(|r| {
            let r = r.unwrap();
            let f = |i: usize| r[i].parse::<f64>().unwrap();
            [f(0), f(4), f(5), f(6), f(7)]
        })
        .collect();
    let actual = |t: f64, j: usize| {
        let k = q.partition_point(|r| r[0] <= t).clamp(1, q.len() - 1);
        let (a, b) = (&q[k - 1], &q[k]);
        let s = (t - a[0]) / (b[0] - a[0]);
        let tail = 4 - j; // q index 1..4 of φ_{j+1}: −q_{4−j}
        -(a[tail] + s * (b[tail] - a[tail]))
    };
    let mut sq = [0.0; 4];
    let mut with_angles = 0;
    for r in &done.postures {
        let Some(phi) = &r.phi else { continue };
        with_angles += 1;
        let t = r.t;
        for j in 0..4 {
            sq[j] += (phi[j] - actual(t, j)).powi(2);
        }
    }
    let fig = Figures {
        coverage: good as f64 / rows as f64,
        position_rmse_m: (se / n as f64).sqrt(),
        heading_rmse_rad: (sh / (n - flips).max(1) as f64).sqrt(),
        flips,
        posture_coverage: with_angles as f64 / rows as f64,
        joint_rmse_rad: sq
            .iter()
            .map(|s| (s / with_angles.max(1) as f64).sqrt())
            .collect(),
        max_time_error_s,
        repaired: done
            .sidecar
            .repaired_gaps
            .iter()
            .map(|g| (g.frame, g.slots_missed))
            .collect(),
        true_gaps,
        head_tail: done.sidecar.head_tail.clone(),
        body: done.sidecar.body.clone(),
    };
    eprintln!("{name}: {fig:?}");
    fig
}

/// The issues' figures: ≥ 98 % of frames ok or interpolated, position RMSE ≤ 2 mm, heading
/// RMSE ≤ 0.5°, no head–tail flip, over all tracked frames (glare frames included) (issue
/// 10); joint angles on ≥ 95 % of frames (issue 15); every frame's `t` within 1 ms of the
/// truth's, the lost capture slots repaired where the truth has them and nowhere else, and
/// the joint angles at the track's own times within 1.5° RMS per joint (issue 26).
fn assert_issue_figures(name: &str) -> Figures {
    let f = track_practice(name);
    assert!(f.coverage >= 0.98, "{name}: {f:?}");
    assert!(f.posture_coverage >= 0.95, "{name}: {f:?}");
    assert_eq!(f.repaired, f.true_gaps, "{name}: {f:?}");
    assert!(f.max_time_error_s <= 1e-3, "{name}: {f:?}");
    for (j, e) in f.joint_rmse_rad.iter().enumerate() {
        assert!(*e <= 1.5f64.to_radians(), "{name}: joint {}: {f:?}", j + 1);
    }
    assert_eq!(f.flips, 0, "{name}: {f:?}");
    assert!(f.heading_rmse_rad <= 0.5f64.to_radians(), "{name}: {f:?}");
    assert!(f.position_rmse_m <= 0.002, "{name}: {f:?}");
    // Issue 27: the body measured from the video is the model file's within 5 % per link
    // (none of the practice robots differs from its model), and the model file's lengths lie
    // inside the measured intervals, so the posture keeps them.
    let body = f.body.as_ref().expect("a measured body");
    for (k, (l, m)) in body
        .link_lengths_m
        .iter()
        .zip(&body.model_link_lengths_m)
        .enumerate()
    {
        assert!(
            (l - m).abs() <= 0.05 * m,
            "{name}: link {}: {body:?}",
            k + 1
        );
    }
    assert!(
        body.differing_links().is_empty() && !body.posture_refit,
        "{name}: {body:?}"
    );
    f
}

#[test]
fn practice_p1_forward_replay() {
    if !practice_available() {
        return;
    }
    let f = assert_issue_figures("p1");
    assert!(
        !f.true_gaps.is_empty(),
        "p1 has a lost slot (practice README)"
    );
}

/// The turn in place's head is told by the commanded phase, with the lag it found.
#[test]
fn practice_p2_turn_in_place_with_glare() {
    if !practice_available() {
        return;
    }
    let f = assert_issue_figures("p2");
    let ht = f.head_tail.expect("a head/tail choice");
    assert_eq!(ht.method, "commanded phase", "{ht:?}");
    assert!(!ht.ambiguous, "{ht:?}");
    assert!(ht.lag_s.is_some_and(|l| l.abs() <= 0.25), "{ht:?}");
}

#[test]
fn practice_p3_circular() {
    if !practice_available() {
        return;
    }
    assert_issue_figures("p3");
}

#[test]
fn practice_p4_sideways() {
    if !practice_available() {
        return;
    }
    assert_issue_figures("p4");
}

#[test]
fn practice_p5_forward_slew_limited() {
    if !practice_available() {
        return;
    }
    let f = assert_issue_figures("p5");
    assert!(
        !f.true_gaps.is_empty(),
        "p5 has a lost slot (practice README)"
    );
}

#[test]
fn practice_p6_backward_replay_tail_first() {
    if !practice_available() {
        return;
    }
    assert_issue_figures("p6");
}

/// The practice runs `names` tracked at default settings into `out`, loaded for the diagnosis
/// with their run descriptions.
fn practice_runs(names: &[&str], out: &Path) -> Vec<eeltrack::estimate::run::Run> {
    names
        .iter()
        .map(|name| {
            let job = practice_job(name, out);
            process(&job, &|_| {}).unwrap();
            eeltrack::estimate::run::Run::load_with(&job.output, job.run.as_ref().unwrap()).unwrap()
        })
        .collect()
}

/// Diagnose practice runs as `eeltrack diagnose` does by default (μ_w fitted, 3 steps) and
/// print what it found.
fn practice_diagnosis(names: &[&str]) -> eeltrack::estimate::diagnose::Diagnosis {
    let out = tempfile::tempdir().unwrap();
    let runs = practice_runs(names, out.path());
    let d = eeltrack::estimate::diagnose::diagnose(
        &runs,
        &[eeltrack::estimate::model::Param::parse("mu_w").unwrap()],
        3,
    )
    .unwrap();
    eprintln!("{names:?}: selected {:?}", d.selected);
    for v in &d.verdict {
        eprintln!("  {v}");
    }
    d
}

/// A candidate whose estimates sit at a bound is never decisive, on any practice pair.
fn assert_no_bound_is_decisive(d: &eeltrack::estimate::diagnose::Diagnosis) {
    for s in &d.steps {
        for c in &s.candidates {
            assert!(
                !c.decisive || c.at_bound.is_empty(),
                "{} decisive with {:?}",
                c.effect,
                c.at_bound
            );
        }
    }
}

/// Issue 11: the plain runs (no hidden effect) name none of the effects hidden in the other
/// practice runs, nor an asymmetric body (none has one).
#[test]
fn practice_plain_runs_name_no_hidden_effect() {
    if !practice_available() {
        return;
    }
    let d = practice_diagnosis(&["p1", "p2"]);
    for wrong in ["current", "asymmetric", "servo_limit"] {
        assert!(
            !d.selected.iter().any(|s| s == wrong),
            "p1+p2: {wrong} selected: {:#?}",
            d.verdict
        );
    }
    assert_no_bound_is_decisive(&d);
}

/// Issue 11, the runs with a hidden current: no confident wrong effect (the first version
/// declared an asymmetric body with its factors at their bounds), and issue 27's stages: the
/// body measured as the model file's, the joints nothing the library lacks.
#[test]
fn practice_current_runs_name_no_wrong_body() {
    if !practice_available() {
        return;
    }
    let d = practice_diagnosis(&["p3", "p4"]);
    for wrong in ["asymmetric", "servo_limit"] {
        assert!(
            !d.selected.iter().any(|s| s == wrong),
            "p3+p4: {wrong} selected: {:#?}",
            d.verdict
        );
    }
    assert_no_bound_is_decisive(&d);
    // The asymmetric body's refit, if any, is flagged as absorbing misfit.
    for c in d.steps.iter().flat_map(|s| &s.candidates) {
        if c.effect == "asymmetric"
            && c.method == eeltrack::estimate::diagnose::CandidateMethod::Fit
        {
            assert!(!c.decisive, "{c:#?}");
        }
    }
    // The stages first: the body as the model file says, the servos' lag small (the
    // engine's position servos), so nothing of either is searched on the path.
    let body = d.body_stage().expect("a body stage");
    assert!(!body.adopted && body.differing_links.is_empty(), "{body:?}");
    let j = d.joint_stage().expect("a joints stage").clone();
    assert!(j.not_in_library.is_empty(), "{j:?}");
    // What the final model leaves is said with its numbers: the ladder's last rung, against
    // the floor, as "not explained" or as a small remainder.
    let last = d.ladder.last().unwrap().position_rmse_m;
    assert!(last < d.baseline.total_rmse(), "{:?}", d.ladder);
    let said = eeltrack::estimate::metrics::human_length(last);
    assert!(
        d.verdict
            .iter()
            .any(|v| (v.starts_with("not explained by the library")
                || v.starts_with("a small remainder"))
                && v.contains(&said)),
        "{said}: {:#?}",
        d.verdict
    );
}

/// Issue 11's acceptance test for the hidden current: `current` selected, V within 25 % of the
/// README's (−0.00940, −0.00342) m/s, no asymmetric body. With the nominal drag-only model a
/// current alone is biased (V ≈ (−0.017, −0.006) m/s: it also makes up for the water's drag
/// law) and improves only one of the two held-out runs; the pair search finds it together
/// with the ellipsoid fluid model's drag and lift, which the runs' engine has.
#[test]
fn practice_current_runs_find_the_current() {
    if !practice_available() {
        return;
    }
    let d = practice_diagnosis(&["p3", "p4"]);
    assert!(
        d.selected.iter().any(|s| s == "current"),
        "{:#?}",
        d.verdict
    );
    assert!(
        !d.selected.iter().any(|s| s == "asymmetric"),
        "{:#?}",
        d.verdict
    );
    // The final model's current (fitted together with every effect adopted after it).
    let p = d.physics_stage().expect("a physics stage").params.clone();
    let v = |k: &str| p[k].value;
    let (vx, vy) = (v("current.V_x"), v("current.V_y"));
    let err = ((vx + 0.00940).powi(2) + (vy + 0.00342).powi(2)).sqrt();
    assert!(err <= 0.25 * 0.01000, "V = ({vx}, {vy}) m/s");
    // Issue 28: the final model's 95 % intervals hold the truth (the white-noise figure gave
    // V_x ± 0.0006 around −0.0076, three half-widths from −0.0094). With two runs that still
    // disagree on how to share the drag, the between-runs interval has one degree of
    // freedom and is wide (a few cm/s, measured 2026-12-18): honest, not informative — the
    // width is asserted where its truth is known (`coverage.rs`), not here.
    for (k, truth) in [("current.V_x", -0.00940), ("current.V_y", -0.00342)] {
        let [lo, hi] = p[k].ci95.expect("an interval");
        assert!(
            lo <= truth && truth <= hi,
            "{k}: [{lo}, {hi}] misses {truth}"
        );
    }
}

/// Issues 11, 15 and 27's acceptance test for the slew limit: found in the joints stage (on
/// the joint angles alone, no fluid model) as `servo_limit` with its rate within 25 % of 60 °/s
/// = 1.047 rad/s and its 95 % interval covering it (issue 28); neither a current nor an
/// asymmetric body on the path. From the path alone a tangential drag explained the slower
/// swimming (98 % of the residual); the first staged-free search named a servo lag first.
#[test]
fn practice_slew_limited_runs_find_the_servo_limit() {
    if !practice_available() {
        return;
    }
    let d = practice_diagnosis(&["p5", "p6"]);
    for wrong in ["current", "asymmetric", "servo_lag"] {
        assert!(
            !d.selected.iter().any(|s| s == wrong),
            "{wrong}: {:#?}",
            d.verdict
        );
    }
    let j = d.joint_stage().expect("a joints stage").clone();
    let a = j
        .adopted
        .as_ref()
        .unwrap_or_else(|| panic!("no servo model adopted: {:#?}", d.verdict));
    assert!(a.model.starts_with("servo_limit"), "{a:?}");
    let rate = &a.params["servo_limit.rate"];
    assert!((rate.value - 1.047).abs() <= 0.25 * 1.047, "{rate:?}");
    let [lo, hi] = rate.ci95.expect("an interval");
    assert!(lo <= 1.047 && 1.047 <= hi, "{rate:?}");
    assert_eq!(a.limit_reached, Some(true));
}

/// The same track twice counts once; two copies of one track are not two runs; `--max-steps 0`
/// is refused rather than reported as "no evidence".
#[test]
fn duplicate_runs_count_once_and_zero_steps_is_refused() {
    if !practice_available() {
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let mut runs = practice_runs(&["p1", "p2"], out.path());
    let mu = [eeltrack::estimate::model::Param::parse("mu_w").unwrap()];
    let e = eeltrack::estimate::diagnose::diagnose(&runs, &mu, 0).unwrap_err();
    assert!(e.to_string().contains("--max-steps 0"), "{e}");
    let mut copy = runs[0].clone();
    copy.name = "p1_copy".into();
    let two = [runs[0].clone(), copy.clone()];
    let e = eeltrack::estimate::diagnose::diagnose(&two, &mu, 1).unwrap_err();
    assert!(e.to_string().contains("same track"), "{e}");
    runs.push(copy);
    let d = eeltrack::estimate::diagnose::diagnose(&runs, &mu, 1).unwrap();
    assert!(
        d.verdict
            .iter()
            .any(|v| v.contains("`p1_copy` has the same track as `p1`")),
        "{:#?}",
        d.verdict
    );
    assert_eq!(d.baseline.run_rmse_m.len(), 2, "the copy is not fitted");
}
