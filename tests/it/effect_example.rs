//! The worked example of docs/add_effect.md (issue 5, "add your own effect"): the page shows
//! the file exactly as it is built, and the effect it adds is known end to end — `simulate`,
//! `compare`, `fit` and `diagnose` on data with it hidden.

use super::diagnose::dataset;
use assert_cmd::Command;

fn eeltrack() -> Command {
    Command::cargo_bin("eeltrack").unwrap()
}

#[test]
fn the_worked_example_is_the_file_that_is_built() {
    let root = env!("CARGO_MANIFEST_DIR");
    let file = std::fs::read_to_string(format!("{root}/src/dynamics/effects/wake.rs")).unwrap();
    let page = std::fs::read_to_string(format!("{root}/docs/add_effect.md")).unwrap();
    assert!(
        page.contains(&format!("```rust\n{file}```")),
        "docs/add_effect.md no longer shows src/dynamics/effects/wake.rs as it is"
    );
    let catalog =
        std::fs::read_to_string(format!("{root}/src/dynamics/effects/catalog.rs")).unwrap();
    assert!(
        catalog.contains("    super::wake::DEF,\n") && page.contains("    super::wake::DEF,\n")
    );
}

#[test]
fn the_worked_example_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // simulate knows it, and it changes the swim.
    let sim = |extra: &[&str], out: &str| {
        let o = eeltrack()
            .args(["simulate", "--gait", "forward", "--duration", "6", "-o"])
            .arg(d.join(out))
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(d.join(out)).unwrap()
    };
    let plain = sim(&[], "plain.csv");
    let wake = sim(&["--effect", "wake_thrust:m_a=2"], "wake.csv");
    assert_ne!(plain.lines().last(), wake.lines().last());
    // Rendered, tracked data with the effect hidden, over three gaits.
    let runs = dataset(d, &["wake_thrust:m_a=2"], 8.0);
    let track = |n: &str| d.join(format!("{n}.track.csv")).display().to_string();
    // compare knows it: with the true effect the error is smaller than without.
    let rmse = |extra: &[&str]| -> f64 {
        let json = d.join(format!("cmp{}.json", extra.len()));
        let o = eeltrack()
            .args(["compare", &track("f"), "--json"])
            .arg(&json)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        j["runs"][0]["position_rmse_m"]
            .as_f64()
            .unwrap_or_else(|| panic!("{j}"))
    };
    let (without, with) = (rmse(&[]), rmse(&["--effect", "wake_thrust:m_a=2"]));
    assert!(with < without / 2.0, "compare: {without} → {with}");
    // fit knows its parameter, and finds it.
    let fj = d.join("fit.json");
    let o = eeltrack()
        .args([
            "fit",
            &track("f"),
            &track("c"),
            "--param",
            "mu_w",
            "--param",
            "wake_thrust.m_a",
        ])
        .args(["--init", "wake_thrust.m_a=1", "--json"])
        .arg(&fj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fj).unwrap()).unwrap();
    let m_a = j["params"]["wake_thrust.m_a"]["value"]
        .as_f64()
        .unwrap_or_else(|| panic!("{j}"));
    assert!((m_a - 2.0).abs() < 0.3, "fit: m_a = {m_a}");
    // diagnose knows it as a candidate, and names it.
    let dg = eeltrack::estimate::diagnose::diagnose(
        &runs,
        &[eeltrack::estimate::model::Param::parse("mu_w").unwrap()],
        1,
    )
    .unwrap();
    assert_eq!(
        dg.selected,
        vec!["wake_thrust".to_string()],
        "{:#?}",
        dg.verdict
    );
}
