//! The posture CSV, `<stem>.posture.csv` beside a track: its writer (`process`) and its
//! reader (the runs that compare joint angles), in one place. One row per frame:
//! `frame,t,phi1..phi{N−1},length,area,status,residual` — joint angles head to tail \[rad\],
//! the fitted chain's length \[m\] and the silhouette's area \[m²\], the posture's status, and
//! the fit's RMS residual \[m\].

use super::track_csv::{line_error, open_csv, CsvError};
use crate::output::{atomic_write, WriteError};
use crate::vision::posture_track::PostureRow;
use std::path::Path;

/// Write the posture CSV of a body with `n_joints` joints: angles to 1e-6 rad, lengths and
/// residuals to 1e-5 m, areas to 1e-7 m².
pub fn write_posture_csv(
    path: &Path,
    rows: &[PostureRow],
    n_joints: usize,
) -> Result<(), WriteError> {
    atomic_write(path, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        let mut header = vec!["frame".to_string(), "t".to_string()];
        header.extend((1..=n_joints).map(|j| format!("phi{j}")));
        header.extend(["length", "area", "status", "residual"].map(String::from));
        wr.write_record(&header)?;
        for r in rows {
            let f =
                |v: Option<f64>, prec: usize| v.map(|x| format!("{x:.prec$}")).unwrap_or_default();
            let mut rec = vec![r.frame.to_string(), format!("{:.6}", r.t)];
            for j in 0..n_joints {
                rec.push(f(r.phi.as_ref().and_then(|p| p.get(j).copied()), 6));
            }
            rec.push(f(r.length, 5));
            rec.push(f(r.area, 7));
            rec.push(r.status.as_str().to_string());
            rec.push(f(r.residual, 5));
            wr.write_record(&rec)?;
        }
        wr.flush()?;
        Ok(())
    })
}

/// The rows of a posture CSV: frame, t \[s\], φ \[rad\] (when ok).
pub type PostureRows = Vec<(usize, f64, Option<Vec<f64>>)>;

/// Read a posture CSV (`frame,t,phi1..phi{N−1},length,area,status[,residual]`).
pub fn read_posture_csv(path: &Path, n_joints: usize) -> Result<PostureRows, CsvError> {
    let err = |line: u64, message: String| line_error(path, line, message);
    let (mut rdr, headers) = open_csv(path)?;
    let mut want: Vec<String> = vec!["frame".into(), "t".into()];
    want.extend((1..=n_joints).map(|j| format!("phi{j}")));
    want.extend(["length", "area", "status"].map(String::from));
    if headers.iter().take(want.len()).collect::<Vec<_>>() != want {
        return Err(err(
            1,
            format!(
                "not a posture of a {}-joint body: the header must start with `{}`",
                n_joints,
                want.join(",")
            ),
        ));
    }
    let status_col = 2 + n_joints + 2;
    let mut out = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let line = i as u64 + 2;
        let rec = rec.map_err(|e| err(line, e.to_string()))?;
        let frame: usize = rec
            .get(0)
            .unwrap_or("")
            .parse()
            .map_err(|_| err(line, "no frame number".into()))?;
        let t: f64 = rec
            .get(1)
            .unwrap_or("")
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| err(line, "no time".into()))?;
        let ok = match rec.get(status_col).unwrap_or("") {
            "ok" => true,
            "interpolated" | "missing" | "rejected" => false,
            other => return Err(err(line, format!("unknown status `{other}`"))),
        };
        let phi = if ok {
            let mut v = Vec::with_capacity(n_joints);
            for j in 0..n_joints {
                let f = rec.get(2 + j).unwrap_or("");
                let x: f64 = f
                    .parse()
                    .map_err(|_| err(line, format!("`{}` = `{f}` is not a number", want[2 + j])))?;
                if !x.is_finite() || x.abs() > std::f64::consts::PI {
                    return Err(err(
                        line,
                        format!(
                            "`{}` = {x} is not a joint angle in [−π, π] rad",
                            want[2 + j]
                        ),
                    ));
                }
                v.push(x);
            }
            Some(v)
        } else {
            None
        };
        out.push((frame, t, phi));
    }
    Ok(out)
}
