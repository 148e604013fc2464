//! The staged diagnosis (issue 27) on renders with several effects of different stages hidden
//! together, at amounts that are not the library's defaults: the body (longer end links),
//! the servos (a slew limit), the water (a current). Everything is run as a user runs it —
//! `eeltrack render`, `eeltrack process VIDEO` with no flag, `eeltrack diagnose TRACKS --json`
//! — and every fit starts where the diagnosis starts (the model file; the servo fit from the
//! fastest measured joint rate), never at the truth. What would fail if the stages were
//! wrong: the body or the servo not measured, measured at the wrong amount, searched on the
//! path instead (another effect adopted to make up for them), or the current biased.

use assert_cmd::Command;
use serde_json::Value;
use std::path::Path;

fn eeltrack() -> Command {
    Command::cargo_bin("eeltrack").unwrap()
}

/// Render a forward and a circular run with `flags`, write their run descriptions (the
/// nominal model: the built-in `reel2`), process both at defaults, diagnose them together;
/// the diagnosis JSON.
fn staged(dir: &Path, flags: &[&str]) -> Value {
    for (name, gait, x0) in [("f", "forward", "1.0"), ("c", "circular", "1.5")] {
        let video = dir.join(format!("{name}.avi"));
        let mut cmd = eeltrack();
        cmd.args([
            "render",
            "--gait",
            gait,
            "--duration",
            "12",
            "--x0",
            x0,
            "--y0",
            "1.0",
        ])
        .args(flags)
        .arg("--output")
        .arg(&video);
        cmd.assert().success();
        std::fs::write(
            dir.join(format!("{name}.run.toml")),
            format!("[gait]\nname = \"{gait}\"\nduration = 12.0\n"),
        )
        .unwrap();
        eeltrack().arg("process").arg(&video).assert().success();
    }
    let json = dir.join("d.json");
    let out = eeltrack()
        .arg("diagnose")
        .arg(dir.join("f.track.csv"))
        .arg(dir.join("c.track.csv"))
        .arg("--json")
        .arg(&json)
        .assert()
        .success();
    let text = String::from_utf8_lossy(&out.get_output().stdout).to_string();
    eprintln!("{text}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

fn stage<'a>(d: &'a Value, name: &str) -> &'a Value {
    d["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == name)
        .unwrap_or_else(|| panic!("no {name} stage: {d:#}"))
}

fn selected(d: &Value) -> Vec<String> {
    d["selected"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

fn within(got: f64, want: f64, share: f64) -> bool {
    (got - want).abs() <= share * want.abs()
}

/// The body stage measured the end links at `end` m (the middle ones at 0.1 m) within 5 %,
/// each true length inside its interval, and adopted it.
fn assert_body(d: &Value, end: f64) {
    let b = stage(d, "body");
    let truth = [end, 0.1, 0.1, 0.1, end];
    for k in 0..5 {
        let l = b["link_lengths_m"][k].as_f64().unwrap();
        let ci = &b["link_lengths_ci95"][k];
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(within(l, truth[k], 0.05), "link {}: {b:#}", k + 1);
        assert!(lo <= truth[k] && truth[k] <= hi, "link {}: {b:#}", k + 1);
    }
    if end != 0.1 {
        assert_eq!(b["differing_links"], serde_json::json!([1, 5]), "{b:#}");
        assert_eq!(b["adopted"], true);
    } else {
        assert_eq!(b["adopted"], false, "{b:#}");
    }
}

/// The joints stage adopted a slew limit of `rate` rad/s within 25 % (or nothing).
fn assert_servo(d: &Value, rate: Option<f64>) {
    let j = stage(d, "joints");
    match rate {
        Some(r) => {
            let a = &j["adopted"];
            assert!(
                a["model"].as_str().unwrap().starts_with("servo_limit"),
                "{j:#}"
            );
            let got = a["params"]["servo_limit.rate"]["value"].as_f64().unwrap();
            assert!(within(got, r, 0.25), "rate {got}: {j:#}");
            assert_eq!(a["limit_reached"], true);
        }
        None => assert!(j["adopted"].is_null(), "{j:#}"),
    }
}

/// The physics stage adopted only the current, within 25 % of `v`.
fn assert_only_current(d: &Value, v: [f64; 2]) {
    assert_eq!(
        selected(d),
        vec!["current".to_string()],
        "{:#}",
        d["verdict"]
    );
    let p = &stage(d, "physics")["params"];
    let (vx, vy) = (
        p["current.V_x"]["value"].as_f64().unwrap(),
        p["current.V_y"]["value"].as_f64().unwrap(),
    );
    let err = ((vx - v[0]).powi(2) + (vy - v[1]).powi(2)).sqrt();
    assert!(
        err <= 0.25 * v[0].hypot(v[1]),
        "V = ({vx}, {vy}) against {v:?}"
    );
    let not = &stage(d, "physics")["not_searched"];
    assert!(
        not.as_array()
            .unwrap()
            .iter()
            .any(|e| e.as_str() == Some("servo_limit")),
        "{not}"
    );
}

#[test]
fn body_and_current_hidden_together() {
    let dir = tempfile::tempdir().unwrap();
    let d = staged(
        dir.path(),
        &[
            "--effect",
            "asymmetric:length_factor=1.35,head_mass_factor=1,head_drag_factor=1",
            "--effect",
            "current:V_x=0.012,V_y=-0.006",
        ],
    );
    assert_body(&d, 0.135);
    assert_servo(&d, None);
    assert_only_current(&d, [0.012, -0.006]);
}

#[test]
fn servos_and_current_hidden_together() {
    let dir = tempfile::tempdir().unwrap();
    let d = staged(
        dir.path(),
        &[
            "--effect",
            "servo_limit:rate=1.2",
            "--effect",
            "current:V_x=-0.008,V_y=0.011",
        ],
    );
    assert_body(&d, 0.1);
    assert_servo(&d, Some(1.2));
    assert_only_current(&d, [-0.008, 0.011]);
}

#[test]
fn body_servos_and_current_hidden_together() {
    let dir = tempfile::tempdir().unwrap();
    let d = staged(
        dir.path(),
        &[
            "--effect",
            "asymmetric:length_factor=1.3,head_mass_factor=1,head_drag_factor=1",
            "--effect",
            "servo_limit:rate=1.2",
            "--effect",
            "current:V_x=-0.008,V_y=0.011",
        ],
    );
    assert_body(&d, 0.13);
    assert_servo(&d, Some(1.2));
    assert_only_current(&d, [-0.008, 0.011]);
}

/// Joints that reach only 80 % of their commands at every speed (the video's wave has 0.8 of
/// the commanded amplitude): no servo model of the library does that. The joints stage says
/// it in numbers and adopts nothing; the physics stage replays the measured joints and so
/// adopts no effect to make up for the smaller wave.
#[test]
fn joints_at_a_gain_the_library_lacks_are_said_as_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let eps = 0.8 * std::f64::consts::FRAC_PI_6;
    let d = staged(dir.path(), &["--amplitude", &eps.to_string()]);
    let j = stage(&d, "joints");
    assert!(j["adopted"].is_null(), "{j:#}");
    let said = j["not_in_library"].as_array().unwrap();
    assert_eq!(said.len(), 4, "{j:#}");
    for g in j["description"].as_array().unwrap() {
        let gain = g["gain"].as_f64().unwrap();
        assert!(within(gain, 0.8, 0.08), "{j:#}");
    }
    assert!(
        said.iter()
            .all(|s| s.as_str().unwrap().contains("% of its command")),
        "{said:?}"
    );
    let p = stage(&d, "physics");
    assert_eq!(p["joints_replayed"].as_array().unwrap().len(), 2, "{p:#}");
    assert!(selected(&d).is_empty(), "{:#}", d["verdict"]);
}
