//! `diagnose` on data with a hidden effect (issue 5): truth model with the effect → rendered
//! video → process → diagnose with the baseline that lacks it.

use super::compare::{make_run_from, make_run_with};
use eeltrack::dynamics::gait::GaitKind;
use eeltrack::dynamics::Body;
use eeltrack::estimate::diagnose::diagnose;
use eeltrack::estimate::model::Param;
use eeltrack::estimate::run::Run;
use std::path::Path;

pub fn dataset(dir: &Path, hidden: &[&str], secs: f64) -> Vec<Run> {
    let body = Body::reel2();
    let specs = [
        ("f", GaitKind::Forward, [0.7, 0.7, 0.2]),
        ("c", GaitKind::Circular, [1.5, 1.3, 0.0]),
        ("b", GaitKind::Backward, [2.2, 1.2, 0.1]),
    ];
    specs
        .iter()
        .map(|(n, k, s)| {
            let t = make_run_with(dir, n, &body, hidden, *k, *s, 0.0, secs);
            Run::load(&t, None, None).unwrap()
        })
        .collect()
}

/// The track CSVs [`dataset`] wrote in `dir`, as command-line arguments.
fn track_paths(dir: &Path) -> Vec<String> {
    ["f", "c", "b"]
        .iter()
        .map(|n| dir.join(format!("{n}.track.csv")).display().to_string())
        .collect()
}

/// A hidden water current over three gaits: ranked first, decisively; its parameters
/// recovered within 15 %; the cross-validated error falls at least 5× or to the noise floor;
/// and then nothing more is declared.
#[test]
fn a_hidden_current_is_found_recovered_and_then_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let (vx, vy) = (0.008, -0.006);
    let runs = dataset(dir.path(), &[&format!("current:V_x={vx},V_y={vy}")], 12.0);
    let d = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 2).unwrap();
    assert_eq!(d.selected, vec!["current".to_string()], "{:#?}", d.verdict);
    let first = &d.steps[0];
    let (best, second) = (&first.candidates[0], &first.candidates[1]);
    assert_eq!(best.effect, "current");
    assert!(best.decisive && best.delta_bic < -10.0);
    assert!(
        best.delta_bic - second.delta_bic < -10.0,
        "margin: {} vs {} ({})",
        best.delta_bic,
        second.delta_bic,
        second.effect
    );
    let v = |n: &str| first.params[n].value;
    assert!(
        (v("current.V_x") - vx).abs() <= 0.15 * vx.abs(),
        "V_x {}",
        v("current.V_x")
    );
    assert!(
        (v("current.V_y") - vy).abs() <= 0.15 * vy.abs(),
        "V_y {}",
        v("current.V_y")
    );
    let cv_before = d.ladder[0].cv_position_rmse_m.unwrap();
    let cv_after = d.ladder[1].cv_position_rmse_m.unwrap();
    let floor = runs
        .iter()
        .map(eeltrack::estimate::metrics::noise_floor)
        .fold(0.0, f64::max);
    assert!(
        cv_after <= cv_before / 5.0 || cv_after <= 3.0 * floor,
        "CV error {cv_before} → {cv_after} (floor {floor})"
    );
    // The verdict is in numbers, and the JSON has the interface keys.
    assert!(
        d.verdict
            .iter()
            .any(|v| v.starts_with("current: current.V_x = ")),
        "{:#?}",
        d.verdict
    );
    let j = eeltrack::report::diagnosis::to_json(&d);
    assert!(j["steps"][0]["effect"] == "current" && j["steps"][0]["delta_bic"].is_number());
    assert!(j["steps"][0]["params"]["current.V_x"]["ci95"].is_array());
    assert!(j["steps"][0]["cv_position_rmse_m"].is_number());
    assert_eq!(j["selected"][0], "current");
}

/// Data without a hidden effect: no effect is declared decisive.
#[test]
fn no_hidden_effect_no_false_alarm() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dataset(dir.path(), &[], 12.0);
    let d = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 2).unwrap();
    assert!(d.selected.is_empty(), "false alarm: {:#?}", d.verdict);
    assert!(
        d.verdict
            .iter()
            .any(|v| v.starts_with("no evidence of a missing effect among the candidates")),
        "{:#?}",
        d.verdict
    );
    // …and the residual's shape, per run.
    assert!(
        d.verdict
            .iter()
            .filter(|v| v.contains("residual shape along-track mean"))
            .count()
            == runs.len(),
        "{:#?}",
        d.verdict
    );
}

/// The command line: the verdict, the JSON and the report with its error ladder.
#[test]
fn diagnose_command_writes_json_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let _ = dataset(d, &["current:V_x=0.01,V_y=0.0"], 8.0);
    let tracks = track_paths(d);
    let out = assert_cmd::Command::cargo_bin("eeltrack")
        .unwrap()
        .args([
            "diagnose",
            &tracks[0],
            &tracks[1],
            &tracks[2],
            "--max-steps",
            "1",
        ])
        .args([
            "--json",
            d.join("d.json").to_str().unwrap(),
            "--report",
            d.join("rep").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("current: current.V_x = "), "{stdout}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("d.json")).unwrap()).unwrap();
    assert_eq!(j["selected"][0], "current");
    assert!(d.join("rep/error_ladder.png").exists() && d.join("rep/error_ladder.svg").exists());
    assert!(std::fs::read_to_string(d.join("rep/report.html"))
        .unwrap()
        .contains("Error ladder"));
}

/// The cross-validated error before and after the physics' first step: its first two rungs
/// (those with a cross-validation; the stages' rungs before them have none).
fn search_rungs(d: &eeltrack::estimate::diagnose::Diagnosis) -> (f64, f64) {
    let cv: Vec<f64> = d
        .ladder
        .iter()
        .filter_map(|r| r.cv_position_rmse_m)
        .collect();
    (cv[0], cv[1])
}

fn found(
    hidden: &str,
    truth: &[(&str, f64)],
    must: &[&str],
) -> eeltrack::estimate::diagnose::Diagnosis {
    let dir = tempfile::tempdir().unwrap();
    let runs = dataset(dir.path(), &[hidden], 12.0);
    let d = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 1).unwrap();
    let effect = hidden.split(':').next().unwrap();
    let first = &d.steps[0];
    let table: Vec<String> = first
        .candidates
        .iter()
        .map(|c| {
            format!(
                "{} {} ΔBIC {:.1} (screen {:.1}) {:?} {:?}",
                c.effect,
                c.method,
                c.delta_bic,
                c.score_delta_bic,
                c.params,
                c.scored.fit.as_ref().map(|f| (f.iterations, &f.warnings))
            )
        })
        .collect();
    assert_eq!(
        d.selected,
        vec![effect.to_string()],
        "{hidden}: {:#?} {table:#?}",
        d.verdict
    );
    assert!(
        first.candidates[0].delta_bic - first.candidates[1].delta_bic < -10.0,
        "{hidden}: no decisive margin"
    );
    // The effect's options are held at their defaults, not estimated.
    let def = eeltrack::dynamics::effects::catalog::find(effect).unwrap();
    for q in def.params.iter().filter(|q| !q.search) {
        let key = format!("{effect}.{}", q.name);
        assert!(!first.params.contains_key(&key), "{key} was estimated");
    }
    for (name, t) in truth {
        let p = &first.params[*name];
        let v = p.value;
        if must.contains(name) {
            assert!(
                (v - t).abs() <= 0.15 * t.abs(),
                "{hidden}: {name} = {v} vs {t}; {:?}",
                first.params
            );
        } else {
            // Weakly identified: its 95 % interval must still cover the truth.
            let [lo, hi] = p.ci95.unwrap();
            assert!(
                lo <= *t && *t <= hi,
                "{hidden}: {name} = {v}, interval [{lo}, {hi}] misses {t}"
            );
        }
    }
    let (before, after) = search_rungs(&d);
    let floor = runs
        .iter()
        .map(eeltrack::estimate::metrics::noise_floor)
        .fold(0.0, f64::max);
    assert!(
        after <= before / 5.0 || after <= 3.0 * floor,
        "{hidden}: CV error {before} → {after} (floor {floor}); ladder {:?}; {:?}",
        d.ladder,
        first.params
    );
    d
}

/// Issue 27: the body stage measures the longer end links from the silhouettes (each within
/// 5 %, the model file's length outside its interval) and adopts them; on the path the
/// physics then finds what the video does not show — the head's mass and drag (each within
/// 15 %) — with the length factor, now relative to the measured body, at 1; the measured
/// body's silhouette matches the track's.
#[test]
fn a_hidden_asymmetric_body_is_found() {
    let d = found(
        "asymmetric:length_factor=1.5,head_mass_factor=1.5,head_drag_factor=1.5",
        &[
            ("asymmetric.length_factor", 1.0),
            ("asymmetric.head_mass_factor", 1.5),
            ("asymmetric.head_drag_factor", 1.5),
        ],
        &[
            "asymmetric.length_factor",
            "asymmetric.head_mass_factor",
            "asymmetric.head_drag_factor",
        ],
    );
    let b = d.body_stage().expect("a body stage");
    assert!(b.adopted && b.differing_links == vec![1, 5], "{b:?}");
    for (k, want) in [0.15, 0.1, 0.1, 0.1, 0.15].iter().enumerate() {
        let l = b.link_lengths_m[k];
        assert!((l - want).abs() <= 0.05 * want, "link {}: {b:?}", k + 1);
    }
    let base = d.silhouette.as_ref().unwrap();
    assert!((base.length_ratio - 1.0).abs() < 0.02, "{base:?}");
    assert!(d.steps[0].candidates[0].silhouette_contradicts.is_none());
}

/// C_A is recovered within 15 %. C_M (the ellipse's own added inertia) is an option of the
/// effect that diagnose holds at its potential-flow value 1: on a REEL link it is under 2 % of
/// the added inertia, which the data cannot see (fitted, it went to its bound with a standard
/// error of 8).
#[test]
fn hidden_added_mass_is_found() {
    found(
        "added_mass:C_A=1,C_M=1",
        &[("added_mass.C_A", 1.0)],
        &["added_mass.C_A"],
    );
}

/// Issue 27: a slew limit is measured in the joints stage, on the joint angles alone, and
/// not searched on the path; the rate within 15 %, its interval covering it.
#[test]
fn a_hidden_servo_slew_limit_is_found() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dataset(dir.path(), &["servo_limit:rate=0.7854,tau=0"], 12.0);
    let d = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 1).unwrap();
    let j = d.joint_stage().expect("a joints stage");
    let a = j
        .adopted
        .as_ref()
        .unwrap_or_else(|| panic!("{:#?}", d.verdict));
    let rate = &a.params["servo_limit.rate"];
    let t = std::f64::consts::FRAC_PI_4;
    assert!((rate.value - t).abs() <= 0.15 * t, "{rate:?}");
    let [lo, hi] = rate.ci95.unwrap();
    assert!(lo <= t && t <= hi, "{rate:?}");
    assert!(
        !d.selected.iter().any(|s| s.starts_with("servo")),
        "{:#?}",
        d.verdict
    );
}

/// Two hidden effects at once: the diagnosis finds both — one step each, or together by the
/// pair search (the current alone, fitted first, is bent by the body it lacks) — and every rung
/// of the error ladder lowers the error.
#[test]
fn two_hidden_effects_are_both_found_stepwise() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dataset(
        dir.path(),
        &[
            "current:V_x=0.008,V_y=-0.006",
            "asymmetric:length_factor=1.5,head_mass_factor=1.5,head_drag_factor=1.5",
        ],
        12.0,
    );
    let d = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 3).unwrap();
    let mut got = d.selected.clone();
    got.sort();
    assert_eq!(
        got,
        vec!["asymmetric".to_string(), "current".to_string()],
        "{:#?}",
        d.verdict
    );
    let adopted: usize = d
        .steps
        .iter()
        .filter(|s| s.effect.is_some())
        .map(|s| 1 + s.with.len())
        .sum();
    assert_eq!(adopted, 2, "{:#?}", d.verdict);
    // The ladder: the model file, the measured body (its stage), then one rung per step.
    assert!(
        d.ladder.len() == 2 + d.steps.iter().filter(|s| s.effect.is_some()).count()
            && d.ladder[0].model == "model file"
            && d.ladder
                .windows(2)
                .all(|w| w[1].position_rmse_m < w[0].position_rmse_m),
        "{:#?}",
        d.ladder
    );
}

/// `diagnose --self-test`: every effect injected in turn into simulations of the user's gaits
/// at their tracks' noise; the report gives the recovery and false-alarm rates, and the JSON
/// the trials.
#[test]
fn self_test_injects_every_effect_and_reports_the_rates() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let _ = dataset(d, &[], 8.0);
    let tracks = track_paths(d);
    let out = assert_cmd::Command::cargo_bin("eeltrack")
        .unwrap()
        .arg("diagnose")
        .args(&tracks)
        .args([
            "--self-test",
            "--max-steps",
            "1",
            "--inject",
            "current:V_x=0.012,V_y=-0.004",
        ])
        .arg("--json")
        .arg(d.join("st.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("recovered ") && stdout.contains("false alarms in"),
        "{stdout}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("st.json")).unwrap()).unwrap();
    let trials = j["trials"].as_array().unwrap();
    let catalog = eeltrack::dynamics::effects::catalog::CATALOG.len();
    assert_eq!(
        trials.len(),
        catalog + 1,
        "one null trial and one per effect"
    );
    assert!(trials.iter().all(|t| t["error"].is_null()), "{j}");
    // The effects the hidden-effect tests find on rendered video are found here too, and the
    // null trial raises no alarm.
    for name in ["current", "asymmetric", "servo_limit"] {
        let t = trials.iter().find(|t| t["injected"] == name).unwrap();
        assert_eq!(t["recovered"], true, "{name}: {t}");
    }
    let cur = trials.iter().find(|t| t["injected"] == "current").unwrap();
    assert_eq!(
        cur["truth"]["current.V_x"], 0.012,
        "--inject sets the amount"
    );
    let est = cur["estimates"]["current.V_x"]["relative_error"]
        .as_f64()
        .unwrap();
    assert!(est.abs() < 0.15, "{cur}");
    let null = trials.iter().find(|t| t["injected"].is_null()).unwrap();
    assert!(null["selected"].as_array().unwrap().is_empty(), "{null}");
    let rate = j["recovery_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate) && rate >= 3.0 / catalog as f64);
    assert!(j["noise"].as_array().unwrap().len() == 3);
}

/// Nothing adopted and no candidate decisive: what a truth outside the library must give.
fn assert_no_effect_declared(dg: &eeltrack::estimate::diagnose::Diagnosis) {
    assert!(
        dg.selected.is_empty(),
        "a wrong effect declared: {:#?}",
        dg.verdict
    );
    let all: Vec<_> = dg.steps.iter().flat_map(|s| &s.candidates).collect();
    assert!(all.iter().all(|c| !c.decisive), "{:#?}", dg.verdict);
}

/// A truth outside the library (issue 11): the camera calibrated with a tape measure 3 % long
/// (every reference point's world coordinates × 1.03), so every track is 3 % too large. No
/// effect of the library is this; diagnose must not declare one with confidence (μ_w, always
/// fitted, absorbs part of it), and it says what is left unexplained.
#[test]
fn a_calibration_scale_error_is_no_effect_of_the_library() {
    use eeltrack::jobs::process::{process, ProcessJob};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let _ = dataset(d, &[], 12.0);
    let runs: Vec<Run> = ["f", "c", "b"]
        .iter()
        .map(|n| {
            let calib = d.join(format!("{n}.calib.toml"));
            let text = std::fs::read_to_string(&calib).unwrap();
            let scaled: String = text
                .lines()
                .map(|l| match l.strip_prefix("world = [") {
                    Some(rest) => {
                        let v: Vec<f64> = rest
                            .trim_end_matches(']')
                            .split(',')
                            .map(|x| x.trim().parse().unwrap())
                            .collect();
                        format!("world = [{:.5}, {:.5}]\n", 1.03 * v[0], 1.03 * v[1])
                    }
                    None => format!("{l}\n"),
                })
                .collect();
            std::fs::write(&calib, scaled).unwrap();
            let kind = match *n {
                "f" => "forward",
                "c" => "circular",
                _ => "backward",
            };
            let job = ProcessJob {
                input: d.join(format!("{n}.avi")),
                calib,
                output: d.join(format!("{n}.track.csv")),
                overlay: None,
                edges: Default::default(),
                track: eeltrack::vision::track::TrackParams {
                    travel: eeltrack::estimate::run::expected_travel(kind),
                    ..Default::default()
                },
                fps: None,
                run: None,
            };
            process(&job, &|_| {}).unwrap();
            Run::load(&job.output, None, None).unwrap()
        })
        .collect();
    let dg = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 2).unwrap();
    assert_no_effect_declared(&dg);
}

/// A truth outside the library (issue 11): the robot's controller plays its command log with a
/// smooth timing error (RMS 40 ms, four sinusoids of 0.2–1.4 Hz), while the run descriptions
/// replay the log on time. No effect of the library is this: nothing is adopted, no candidate
/// is decisive, and the verdict says what is left unexplained.
#[test]
fn command_timing_jitter_is_no_effect_of_the_library() {
    use assert_cmd::Command;
    use eeltrack::dynamics::gait::{Gait, JointState, Wave};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let specs = [
        ("f", GaitKind::Forward, [0.8, 0.8, 0.3], 0.3),
        ("c", GaitKind::Circular, [1.4, 1.3, 0.0], 1.7),
        ("t", GaitKind::TurnInPlace, [1.6, 0.9, 1.0], 2.9),
    ];
    let secs = 10.0;
    let mut runs = Vec::new();
    for (name, kind, start, phase) in specs {
        let gait = Gait::Wave(Wave::named(kind, kind.paper_params(), 4));
        let freqs = [0.2, 0.55, 0.9, 1.4];
        // Four unit-amplitude sinusoids have an RMS of √2: scale to 40 ms.
        let delay = |t: f64| -> f64 {
            0.04 / 2f64.sqrt()
                * freqs
                    .iter()
                    .enumerate()
                    .map(|(k, f)| {
                        (2.0 * std::f64::consts::PI * f * t + phase * (k + 1) as f64).sin()
                    })
                    .sum::<f64>()
        };
        let mut js = JointState::zeros(4);
        let (mut nominal, mut actual) = (
            String::from("t,phi1,phi2,phi3,phi4\n"),
            String::from("t,phi1,phi2,phi3,phi4\n"),
        );
        for i in 0..=(secs * 100.0) as usize {
            let t = i as f64 * 0.01;
            for (tt, out) in [(t, &mut nominal), ((t + delay(t)).max(0.0), &mut actual)] {
                gait.eval(tt, &mut js);
                let row: Vec<String> = js.phi.iter().map(|p| format!("{p:.6}")).collect();
                out.push_str(&format!("{t:.2},{}\n", row.join(",")));
            }
        }
        std::fs::write(d.join(format!("{name}.commands.csv")), nominal).unwrap();
        std::fs::write(d.join(format!("{name}.actual.csv")), actual).unwrap();
        std::fs::write(
            d.join(format!("{name}.run.toml")),
            format!("[gait]\nname = \"replay\"\ncommands = \"{name}.commands.csv\"\nduration = {secs}\n"),
        )
        .unwrap();
        let video = d.join(format!("{name}.avi"));
        Command::cargo_bin("eeltrack")
            .unwrap()
            .args(["render", "--duration", &secs.to_string(), "--gait-csv"])
            .arg(d.join(format!("{name}.actual.csv")))
            .args(["--x0", &start[0].to_string(), "--y0", &start[1].to_string()])
            .args(["--theta0", &start[2].to_string(), "-o"])
            .arg(&video)
            .assert()
            .success();
        Command::cargo_bin("eeltrack")
            .unwrap()
            .arg("process")
            .arg(&video)
            .assert()
            .success();
        runs.push(Run::load(&d.join(format!("{name}.track.csv")), None, None).unwrap());
    }
    let dg = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 2).unwrap();
    assert_no_effect_declared(&dg);
    assert!(dg.unexplained.is_some(), "{:#?}", dg.verdict);
}

/// A current that varies across the pool: along +x, growing linearly with y (a shear layer
/// beside a filtration inlet), V_x = g (y − y₀). The paper's drag is the only fluid force, so
/// its change with the relative velocity is exact: −μ_w [(v⊥ − V⊥)|v⊥ − V⊥| − v⊥|v⊥|] n per
/// link (lumped, as the body's drag is). Tied to the pool (not frame invariant).
#[derive(Debug)]
struct ShearCurrent {
    gradient: f64,
    y0: f64,
}

impl eeltrack::dynamics::effects::Effect for ShearCurrent {
    fn frame_invariant(&self) -> bool {
        false
    }
    fn add_wrenches(
        &self,
        body: &Body,
        env: &eeltrack::dynamics::effects::FluidEnv,
        links: &[eeltrack::dynamics::kinematics::LinkState],
        out: &mut [eeltrack::dynamics::effects::Wrench],
    ) {
        for (k, s) in links.iter().enumerate() {
            let vc = nalgebra::Vector2::new(self.gradient * (s.pos.y - self.y0), 0.0);
            let a = (s.vel - env.current).dot(&s.normal);
            let b = (s.vel - env.current - vc).dot(&s.normal);
            out[k].force -= body.link_mu_w(k) * (b * b.abs() - a * a.abs()) * s.normal;
        }
    }
}

/// A truth outside the library (issue 11): a spatially varying current (above: 0.015 m/s per
/// metre across the pool, zero at y = 0.6 m), over three gaits at different places of the
/// pool. The library has only a uniform current; the right answer is that (an average of
/// what the runs met, along +x) or nothing — never another effect with confidence.
#[test]
fn a_spatially_varying_current_names_no_other_effect() {
    use eeltrack::dynamics::effects::catalog::build;
    let dir = tempfile::tempdir().unwrap();
    let shear = ShearCurrent {
        gradient: 0.015,
        y0: 0.6,
    };
    let (body, mut fx) = build(&Body::reel2(), &[]);
    fx.push(Box::new(ShearCurrent { ..shear }));
    let specs = [
        ("f", GaitKind::Forward, [0.7, 0.8, 0.2]),
        ("c", GaitKind::Circular, [1.5, 1.3, 0.0]),
        ("b", GaitKind::Backward, [2.2, 1.5, 0.1]),
    ];
    let runs: Vec<Run> = specs
        .iter()
        .map(|&(name, kind, start)| {
            let edges = Default::default();
            let t = make_run_from(dir.path(), name, &body, &fx, kind, start, 0.0, 12.0, edges);
            Run::load(&t, None, None).unwrap()
        })
        .collect();
    // The current each run met, at its tracked positions.
    let local: Vec<f64> = runs
        .iter()
        .flat_map(|r| {
            r.track
                .ok()
                .map(|f| shear.gradient * (f.pose[1] - shear.y0))
        })
        .collect();
    let dg = diagnose(&runs, &[Param::parse("mu_w").unwrap()], 2).unwrap();
    eprintln!("{:#?}", dg.verdict);
    assert!(
        dg.selected.iter().all(|s| s == "current"),
        "another effect declared: {:#?}",
        dg.verdict
    );
    for s in &dg.steps {
        for c in &s.candidates {
            assert!(
                !c.decisive || c.effect == "current",
                "{} decisive: {:#?}",
                c.effect,
                dg.verdict
            );
        }
    }
    // A uniform current, if adopted, lies within what the runs met, along +x.
    if let Some(step) = dg
        .steps
        .iter()
        .find(|s| s.effect.as_deref() == Some("current"))
    {
        let (lo, hi) = local
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let vx = step.params["current.V_x"].value;
        let vy = step.params["current.V_y"].value;
        assert!(
            vx >= lo - 0.002 && vx <= hi + 0.002 && vy.abs() <= 0.3 * hi,
            "V = ({vx}, {vy}) m/s against a local current of {lo}..{hi} m/s"
        );
    }
}

/// The silhouette as a witness (issue 11): runs of the nominal body, rendered and tracked. The
/// nominal model's silhouette matches the measured one (equivalent length within 1 %, area
/// within 5 %: our renderer draws the model's outline); a model whose end links are 40 %
/// shorter, or 1.6× longer, predicts a silhouette the measured one contradicts; a current (no
/// change of the body) predicts the same silhouette and is not contradicted.
#[test]
fn the_measured_silhouette_contradicts_a_body_it_does_not_show() {
    use eeltrack::estimate::fit::{fit, FitSetup};
    use eeltrack::estimate::silhouette::{contradicts, mismatch, silhouette_fit};
    let dir = tempfile::tempdir().unwrap();
    let runs = dataset(dir.path(), &[], 6.0);
    let models: Vec<_> = runs.iter().map(Run::model).collect();
    let f = fit(&FitSetup::new(&runs, models)).unwrap();
    let nominal = silhouette_fit(&runs, &f.models, &f.nuisance).unwrap();
    assert_eq!(nominal.run_length_ratio.len(), 3);
    assert!(nominal.fixes > 200, "{nominal:?}");
    assert!(
        (nominal.length_ratio - 1.0).abs() <= 0.01 && (nominal.area_ratio - 1.0).abs() <= 0.05,
        "{nominal:?}"
    );
    assert!(mismatch(&nominal).is_none());
    let with = |param: &str, v: f64| {
        let p = Param::parse(param).unwrap();
        let ms: Vec<_> = f
            .models
            .iter()
            .map(|m| {
                let mut m = m.clone();
                p.set(&mut m, v);
                m
            })
            .collect();
        silhouette_fit(&runs, &ms, &f.nuisance).unwrap()
    };
    for lf in [0.6, 1.6] {
        let wrong = with("asymmetric.length_factor", lf);
        let why = contradicts(&wrong, &nominal);
        assert!(
            why.as_deref()
                .is_some_and(|w| w.contains("equivalent length")),
            "length factor {lf}: {wrong:?}"
        );
        assert!(mismatch(&wrong).is_some());
    }
    let current = with("current.V_x", 0.01);
    assert!(contradicts(&current, &nominal).is_none(), "{current:?}");
    assert!((current.length_ratio / nominal.length_ratio - 1.0).abs() < 1e-3);
}
