//! A diagnosis as figures and JSON: the error ladder and the `diagnose --json` document, and
//! that document read back ([`DiagnosisDoc`]) for pages drawn from a saved diagnosis (a
//! batch's `diagnosis.json`).

use crate::estimate::diagnose::stages::Stage;
use crate::estimate::diagnose::{CandidateMethod, Diagnosis, ParamValues, Rung, Unexplained};
use crate::estimate::metrics::human_length;
use crate::estimate::resid::ResidualTests;
use crate::report::figure::{colour, Figure, Series};
use crate::report::html::{run_figures, write_figure, Page};
use crate::report::ReportError;
use plotters::style::RGBColor;
use serde::Deserialize;
use std::path::Path;

/// The `diagnose --json` document (see [`to_json`]), the part pages show.
#[derive(Debug, Clone, Deserialize)]
pub struct DiagnosisDoc {
    pub baseline: BaselineDoc,
    pub steps: Vec<StepDoc>,
    pub selected: Vec<String>,
    pub verdict: Vec<String>,
    pub ladder: Vec<Rung>,
    pub noise_floor_m: f64,
    pub unexplained: Option<Unexplained>,
    /// The stages (body, joints measured; physics fitted); absent from documents written
    /// before the diagnosis had stages.
    #[serde(default)]
    pub stages: Vec<Stage>,
}

/// The baseline fit: its parameters and each run's position RMSE \[m\].
#[derive(Debug, Clone, Deserialize)]
pub struct BaselineDoc {
    pub params: ParamValues,
    pub run_rmse_m: Vec<f64>,
}

/// One step of the search.
#[derive(Debug, Clone, Deserialize)]
pub struct StepDoc {
    pub from: Vec<String>,
    pub effect: Option<String>,
    /// Effects adopted together with `effect` (a pair).
    #[serde(default)]
    pub with: Vec<String>,
    pub params: ParamValues,
    pub candidates: Vec<CandidateDoc>,
    pub note: String,
    #[serde(default)]
    pub residual_tests_before: Vec<ResidualTests>,
    #[serde(default)]
    pub residual_tests_after: Vec<ResidualTests>,
}

/// One candidate of a step.
#[derive(Debug, Clone, Deserialize)]
pub struct CandidateDoc {
    pub effect: String,
    pub method: CandidateMethod,
    pub params: ParamValues,
    pub delta_bic: f64,
    pub delta_bic_naive: f64,
    pub explained: f64,
    pub cv_position_rmse_m: Option<f64>,
    pub cv_improved: Option<usize>,
    pub excludes_off: bool,
    #[serde(default)]
    pub at_bound: Vec<String>,
    pub decisive: bool,
}

impl DiagnosisDoc {
    /// Read back what [`to_json`] wrote.
    pub fn from_json(v: &serde_json::Value) -> Result<DiagnosisDoc, serde_json::Error> {
        DiagnosisDoc::deserialize(v)
    }
    /// The selected model's parameters: those of the last step that adopted an effect, else
    /// the baseline's.
    pub fn final_params(&self) -> &ParamValues {
        self.steps
            .iter()
            .rev()
            .find(|s| s.effect.is_some())
            .map_or(&self.baseline.params, |s| &s.params)
    }
}

/// The error ladder: each run's and the total position error against model version (PNG and
/// SVG in `dir`); returns the PNG.
pub fn ladder_figure(
    d: &DiagnosisDoc,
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
        color: RGBColor(130, 90, 30),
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
        outlines: Vec::new(),
    };
    crate::report::html::write_figure(dir, "error_ladder", &fig)
}

/// JSON of a diagnosis (keys: `steps[]` with `effect`, `params{NAME: {value, ci95}}`,
/// `delta_bic`, `cv_position_rmse_m`; `selected[]`; `verdict[]`; `ladder[]`; `baseline`;
/// `stages[]`: `{"stage": "body", link_lengths_m, link_lengths_ci95, …}`, `{"stage":
/// "joints", candidates, adopted, …}`, `{"stage": "physics", selected, params, …}`).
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
        "stages": d.stages,
        "timing_s": d.timing_s,
    })
}

/// The diagnosis' sections of a page: every step's candidates (ΔBIC, cross-validation,
/// intervals) and residual tests, then the verdict.
pub fn diagnosis_sections(page: &mut Page, d: &DiagnosisDoc, n_runs: usize) {
    stage_sections(page, &d.stages);
    for (i, s) in d.steps.iter().enumerate() {
        page.heading(&format!(
            "Step {}: {}",
            i + 1,
            if s.from.is_empty() {
                "starting from the model file".to_string()
            } else {
                format!("starting from the model file + {}", s.from.join(" + "))
            }
        ));
        let rows: Vec<Vec<String>> = s
            .candidates
            .iter()
            .map(|c| {
                let interval = c
                    .params
                    .iter()
                    .filter(|(name, _)| name.starts_with(&format!("{}.", c.effect)))
                    .map(|(name, p)| match p.ci95 {
                        Some([lo, hi]) => format!(
                            "{} {} [{}, {}] {}",
                            name.trim_start_matches(&format!("{}.", c.effect)),
                            sig(p.value),
                            sig(lo),
                            sig(hi),
                            p.unit
                        ),
                        None => format!("{} {} {}", name, sig(p.value), p.unit),
                    })
                    .collect::<Vec<_>>()
                    .join("; ");
                vec![
                    c.effect.clone(),
                    c.method.to_string(),
                    interval,
                    format!("{:.1} ({:.1})", c.delta_bic, c.delta_bic_naive),
                    format!("{:.1} %", 100.0 * c.explained),
                    match (c.cv_position_rmse_m, c.cv_improved) {
                        (Some(r), Some(n)) => format!("{} ({n}/{n_runs})", human_length(r)),
                        (Some(r), None) => human_length(r),
                        _ => "—".into(),
                    },
                    if c.excludes_off { "yes" } else { "no" }.into(),
                    if c.decisive {
                        "decisive".into()
                    } else if !c.at_bound.is_empty() {
                        format!("at a bound: {}", c.at_bound.join(", "))
                    } else {
                        String::new()
                    },
                ]
            })
            .collect();
        page.table(
            &[
                "effect",
                "fitted / score test",
                "estimate [95 % interval]",
                "ΔBIC adjusted (naive)",
                "residual explained",
                "CV position RMSE (held-out runs improved)",
                "the local interval (curvature × autocorrelation) excludes the effect's absence",
                "",
            ],
            &rows,
        );
        if !s.note.is_empty() {
            page.warning(&s.note);
        }
        let tests: Vec<Vec<String>> = s
            .residual_tests_before
            .iter()
            .map(|t| ("before", t))
            .chain(
                s.residual_tests_after
                    .iter()
                    .map(|t| ("with the best candidate", t)),
            )
            .map(|(when, t)| {
                vec![
                    t.run.clone(),
                    when.to_string(),
                    format!("{:.3}", t.whiteness_p),
                    format!("{:.2}", t.lag1_autocorrelation),
                    format!("{:.2} (band {:.2})", t.input_xcorr, t.input_band),
                    if t.input_correlated {
                        "follows the gait"
                    } else {
                        ""
                    }
                    .into(),
                ]
            })
            .collect();
        if !tests.is_empty() {
            page.table(
                &[
                    "run",
                    "model",
                    "whiteness p (Ljung–Box)",
                    "lag-1 autocorrelation",
                    "input cross-correlation",
                    "",
                ],
                &tests,
            );
        }
    }
    page.heading("Verdict");
    for v in &d.verdict {
        page.para(v);
    }
}

/// The stages: the body's links and the joints' servo models as measured, the physics'
/// finding.
fn stage_sections(page: &mut Page, stages: &[Stage]) {
    use crate::estimate::figures::with_interval;
    for st in stages {
        match st {
            Stage::Body(b) => {
                page.heading("The body, measured from the video");
                let rows: Vec<Vec<String>> = (0..b.link_lengths_m.len())
                    .map(|k| {
                        vec![
                            (k + 1).to_string(),
                            with_interval(
                                1e3 * b.link_lengths_m[k],
                                Some([
                                    1e3 * b.link_lengths_ci95[k][0],
                                    1e3 * b.link_lengths_ci95[k][1],
                                ]),
                                "mm",
                            ),
                            format!("{:.1} mm", 1e3 * b.model_link_lengths_m[k]),
                            format!("{:.1} mm", 1e3 * b.link_widths_m[k]),
                            if b.differing_links.contains(&(k + 1)) {
                                "differs"
                            } else {
                                ""
                            }
                            .into(),
                        ]
                    })
                    .collect();
                page.table(
                    &[
                        "link (1 = head)",
                        "measured [95 % interval]",
                        "model file",
                        "equivalent width",
                        "",
                    ],
                    &rows,
                );
                page.para(&b.finding);
            }
            Stage::Joints(j) => {
                page.heading("The joints, measured against their commands (no fluid model)");
                let rows: Vec<Vec<String>> = j
                    .candidates
                    .iter()
                    .map(|c| {
                        vec![
                            c.model.clone(),
                            c.params
                                .iter()
                                .map(|(k, p)| {
                                    format!("{k} = {}", with_interval(p.value, p.ci95, &p.unit))
                                })
                                .collect::<Vec<_>>()
                                .join("; "),
                            format!("{:.2}°", c.rms_rad.to_degrees()),
                            format!("{:.1}", c.delta_bic),
                            match c.limit_reached {
                                Some(false) => "limit not reached".into(),
                                _ => String::new(),
                            },
                        ]
                    })
                    .collect();
                page.table(
                    &[
                        "servo model",
                        "estimate [95 % interval]",
                        "joint RMS",
                        "ΔBIC adjusted",
                        "",
                    ],
                    &rows,
                );
                let rows: Vec<Vec<String>> = j
                    .description
                    .iter()
                    .map(|d| {
                        vec![
                            d.joint.to_string(),
                            format!("{:.1} %", 100.0 * d.gain),
                            format!("{:.0} ms", d.delay_ms),
                            format!("{:+.2}°", d.offset_rad.to_degrees()),
                        ]
                    })
                    .collect();
                page.table(
                    &[
                        "joint (1 = head)",
                        "gain on the command",
                        "delay",
                        "mean offset",
                    ],
                    &rows,
                );
                page.para(&j.finding);
            }
            Stage::Physics(p) => {
                page.heading("Environment and fluid, fitted on the path");
                if !p.not_searched.is_empty() {
                    page.para(&format!(
                        "Not searched on the path (measured by the stages above): {}.",
                        p.not_searched.join(", ")
                    ));
                }
                page.para(&p.finding);
                if !p.params.is_empty() {
                    let rows: Vec<Vec<String>> = p
                        .params
                        .iter()
                        .map(|(k, v)| {
                            let text =
                                crate::estimate::figures::param_text(k, v.value, v.ci95, &v.unit);
                            let value = text
                                .strip_prefix(&format!("{k} = "))
                                .or_else(|| text.strip_prefix(&format!("{k} ")))
                                .unwrap_or(&text)
                                .to_string();
                            vec![
                                k.clone(),
                                value,
                                v.ci95_method
                                    .map(|m| m.describe().to_string())
                                    .unwrap_or_else(|| "—".into()),
                            ]
                        })
                        .collect();
                    page.para("The final model's parameters, each with its 95 % interval and how it was made (the widest of the runs' disagreement, 2 s blocks of the residuals, and their autocorrelation):");
                    page.table(
                        &["parameter", "value [95 % interval]", "interval by"],
                        &rows,
                    );
                }
            }
        }
    }
}

/// Four significant digits, without an exponent for ordinary magnitudes.
fn sig(v: f64) -> String {
    if v == 0.0 || (1e-3..1e4).contains(&v.abs()) {
        let digits = (3 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.3e}")
    }
}

/// The diagnosis report: every step's candidates, the verdict, the error ladder, and each
/// run's figures before (baseline) and after (the selected model).
pub fn write_report(
    runs: &[crate::estimate::run::Run],
    d: &crate::estimate::diagnose::Diagnosis,
    json: &serde_json::Value,
    dir: &Path,
) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let doc = DiagnosisDoc::from_json(&to_json(d)).map_err(|e| ReportError::Doc(e.to_string()))?;
    let mut page = Page::new("eeltrack diagnose");
    diagnosis_sections(&mut page, &doc, runs.len());
    page.heading("Error ladder");
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    let png = ladder_figure(&doc, &names, dir)?;
    page.image(&png, "position error against model version")?;
    let last = d
        .steps
        .iter()
        .rev()
        .find_map(|s| s.effect.as_ref())
        .and_then(|_| {
            d.steps.iter().rev().find_map(|s| {
                s.candidates
                    .iter()
                    .find(|c| Some(&c.effect) == s.effect.as_ref())
            })
        });
    for (label, scored) in std::iter::once(("baseline", &d.baseline))
        .chain(last.map(|c| ("selected model", &c.scored)))
    {
        let Some(f) = scored.fit.as_ref() else {
            continue;
        };
        page.heading(&format!("Overlays: {label}"));
        for (i, r) in runs.iter().enumerate() {
            let c = crate::estimate::metrics::compare_run(r, &f.models[i], &f.nuisance[i])?;
            let figs = run_figures(&c);
            let stem = format!("{}.{}", figs[0].0, label.replace(' ', "_"));
            let png = write_figure(dir, &stem, &figs[0].1)?;
            page.image(&png, &format!("{} ({label})", figs[0].1.title))?;
        }
    }
    Ok(page.write(dir, json)?)
}
