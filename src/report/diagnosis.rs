//! A diagnosis as figures and JSON: the error ladder and the `diagnose --json` document.

use crate::estimate::diagnose::Diagnosis;
use crate::report::figure::{colour, Figure, Series};
use crate::report::ReportError;
use plotters::style::RGBColor;

/// The error ladder: each run's and the total position error against model version (PNG and
/// SVG in `dir`); returns the PNG.
pub fn ladder_figure(
    d: &Diagnosis,
    run_names: &[String],
    dir: &std::path::Path,
) -> Result<std::path::PathBuf, ReportError> {
    let mut series = Vec::new();
    for (i, name) in run_names.iter().enumerate() {
        series.push(Series {
            label: name.clone(),
            points: d
                .ladder
                .iter()
                .enumerate()
                .map(|(v, l)| (v as f64, 1000.0 * l.run_position_rmse_m[i]))
                .collect(),
            color: colour(i),
            dashed: true,
        });
    }
    series.push(Series {
        label: "total".into(),
        points: d
            .ladder
            .iter()
            .enumerate()
            .map(|(v, l)| (v as f64, 1000.0 * l.position_rmse_m))
            .collect(),
        color: RGBColor(0, 0, 0),
        dashed: false,
    });
    if d.ladder.iter().all(|l| l.cv_position_rmse_m.is_some()) {
        series.push(Series {
            label: "total, cross-validated".into(),
            points: d
                .ladder
                .iter()
                .enumerate()
                .map(|(v, l)| (v as f64, 1000.0 * l.cv_position_rmse_m.unwrap_or(0.0)))
                .collect(),
            color: RGBColor(120, 120, 120),
            dashed: false,
        });
    }
    let last = d.ladder.len().saturating_sub(1) as f64;
    series.push(Series {
        label: "tracking noise floor".into(),
        points: vec![
            (0.0, 1000.0 * d.noise_floor_m),
            (last, 1000.0 * d.noise_floor_m),
        ],
        color: RGBColor(0, 150, 0),
        dashed: true,
    });
    if let Some(u) = &d.unexplained {
        series.push(Series {
            label: format!(
                "not explained by the library ({:.0} % of the baseline's)",
                100.0 * u.share
            ),
            points: vec![
                (last, 1000.0 * d.noise_floor_m),
                (last, 1000.0 * u.position_rmse_m),
            ],
            color: RGBColor(200, 0, 0),
            dashed: false,
        });
    }
    let versions: Vec<String> = d.ladder.iter().map(|l| l.model.clone()).collect();
    let fig = Figure {
        title: format!("Error ladder: {}", versions.join(" → ")),
        x_label: "model version (0 = baseline)".into(),
        y_label: "position RMSE [mm]".into(),
        series,
        equal_axes: false,
    };
    crate::report::html::write_figure(dir, "error_ladder", &fig)
}

/// JSON of a diagnosis (keys: `steps[]` with `effect`, `params{NAME: {value, ci95}}`,
/// `delta_bic`, `cv_position_rmse_m`; `selected[]`; `verdict[]`; `ladder[]`; `baseline`).
pub fn to_json(d: &Diagnosis) -> serde_json::Value {
    let ladder: Vec<serde_json::Value> = d
        .ladder
        .iter()
        .map(|l| serde_json::json!({"model": l.model, "run_position_rmse_m": l.run_position_rmse_m, "position_rmse_m": l.position_rmse_m, "cv_position_rmse_m": l.cv_position_rmse_m}))
        .collect();
    serde_json::json!({
        "baseline": d.baseline,
        "steps": d.steps,
        "selected": d.selected,
        "verdict": d.verdict,
        "ladder": ladder,
        "noise_floor_m": d.noise_floor_m,
        "unexplained": d.unexplained,
    })
}
