//! `eeltrack simulate`'s outputs: the sampled path as CSV and its figure.

use crate::dynamics::SimResult;
use crate::output::{atomic_write, WriteError};
use crate::report::figure::{colour, save, Figure, Outline, Series};
use crate::report::ReportError;
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

/// Write `t,x,y,theta,x_mid,y_mid,theta_mid,phi1..phi{N-1}` (s; m; rad), one row per sample:
/// t to the µs, the rest to 1e-9. One line buffer for the whole file (the start-up of a short
/// simulation is mostly this formatting).
pub fn write_samples(path: &Path, res: &SimResult, n_joints: usize) -> Result<(), WriteError> {
    atomic_write(path, |w| -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(w);
        let mut line = String::from("t,x,y,theta,x_mid,y_mid,theta_mid");
        for i in 1..=n_joints {
            let _ = write!(line, ",phi{i}");
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
        for s in &res.samples {
            line.clear();
            let _ = write!(line, "{:.6}", s.t);
            for v in s.obs.iter().chain(&s.mid).chain(&s.phi) {
                let _ = write!(line, ",{v:.9}");
            }
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
        w.flush()
    })
}

/// The paper's figures of a simulation: the path (silhouette centroid and middle link, the
/// body outlined every second; equal axes in m) at `path`, and beside it
/// `<stem>.heading.<ext>` (heading θ against time) and `<stem>.joints.<ext>` (each joint angle
/// against time); PNG, or SVG by the extension. Returns the files written.
pub fn write_path_figure(
    path: &Path,
    res: &SimResult,
    body: &crate::dynamics::Body,
    title: String,
) -> Result<Vec<std::path::PathBuf>, ReportError> {
    // The body every second (the samples nearest to t = 0, 1, 2, … s).
    let mut outlines = Vec::new();
    let mut next = res.samples.first().map_or(0.0, |s| s.t);
    for s in &res.samples {
        if s.t + 1e-9 >= next {
            outlines.push(Outline {
                points: crate::dynamics::observe::sample_outline(body, s)
                    .iter()
                    .map(|p| (p.x, p.y))
                    .collect(),
                color: RGBColor(110, 110, 110),
            });
            next += 1.0;
        }
    }
    let obs: Vec<(f64, f64)> = res.samples.iter().map(|s| (s.obs[0], s.obs[1])).collect();
    let mid: Vec<(f64, f64)> = res.samples.iter().map(|s| (s.mid[0], s.mid[1])).collect();
    let fig = Figure {
        title,
        x_label: "x [m]".into(),
        y_label: "y [m]".into(),
        series: vec![
            Series {
                label: "silhouette centroid (observed)".into(),
                points: obs,
                color: RGBColor(20, 60, 200),
                dashed: false,
            },
            Series {
                label: "middle link".into(),
                points: mid,
                color: RGBColor(200, 60, 20),
                dashed: true,
            },
        ],
        equal_axes: true,
        outlines,
    };
    save(&fig, path, (1000, 700))?;
    let heading = Figure::lines(
        "heading against time".into(),
        "t [s]",
        "θ [rad]",
        vec![Series {
            label: "heading θ (silhouette axis)".into(),
            points: res.samples.iter().map(|s| (s.t, s.obs[2])).collect(),
            color: RGBColor(20, 60, 200),
            dashed: false,
        }],
    );
    let n_joints = res.samples.first().map_or(0, |s| s.phi.len());
    let joints = Figure::lines(
        "joint angles against time (joint 1 at the head)".into(),
        "t [s]",
        "φ [rad]",
        (0..n_joints)
            .map(|j| Series {
                label: format!("φ{}", j + 1),
                points: res.samples.iter().map(|s| (s.t, s.phi[j])).collect(),
                color: colour(j),
                dashed: false,
            })
            .collect(),
    );
    let [hp, jp] = crate::names::plot_companions(path);
    save(&heading, &hp, (1000, 450))?;
    save(&joints, &jp, (1000, 450))?;
    Ok(vec![path.to_path_buf(), hp, jp])
}
