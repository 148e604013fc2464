//! The experiment's page: one report for a batch of runs and its diagnosis, in the order a
//! scientist reads it — how well each video was tracked (with a QA frame), the measured paths
//! against the simulated ones, where the model fails per gait, the diagnosis, the error
//! ladder, and the video with the models before and after as stills. Each run keeps one
//! colour in every figure (measured solid, the baseline model dashed, the diagnosed model
//! dashed black).

use crate::estimate::metrics::{human_length, Comparison, RunMetrics};
use crate::report::diagnosis::{diagnosis_sections, ladder_figure, DiagnosisDoc};
use crate::report::figure::{colour, Figure, Outline, Series};
use crate::report::html::{write_half_figure, Page};
use crate::report::tables::{metrics_rows, where_it_fails, METRIC_HEADER};
use crate::report::ReportError;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

/// One video of the experiment, as the page shows it.
pub struct RunSection {
    /// The run's name (the video's stem).
    pub name: String,
    /// The video's file name.
    pub video: String,
    pub gait: String,
    pub frames: usize,
    pub ok: usize,
    pub interpolated: usize,
    pub rejected: usize,
    pub missing: usize,
    /// The tracking noise floor \[m\], when the track has fixes.
    pub noise_floor_m: Option<f64>,
    /// Why the video failed, or why it was not compared.
    pub problem: Option<String>,
    /// The frames that are not `ok`, grouped by reason: (reason, frames).
    pub non_ok: Vec<(String, Vec<usize>)>,
    /// The tracking QA still (a frame with the tracked path and pose).
    pub qa_still: Option<PathBuf>,
    /// The comparison with the baseline model, and with the diagnosed one.
    pub before: Option<Comparison>,
    pub after: Option<Comparison>,
    /// The still of the last tracked frame with both models drawn.
    pub models_still: Option<PathBuf>,
}

impl RunSection {
    /// The run's name, with its gait when the name does not say it.
    fn label(&self) -> String {
        if self.name == self.gait || self.gait.is_empty() {
            self.name.clone()
        } else {
            format!("{} ({})", self.name, self.gait)
        }
    }
}

/// What the page is about.
pub struct Experiment<'a> {
    pub title: String,
    pub runs: &'a [RunSection],
    pub diagnosis: Option<&'a DiagnosisDoc>,
    /// Why there is no diagnosis (fewer than two compared runs, or it failed).
    pub diagnosis_problem: Option<String>,
    /// The diagnosed model's label (`+ current`), when it differs from the baseline.
    pub after_label: Option<String>,
}

/// Frame numbers as ranges: [3, 4, 5, 9] → "3–5, 9".
fn ranges(frames: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let mut j = i;
        while j + 1 < frames.len() && frames[j + 1] == frames[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}–{}", frames[i], frames[j])
        } else {
            frames[i].to_string()
        });
        i = j + 1;
    }
    out.join(", ")
}

const BLACK: RGBColor = RGBColor(0, 0, 0);

/// Light version of a run's colour, for its body outlines.
fn light(c: RGBColor) -> RGBColor {
    let l = |v: u8| (v as f64 + 0.55 * (255.0 - v as f64)) as u8;
    RGBColor(l(c.0), l(c.1), l(c.2))
}

/// The path figure of one run: measured, the baseline simulated (outlined every second), and
/// the diagnosed model's.
fn path_figure(r: &RunSection, i: usize, after_label: &str) -> Option<Figure> {
    let before = r.before.as_ref()?;
    let c = colour(i);
    let mut series = vec![Series {
        label: "measured".into(),
        points: before.series.iter().map(|s| (s.1[0], s.1[1])).collect(),
        color: c,
        dashed: false,
    }];
    series.push(Series {
        label: "baseline model".into(),
        points: before
            .simulated_path
            .iter()
            .map(|s| (s.1[0], s.1[1]))
            .collect(),
        color: c,
        dashed: true,
    });
    if let Some(a) = &r.after {
        series.push(Series {
            label: format!("model {after_label}"),
            points: a.simulated_path.iter().map(|s| (s.1[0], s.1[1])).collect(),
            color: BLACK,
            dashed: true,
        });
    }
    let outlines = before
        .simulated_outlines
        .iter()
        .map(|(_, p)| Outline {
            points: p.iter().map(|q| (q[0], q[1])).collect(),
            color: light(c),
        })
        .collect();
    Some(Figure::path(
        format!("{}: path, baseline body every 1 s", r.label()),
        series,
        outlines,
    ))
}

/// The heading of one run against time: measured and each model's.
fn heading_figure(r: &RunSection, i: usize, after_label: &str) -> Option<Figure> {
    let before = r.before.as_ref()?;
    let c = colour(i);
    let mut series = vec![
        Series {
            label: "measured".into(),
            points: before.series.iter().map(|s| (s.0, s.1[2])).collect(),
            color: c,
            dashed: false,
        },
        Series {
            label: "baseline model".into(),
            points: before.series.iter().map(|s| (s.0, s.2[2])).collect(),
            color: c,
            dashed: true,
        },
    ];
    if let Some(a) = &r.after {
        series.push(Series {
            label: format!("model {after_label}"),
            points: a.series.iter().map(|s| (s.0, s.2[2])).collect(),
            color: BLACK,
            dashed: true,
        });
    }
    Some(Figure::lines(
        format!("{}: heading", r.label()),
        "t [s]",
        "θ [rad]",
        series,
    ))
}

/// Write `report.html` (self-contained), `report.md` and `report.json` (`json`) into `dir`,
/// with every figure beside them as PNG and SVG; returns the HTML's path.
pub fn write_experiment_report(
    e: &Experiment,
    dir: &Path,
    json: &serde_json::Value,
) -> Result<PathBuf, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let after_label = e.after_label.clone().unwrap_or_default();
    let mut page = Page::new(&e.title);
    let compared = e.runs.iter().filter(|r| r.before.is_some()).count();
    page.para(&format!(
        "{} videos, {} tracked, {} compared with their simulation.",
        e.runs.len(),
        e.runs.iter().filter(|r| r.ok > 0).count(),
        compared
    ));
    match (e.diagnosis, &e.diagnosis_problem) {
        (Some(d), _) => {
            for (i, v) in d.verdict.iter().enumerate() {
                page.para(&if i == 0 {
                    format!("Diagnosis: {v}")
                } else {
                    v.clone()
                });
            }
        }
        (None, Some(p)) => page.warning(&format!("No diagnosis: {p}")),
        (None, None) => {}
    }

    // 1. Tracking quality.
    page.heading("1. Tracking quality");
    let rows: Vec<Vec<String>> = e
        .runs
        .iter()
        .map(|r| {
            vec![
                r.video.clone(),
                r.gait.clone(),
                r.frames.to_string(),
                r.ok.to_string(),
                r.interpolated.to_string(),
                r.rejected.to_string(),
                r.missing.to_string(),
                if r.frames > 0 {
                    format!(
                        "{:.1} %",
                        100.0 * (r.ok + r.interpolated) as f64 / r.frames as f64
                    )
                } else {
                    "—".into()
                },
                r.noise_floor_m.map(human_length).unwrap_or_default(),
            ]
        })
        .collect();
    page.table(
        &[
            "video",
            "gait",
            "frames",
            "ok",
            "interpolated",
            "rejected",
            "missing",
            "coverage",
            "noise floor",
        ],
        &rows,
    );
    for r in e.runs {
        if let Some(p) = &r.problem {
            page.warning(&format!("{}: {p}", r.video));
        }
        if !r.non_ok.is_empty() {
            let groups: Vec<String> = r
                .non_ok
                .iter()
                .map(|(reason, frames)| {
                    format!(
                        "{reason}: frame{} {}",
                        if frames.len() == 1 { "" } else { "s" },
                        ranges(frames)
                    )
                })
                .collect();
            page.para(&format!("{} — {}.", r.video, groups.join("; ")));
        }
    }
    let qa: Vec<(PathBuf, String)> = e
        .runs
        .iter()
        .filter_map(|r| {
            r.qa_still.clone().map(|p| {
                (
                    p,
                    format!("{}: QA frame, tracked path and pose (green)", r.name),
                )
            })
        })
        .collect();
    if !qa.is_empty() {
        page.images(&qa)?;
    }

    // 2. Paths measured against simulated.
    page.heading("2. Measured against simulated");
    page.para(&format!(
        "Each run in its colour: measured solid, the baseline model dashed with its body outlined every second{}.",
        if e.after_label.is_some() {
            format!(", the model {after_label} dashed black")
        } else {
            String::new()
        }
    ));
    let mut k = 0;
    for r in e.runs {
        if r.before.is_none() {
            continue;
        }
        let mut figs = Vec::new();
        if let Some(f) = path_figure(r, k, &after_label) {
            figs.push((
                write_half_figure(dir, &format!("{}.path", r.name), &f)?,
                f.title,
            ));
        }
        if let Some(f) = heading_figure(r, k, &after_label) {
            figs.push((
                write_half_figure(dir, &format!("{}.heading", r.name), &f)?,
                f.title,
            ));
        }
        page.images(&figs)?;
        k += 1;
    }

    // 3. Where the baseline model fails, per gait.
    page.heading("3. Where the model fails");
    let ms: Vec<RunMetrics> = e
        .runs
        .iter()
        .filter_map(|r| r.before.as_ref().map(|c| c.metrics.clone()))
        .collect();
    page.para("The baseline model (the run's model file, its water drag fitted over all runs):");
    page.table(&METRIC_HEADER, &metrics_rows(&ms));
    where_it_fails(&mut page, &ms);

    // 4–5. The diagnosis and its error ladder.
    page.heading("4. Diagnosis");
    match e.diagnosis {
        Some(d) => {
            diagnosis_sections(&mut page, d, compared);
            page.heading("5. Error ladder");
            let names: Vec<String> = e
                .runs
                .iter()
                .filter(|r| r.before.is_some())
                .map(|r| r.name.clone())
                .collect();
            let png = ladder_figure(d, &names, dir)?;
            page.image(
                &png,
                "position error against model version, per run and in total",
            )?;
            if let Some(u) = &d.unexplained {
                page.warning(&format!(
                    "Not explained by the library: the final model still misses by {} ({:.0}× the tracking noise floor; {:.0} % of the baseline's mean-square error).",
                    human_length(u.position_rmse_m),
                    u.floor_ratio,
                    100.0 * u.share
                ));
            }
        }
        None => page.para(
            e.diagnosis_problem
                .as_deref()
                .unwrap_or("No diagnosis was run."),
        ),
    }

    // 6. The video with the models, before and after.
    page.heading("6. Before and after, on the video");
    page.para(&format!(
        "The last tracked frame of each run: tracked path and pose green, the baseline model red{}.",
        if e.after_label.is_some() {
            format!(", the model {after_label} cyan")
        } else {
            String::new()
        }
    ));
    let stills: Vec<(PathBuf, String)> = e
        .runs
        .iter()
        .filter_map(|r| {
            r.models_still
                .clone()
                .map(|p| (p, format!("{}: the models on the video", r.name)))
        })
        .collect();
    if !stills.is_empty() {
        page.images(&stills)?;
    }
    page.write(dir, json)?;
    Ok(dir.join("report.html"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn frames_are_listed_as_ranges() {
        assert_eq!(super::ranges(&[3, 4, 5, 9, 11, 12]), "3–5, 9, 11–12");
        assert_eq!(super::ranges(&[7]), "7");
        assert_eq!(super::ranges(&[]), "");
    }
}
