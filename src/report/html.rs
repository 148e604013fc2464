//! Figures like the paper's Figures 3–5 (measured solid, simulated dashed; PNG and SVG) and the
//! report: one self-contained HTML page (figures embedded as data URIs, opens offline) with
//! Markdown and JSON summaries beside it.

use crate::estimate::metrics::Comparison;
use crate::output::{atomic_write_str, WriteError};
use crate::report::figure::{save, Figure, Series};
use crate::report::ReportError;
use base64::Engine;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

const MEASURED: RGBColor = RGBColor(20, 60, 200);
const SIMULATED: RGBColor = RGBColor(210, 60, 20);
const THIRD: RGBColor = RGBColor(30, 150, 60);

/// The simulated body every second, in `color` (thin, under the paths).
pub fn outlines_of(c: &Comparison, color: RGBColor) -> Vec<crate::report::figure::Outline> {
    c.simulated_outlines
        .iter()
        .map(|(_, poly)| crate::report::figure::Outline {
            points: poly.iter().map(|p| (p[0], p[1])).collect(),
            color,
        })
        .collect()
}

/// The four figures of one run: (file stem, title).
pub fn run_figures(c: &Comparison) -> Vec<(String, Figure)> {
    let name = c.metrics.name.clone();
    let meas_path: Vec<(f64, f64)> = c.series.iter().map(|s| (s.1[0], s.1[1])).collect();
    let sim_path: Vec<(f64, f64)> = c.simulated_path.iter().map(|s| (s.1[0], s.1[1])).collect();
    let path = Figure {
        title: format!("{name}: path in the pool plane (body outline every 1 s)"),
        x_label: "x [m]".into(),
        y_label: "y [m]".into(),
        series: vec![
            Series {
                label: "measured".into(),
                points: meas_path,
                color: MEASURED,
                dashed: false,
            },
            Series {
                label: "simulated".into(),
                points: sim_path,
                color: SIMULATED,
                dashed: true,
            },
        ],
        equal_axes: true,
        outlines: outlines_of(c, SIMULATED),
    };
    let heading = Figure {
        title: format!("{name}: heading"),
        x_label: "t [s]".into(),
        y_label: "θ [rad]".into(),
        series: vec![
            Series {
                label: "measured".into(),
                points: c.series.iter().map(|s| (s.0, s.1[2])).collect(),
                color: MEASURED,
                dashed: false,
            },
            Series {
                label: "simulated".into(),
                points: c.series.iter().map(|s| (s.0, s.2[2])).collect(),
                color: SIMULATED,
                dashed: true,
            },
        ],
        equal_axes: false,
        outlines: Vec::new(),
    };
    let position = Figure {
        title: format!("{name}: position"),
        x_label: "t [s]".into(),
        y_label: "x, y [m]".into(),
        series: vec![
            Series {
                label: "x measured".into(),
                points: c.series.iter().map(|s| (s.0, s.1[0])).collect(),
                color: MEASURED,
                dashed: false,
            },
            Series {
                label: "x simulated".into(),
                points: c.series.iter().map(|s| (s.0, s.2[0])).collect(),
                color: MEASURED,
                dashed: true,
            },
            Series {
                label: "y measured".into(),
                points: c.series.iter().map(|s| (s.0, s.1[1])).collect(),
                color: SIMULATED,
                dashed: false,
            },
            Series {
                label: "y simulated".into(),
                points: c.series.iter().map(|s| (s.0, s.2[1])).collect(),
                color: SIMULATED,
                dashed: true,
            },
        ],
        equal_axes: false,
        outlines: Vec::new(),
    };
    let residuals = Figure {
        title: format!("{name}: residuals (measured − simulated)"),
        x_label: "t [s]".into(),
        y_label: "[m], heading [rad]".into(),
        series: vec![
            Series {
                label: "along-track [m]".into(),
                points: c.residuals.iter().map(|r| (r.t, r.along_m)).collect(),
                color: MEASURED,
                dashed: false,
            },
            Series {
                label: "cross-track [m]".into(),
                points: c.residuals.iter().map(|r| (r.t, r.cross_m)).collect(),
                color: SIMULATED,
                dashed: false,
            },
            Series {
                label: "heading [rad]".into(),
                points: c.residuals.iter().map(|r| (r.t, r.heading_rad)).collect(),
                color: THIRD,
                dashed: false,
            },
        ],
        equal_axes: false,
        outlines: Vec::new(),
    };
    let mut figs = vec![
        (format!("{name}.path"), path),
        (format!("{name}.heading"), heading),
        (format!("{name}.position"), position),
        (format!("{name}.residuals"), residuals),
    ];
    // Joint angles: measured (solid) against commanded (dashed) and the model's (dotted
    // colour of the third series), one colour per joint, each joint offset by 1 rad so the
    // curves do not overlap.
    if let Some(first) = c.joints.first() {
        let mut series = Vec::new();
        for j in 0..first.1.len() {
            let off = -(j as f64);
            let color = crate::report::figure::colour(j);
            series.push(Series {
                label: format!("φ{} measured (−{j} rad)", j + 1),
                points: c.joints.iter().map(|s| (s.0, s.1[j] + off)).collect(),
                color,
                dashed: false,
            });
            series.push(Series {
                label: format!("φ{} commanded", j + 1),
                points: c.joints.iter().map(|s| (s.0, s.2[j] + off)).collect(),
                color,
                dashed: true,
            });
            if c.joints.iter().any(|s| (s.3[j] - s.2[j]).abs() > 1e-9) {
                series.push(Series {
                    label: format!("φ{} model", j + 1),
                    points: c.joints.iter().map(|s| (s.0, s.3[j] + off)).collect(),
                    color: THIRD,
                    dashed: true,
                });
            }
        }
        figs.push((
            format!("{name}.joints"),
            Figure {
                title: format!("{name}: joint angles, measured against commanded"),
                x_label: "t [s]".into(),
                y_label: "φ [rad], joint j offset by −(j−1) rad".into(),
                series,
                equal_axes: false,
                outlines: Vec::new(),
            },
        ));
    }
    figs
}

/// Write a figure as PNG and SVG in `dir`; returns the PNG's path.
pub fn write_figure(dir: &Path, stem: &str, fig: &Figure) -> Result<PathBuf, ReportError> {
    write_figure_sized(dir, stem, fig, (900, 650))
}

/// [`write_figure`] for a figure shown at half the page's width (two to a row): smaller, so
/// that its text stays readable.
pub fn write_half_figure(dir: &Path, stem: &str, fig: &Figure) -> Result<PathBuf, ReportError> {
    write_figure_sized(dir, stem, fig, (640, 500))
}

fn write_figure_sized(
    dir: &Path,
    stem: &str,
    fig: &Figure,
    size: (u32, u32),
) -> Result<PathBuf, ReportError> {
    let png = dir.join(format!("{stem}.png"));
    save(fig, &png, size)?;
    save(fig, &dir.join(format!("{stem}.svg")), size)?;
    Ok(png)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn figure_html(png: &Path, alt: &str) -> Result<String, ReportError> {
    let bytes = std::fs::read(png).map_err(|source| ReportError::Read {
        path: png.to_path_buf(),
        source,
    })?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
    Ok(format!(
        "<figure><img alt=\"{}\" src=\"data:image/png;base64,{b64}\"><figcaption>{}</figcaption></figure>\n",
        escape(alt),
        escape(alt)
    ))
}

fn markdown_image(png: &Path, alt: &str) -> String {
    let name = png
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    format!("![{alt}]({name})\n\n")
}

/// A report page under construction.
#[derive(Default)]
pub struct Page {
    pub title: String,
    html: String,
    md: String,
}

impl Page {
    pub fn new(title: &str) -> Page {
        Page {
            title: title.into(),
            html: String::new(),
            md: format!("# {title}\n\n"),
        }
    }
    pub fn heading(&mut self, text: &str) {
        self.html.push_str(&format!("<h2>{}</h2>\n", escape(text)));
        self.md.push_str(&format!("## {text}\n\n"));
    }
    pub fn para(&mut self, text: &str) {
        self.html.push_str(&format!("<p>{}</p>\n", escape(text)));
        self.md.push_str(&format!("{text}\n\n"));
    }
    pub fn warning(&mut self, text: &str) {
        self.html
            .push_str(&format!("<p class=\"warn\">⚠ {}</p>\n", escape(text)));
        self.md.push_str(&format!("> **Warning:** {text}\n\n"));
    }
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        self.html.push_str("<div class=\"table\"><table><tr>");
        for h in header {
            self.html.push_str(&format!("<th>{}</th>", escape(h)));
        }
        self.html.push_str("</tr>\n");
        self.md.push_str(&format!(
            "| {} |\n|{}|\n",
            header.join(" | "),
            vec!["---"; header.len()].join("|")
        ));
        for r in rows {
            self.html.push_str("<tr>");
            for c in r {
                self.html.push_str(&format!("<td>{}</td>", escape(c)));
            }
            self.html.push_str("</tr>\n");
            self.md.push_str(&format!("| {} |\n", r.join(" | ")));
        }
        self.html.push_str("</table></div>\n");
        self.md.push('\n');
    }
    /// Embed a PNG (as a data URI) and link it from the Markdown.
    pub fn image(&mut self, png: &Path, alt: &str) -> Result<(), ReportError> {
        let fig = figure_html(png, alt)?;
        self.html.push_str(&fig);
        self.md.push_str(&markdown_image(png, alt));
        Ok(())
    }
    /// Embed PNGs side by side (two to a row on a wide page; they wrap on a narrow one).
    pub fn images(&mut self, figures: &[(PathBuf, String)]) -> Result<(), ReportError> {
        self.html.push_str("<div class=\"row\">\n");
        for (png, alt) in figures {
            let fig = figure_html(png, alt)?;
            self.html.push_str(&fig);
            self.md.push_str(&markdown_image(png, alt));
        }
        self.html.push_str("</div>\n");
        Ok(())
    }
    /// Write `report.html`, `report.md` and `report.json` into `dir`.
    pub fn write(&self, dir: &Path, json: &serde_json::Value) -> Result<(), WriteError> {
        let html = format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n<style>\nbody{{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}}\ntable{{border-collapse:collapse;margin:1em 0;max-width:100%}}td,th{{border:1px solid #bbb;padding:3px 6px;text-align:right;overflow-wrap:break-word;font-size:85%}}\nth{{background:#eee}}img{{max-width:100%;height:auto}}p{{overflow-wrap:anywhere}}.warn{{color:#a40;font-weight:bold}}figure{{margin:1em 0}}figcaption{{font-size:90%;color:#555}}\n.row{{display:flex;flex-wrap:wrap;gap:1em}}.table{{overflow-x:auto;max-width:100%}}.row figure{{flex:1 1 45%;min-width:280px;margin:0}}\n</style></head><body>\n<h1>{t}</h1>\n{body}\n<script>\n// Marks the page once every figure has decoded (used by the report test).\nwindow.addEventListener('load',function(){{var im=document.images,ok=0;for(var i=0;i<im.length;i++){{if(im[i].complete&&im[i].naturalWidth>0)ok++;}}document.body.setAttribute('data-images-decoded',ok+'/'+im.length);\n// And counts what sticks out: the page wider than the window, or an element out of its parent\n// (a table wider than the page scrolls in its own box instead, and that is not counted).\nvar out=0,w=document.documentElement.clientWidth,el=document.body.getElementsByTagName('*');if(document.documentElement.scrollWidth>w+1)out++;for(var j=0;j<el.length;j++){{if(el[j].closest('div.table')&&!el[j].classList.contains('table'))continue;var r=el[j].getBoundingClientRect(),p=el[j].parentElement.getBoundingClientRect();if(r.width>0&&(r.right>p.right+1||r.left<p.left-1))out++;}}document.body.setAttribute('data-overflowing',String(out));}});\n</script>\n</body></html>\n",
            t = escape(&self.title),
            body = self.html
        );
        atomic_write_str(&dir.join("report.html"), &html)?;
        atomic_write_str(&dir.join("report.md"), &self.md)?;
        let text = serde_json::to_string_pretty(json).unwrap_or_else(|_| "{}".into());
        atomic_write_str(&dir.join("report.json"), &text)?;
        Ok(())
    }
}
