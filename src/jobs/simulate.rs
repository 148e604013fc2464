//! `eeltrack simulate`'s outputs: the sampled path as CSV and its figure.

use crate::dynamics::SimResult;
use crate::output::{atomic_write, WriteError};
use crate::report::figure::{save, Figure, Series};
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

/// The path figure: the silhouette centroid (what the camera sees) and the middle link, equal
/// axes in m; PNG, or SVG by the extension.
pub fn write_path_figure(path: &Path, res: &SimResult, title: String) -> Result<(), ReportError> {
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
    };
    save(&fig, path, (900, 700))
}
