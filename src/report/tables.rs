//! Run metrics as tables: the terminal's (`compare`, `fit`), and the report page's runs,
//! "where it fails" per gait, the joints, and each run's figures.

use crate::estimate::metrics::{
    failures, human_length, joint_findings, Comparison, JointFollow, RunMetrics, FAILURE_FACTOR,
};
use crate::report::html::{run_figures, write_figure, Page};
use crate::report::ReportError;
use std::path::Path;

pub(crate) fn metrics_rows(ms: &[RunMetrics]) -> Vec<Vec<String>> {
    ms.iter()
        .map(|m| {
            vec![
                m.name.clone(),
                m.gait.clone(),
                human_length(m.position_rmse_m),
                human_length(m.final_error_m),
                format!("{:.3}", m.heading_rmse_rad),
                m.speed_ratio
                    .map(|r| format!("{r:.2}"))
                    .unwrap_or_else(|| "—".into()),
                m.turn_rate_ratio
                    .map(|r| format!("{r:.2}"))
                    .unwrap_or_else(|| "—".into()),
                human_length(m.noise_floor_m),
                format!("{:.1}", m.error_over_floor),
            ]
        })
        .collect()
}

pub(crate) const METRIC_HEADER: [&str; 9] = [
    "run",
    "gait",
    "position RMSE",
    "final error",
    "heading RMSE [rad]",
    "speed ratio (meas/sim)",
    "turn-rate ratio",
    "noise floor",
    "RMSE / floor",
];

/// A table of metrics for the terminal.
pub fn metrics_text(ms: &[RunMetrics]) -> String {
    let rows = metrics_rows(ms);
    let mut widths: Vec<usize> = METRIC_HEADER.iter().map(|h| h.chars().count()).collect();
    for r in &rows {
        for (w, c) in widths.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: Vec<String>| {
        cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:>w$}"))
            .collect::<Vec<_>>()
            .join("  ")
    };
    let mut s = line(METRIC_HEADER.iter().map(|h| h.to_string()).collect());
    s.push('\n');
    for r in rows {
        s.push_str(&line(r));
        s.push('\n');
    }
    for l in joint_lines(ms) {
        s.push_str(&l);
        s.push('\n');
    }
    s
}

/// Per run with a measured posture: how its joints followed their commands, in numbers, then
/// the joints that did not.
pub fn joint_lines(ms: &[RunMetrics]) -> Vec<String> {
    let mut out = Vec::new();
    for m in ms {
        if let Some(b) = &m.body {
            out.push(body_line(&m.name, b));
        }
        let Some(js) = &m.joints else { continue };
        let join =
            |f: &dyn Fn(&JointFollow) -> String| js.iter().map(f).collect::<Vec<_>>().join("/");
        out.push(format!(
            "{} joints 1–{}: amplitude {} % of the command's, lag {} ms, offset {} °, peak rate {} °/s (commanded {} °/s, model {} °/s), RMS from the command {} °",
            m.name,
            js.len(),
            join(&|j| format!("{:.0}", 100.0 * j.amplitude_ratio)),
            join(&|j| format!("{:.0}", j.lag_ms)),
            join(&|j| format!("{:+.1}", j.offset_rad.to_degrees())),
            join(&|j| format!("{:.0}", j.peak_rate_measured_rad_s.to_degrees())),
            join(&|j| format!("{:.0}", j.peak_rate_commanded_rad_s.to_degrees())),
            join(&|j| format!("{:.0}", j.peak_rate_model_rad_s.to_degrees())),
            join(&|j| format!("{:.1}", j.rmse_commanded_rad.to_degrees())),
        ));
        out.extend(joint_findings(&m.name, js));
    }
    out
}

/// "p1 body: links 1–5 101 [96, 106]/… mm against the model file's 100/… mm: links 1, 5 differ".
pub fn body_line(name: &str, b: &crate::vision::link_lengths::BodyMeasurement) -> String {
    let links: Vec<String> = b
        .link_lengths_m
        .iter()
        .zip(&b.link_lengths_ci95)
        .map(|(l, c)| format!("{:.0} [{:.0}, {:.0}]", 1e3 * l, 1e3 * c[0], 1e3 * c[1]))
        .collect();
    let model: Vec<String> = b
        .model_link_lengths_m
        .iter()
        .map(|l| format!("{:.0}", 1e3 * l))
        .collect();
    let differ = b.differing_links();
    format!(
        "{name} body: links 1–{} (head to tail) {} mm measured against the model file's {} mm: {}",
        links.len(),
        links.join(", "),
        model.join("/"),
        if differ.is_empty() {
            "as the model file says".to_string()
        } else {
            format!(
                "link{} {} differ{} (the posture was fitted with the measured lengths)",
                if differ.len() > 1 { "s" } else { "" },
                differ
                    .iter()
                    .map(|k| (k + 1).to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                if differ.len() > 1 { "" } else { "s" }
            )
        }
    )
}

/// The per-gait table: worst error over floor and mean speed ratio per gait.
fn per_gait(ms: &[RunMetrics]) -> Vec<Vec<String>> {
    let mut gaits: Vec<String> = ms.iter().map(|m| m.gait.clone()).collect();
    gaits.sort();
    gaits.dedup();
    gaits
        .into_iter()
        .map(|g| {
            let sel: Vec<_> = ms.iter().filter(|m| m.gait == g).collect();
            let n = sel.len() as f64;
            let rmse = (sel.iter().map(|m| m.position_rmse_m.powi(2)).sum::<f64>() / n).sqrt();
            let floor = sel.iter().map(|m| m.noise_floor_m).sum::<f64>() / n;
            let ratios: Vec<f64> = sel.iter().filter_map(|m| m.speed_ratio).collect();
            let sr = if ratios.is_empty() {
                "—".into()
            } else {
                format!("{:.2}", ratios.iter().sum::<f64>() / ratios.len() as f64)
            };
            vec![
                g,
                format!("{}", sel.len()),
                human_length(rmse),
                human_length(floor),
                sr,
                if rmse > FAILURE_FACTOR * floor {
                    "FAILS"
                } else {
                    "ok"
                }
                .into(),
            ]
        })
        .collect()
}

/// The parts of a report shared by compare and fit.
pub fn report_runs(page: &mut Page, dir: &Path, comps: &[Comparison]) -> Result<(), ReportError> {
    let ms: Vec<RunMetrics> = comps.iter().map(|c| c.metrics.clone()).collect();
    page.heading("Runs");
    page.table(&METRIC_HEADER, &metrics_rows(&ms));
    page.heading("Where it fails");
    where_it_fails(page, &ms);
    let joints = joint_lines(&ms);
    if !joints.is_empty() {
        page.heading("Joints: measured against commanded");
        for l in joints {
            page.para(&l);
        }
    }
    for c in comps {
        page.heading(&format!("{} ({})", c.metrics.name, c.metrics.gait));
        for (stem, fig) in run_figures(c) {
            let png = write_figure(dir, &stem, &fig)?;
            page.image(&png, &fig.title)?;
        }
    }
    Ok(())
}

/// "Where it fails": per gait, the runs, their error against the noise floor and the verdict;
/// then every failing run in a sentence with its numbers.
pub fn where_it_fails(page: &mut Page, ms: &[RunMetrics]) {
    page.table(
        &[
            "gait",
            "runs",
            "position RMSE",
            "noise floor",
            "speed ratio",
            "verdict",
        ],
        &per_gait(ms),
    );
    let fails = failures(ms, FAILURE_FACTOR);
    if fails.is_empty() {
        page.para(&format!(
            "Every run is within {FAILURE_FACTOR}× its tracking noise floor."
        ));
    }
    for f in fails {
        page.warning(&f);
    }
}
