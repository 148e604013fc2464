//! The track CSV, `<stem>.track.csv`: its columns, its writer (`process`) and its reader
//! (every job that compares), in one place. One row per frame:
//! `frame,t,x,y,theta,u,v,area,status,axis_length` — frame number in the file, t \[s\] (the
//! repaired capture time), centroid x, y \[m\] and heading θ \[rad\] in the pool, the centroid's
//! pixel u, v \[px\], silhouette area \[m²\], status (`ok`, `interpolated`, `missing`,
//! `rejected`), the silhouette's equivalent length \[m\] (`axis_length`, added last: readers
//! of the first nine go on working).

use crate::output::{atomic_write, WriteError};
use crate::vision::calib::Calibration;
use crate::vision::track::{Status, Track};
use nalgebra::Vector2;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A track or posture CSV that cannot be read: the file, and the line with what is wrong.
#[derive(Debug, Error)]
pub enum CsvError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: line {line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: u64,
        message: String,
    },
}

/// The track CSV's columns (`axis_length` last, added after the others: readers of the first
/// nine go on working).
pub const TRACK_HEADER: [&str; 10] = [
    "frame",
    "t",
    "x",
    "y",
    "theta",
    "u",
    "v",
    "area",
    "status",
    "axis_length",
];

/// Write the track CSV: positions and headings to 1e-6, pixels to 1e-3, areas to 1e-7,
/// lengths to 1e-5 (SI units; an empty field where a row has no value).
pub fn write_track_csv(path: &Path, track: &Track, calib: &Calibration) -> Result<(), WriteError> {
    atomic_write(path, |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        wr.write_record(TRACK_HEADER)?;
        for r in &track.rows {
            let f =
                |v: Option<f64>, prec: usize| v.map(|x| format!("{x:.prec$}")).unwrap_or_default();
            let uv = r
                .pose
                .map(|p| calib.pixel_from_pool(Vector2::new(p[0], p[1])));
            wr.write_record([
                r.frame.to_string(),
                format!("{:.6}", r.t),
                f(r.pose.map(|p| p[0]), 6),
                f(r.pose.map(|p| p[1]), 6),
                f(r.pose.map(|p| p[2]), 6),
                f(uv.map(|p| p.x), 3),
                f(uv.map(|p| p.y), 3),
                f(r.area, 7),
                r.status.as_str().to_string(),
                f(r.axis_length, 5),
            ])?;
        }
        wr.flush()?;
        Ok(())
    })
}

/// One measured row that has a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    pub frame: usize,
    /// \[s\]
    pub t: f64,
    /// Centroid \[m\] and heading \[rad\].
    pub pose: [f64; 3],
    pub status: Status,
    /// The measured silhouette (area and equivalent length), when the track has both columns
    /// and the row measured them (ok rows).
    pub silhouette: Option<Silhouette>,
}

/// What a silhouette measures besides its pose: its area \[m²\] and its equivalent length
/// along the principal axis, √(12 λ₁/A) \[m\] ([`crate::geometry::Moments::axis_length`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Silhouette {
    pub area_m2: f64,
    pub axis_length_m: f64,
}

impl Silhouette {
    pub fn of(m: &crate::geometry::Moments) -> Silhouette {
        Silhouette {
            area_m2: m.area,
            axis_length_m: m.axis_length(),
        }
    }
}

/// A measured track as read from its CSV.
#[derive(Debug, Clone)]
pub struct MeasuredTrack {
    pub path: PathBuf,
    /// Every row with a pose (ok and interpolated).
    pub fixes: Vec<Fix>,
    pub rows: usize,
}

impl MeasuredTrack {
    /// Read a track CSV (`frame,t,x,y,theta,u,v,area,status[,axis_length]`; the silhouette
    /// columns `area` and `axis_length` are read into [`Fix::silhouette`] when both are there).
    pub fn read(path: &Path) -> Result<MeasuredTrack, CsvError> {
        let (rdr, headers) = open_csv(path)?;
        Self::from_csv(rdr, headers, path)
    }

    /// Parse a track CSV's bytes; `path` is only used in messages.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<MeasuredTrack, CsvError> {
        let mut rdr = csv::Reader::from_reader(bytes);
        let headers = rdr
            .headers()
            .map_err(|e| line_error(path, 1, e.to_string()))?
            .clone();
        Self::from_csv(rdr, headers, path)
    }

    fn from_csv<R: std::io::Read>(
        mut rdr: csv::Reader<R>,
        headers: csv::StringRecord,
        path: &Path,
    ) -> Result<MeasuredTrack, CsvError> {
        let err = |line: u64, message: String| line_error(path, line, message);
        let want = ["frame", "t", "x", "y", "theta", "u", "v", "area", "status"];
        if headers.iter().take(want.len()).collect::<Vec<_>>() != want {
            return Err(err(
                1,
                format!(
                    "not a track: the header must start with `{}`",
                    want.join(",")
                ),
            ));
        }
        let axis_col = headers.iter().position(|h| h == "axis_length");
        use crate::limits::{MAX_CSV_ROWS, MAX_DURATION_S, MAX_POSITION_M};
        let mut fixes = Vec::new();
        let mut lines = Vec::new(); // the line of each fix, for messages
        let mut rows = 0;
        let mut last: Option<(usize, f64)> = None; // frame and time of the previous row
        for (i, rec) in rdr.records().enumerate() {
            let line = i as u64 + 2;
            let rec = rec.map_err(|e| err(line, e.to_string()))?;
            rows += 1;
            if rows > MAX_CSV_ROWS {
                return Err(err(line, format!("more than {MAX_CSV_ROWS} rows")));
            }
            let num = |k: usize| -> Result<Option<f64>, CsvError> {
                let f = rec.get(k).unwrap_or("");
                if f.is_empty() {
                    return Ok(None);
                }
                let v = f
                    .parse::<f64>()
                    .map_err(|_| err(line, format!("`{}` = `{f}` is not a number", want[k])))?;
                if !v.is_finite() {
                    return Err(err(
                        line,
                        format!("`{}` = {f} is not a finite number", want[k]),
                    ));
                }
                Ok(Some(v))
            };
            let status = parse_status(rec.get(8).unwrap_or("")).ok_or_else(|| {
                err(
                    line,
                    format!("unknown status `{}`", rec.get(8).unwrap_or("")),
                )
            })?;
            let frame_field = rec.get(0).unwrap_or("");
            let frame: usize = frame_field.parse().map_err(|_| {
                err(
                    line,
                    format!("`frame` = `{frame_field}` is not a frame number (0, 1, 2, …)"),
                )
            })?;
            let t = num(1)?
                .ok_or_else(|| err(line, "`t` is empty: every row needs its time".into()))?;
            if t < 0.0 {
                return Err(err(
                    line,
                    format!(
                        "`t` = {t} s is negative: a track's times count from the video's start"
                    ),
                ));
            }
            if t > MAX_DURATION_S {
                return Err(err(
                    line,
                    format!(
                        "`t` = {t} s: a track may span at most {MAX_DURATION_S} s (is t in s?)"
                    ),
                ));
            }
            if let Some((f0, t0)) = last {
                if frame <= f0 || t <= t0 {
                    return Err(err(
                        line,
                        format!(
                            "frame {frame} at t = {t} s does not follow frame {f0} at t = {t0} s: rows must be sorted by frame and time, each once"
                        ),
                    ));
                }
            }
            last = Some((frame, t));
            if let (Some(x), Some(y), Some(th)) = (num(2)?, num(3)?, num(4)?) {
                for (name, v) in [("x", x), ("y", y)] {
                    if v.abs() > MAX_POSITION_M {
                        return Err(err(
                            line,
                            format!("`{name}` = {v} m is beyond ±{MAX_POSITION_M} m (is it in m?)"),
                        ));
                    }
                }
                if th.abs() > 1e4 {
                    return Err(err(line, format!("`theta` = {th} rad is not a heading")));
                }
                if matches!(status, Status::Ok | Status::Interpolated) {
                    let silhouette = match (status, num(7)?, axis_col) {
                        (Status::Ok, Some(area), Some(k)) => {
                            let f = rec.get(k).unwrap_or("");
                            let length = f.parse::<f64>().ok().filter(|v| v.is_finite());
                            if !f.is_empty() && length.is_none_or(|l| l <= 0.0) {
                                return Err(err(
                                    line,
                                    format!("`axis_length` = `{f}` is not a positive length in m"),
                                ));
                            }
                            if area <= 0.0 {
                                return Err(err(
                                    line,
                                    format!("`area` = {area} m² is not a positive area"),
                                ));
                            }
                            length.map(|l| Silhouette {
                                area_m2: area,
                                axis_length_m: l,
                            })
                        }
                        _ => None,
                    };
                    fixes.push(Fix {
                        frame,
                        t,
                        pose: [x, y, th],
                        status,
                        silhouette,
                    });
                    lines.push(line);
                }
            }
        }
        check_speeds(&fixes, &lines, path)?;
        Ok(MeasuredTrack {
            path: path.to_path_buf(),
            fixes,
            rows,
        })
    }
}

/// A track row's `status`.
fn parse_status(field: &str) -> Option<Status> {
    match field {
        "ok" => Some(Status::Ok),
        "interpolated" => Some(Status::Interpolated),
        "missing" => Some(Status::Missing),
        "rejected" => Some(Status::Rejected),
        _ => None,
    }
}

/// A fix metres from its neighbours within a frame is a glitch that would dominate any fit:
/// refuse it by name (`lines`: each fix's line) rather than fit it.
fn check_speeds(fixes: &[Fix], lines: &[u64], path: &Path) -> Result<(), CsvError> {
    use crate::limits::MAX_TRACK_SPEED_M_S;
    for k in 1..fixes.len() {
        let (a, b) = (&fixes[k - 1], &fixes[k]);
        let d = ((b.pose[0] - a.pose[0]).powi(2) + (b.pose[1] - a.pose[1]).powi(2)).sqrt();
        let v = d / (b.t - a.t);
        if v > MAX_TRACK_SPEED_M_S {
            return Err(line_error(
                path,
                lines[k],
                format!(
                    "the fix at ({:.3}, {:.3}) m is {d:.3} m from the one on line {} ({:.3} s earlier): {v:.1} m/s, faster than any robot eel (> {MAX_TRACK_SPEED_M_S} m/s); mark the glitch `rejected` or fix it",
                    b.pose[0], b.pose[1], lines[k - 1], b.t - a.t
                ),
            ));
        }
    }
    Ok(())
}

/// An error on `line` of the CSV `path`.
pub(crate) fn line_error(path: &Path, line: u64, message: String) -> CsvError {
    CsvError::Line {
        path: path.to_path_buf(),
        line,
        message,
    }
}

/// A CSV reader over `path` and its header row.
pub(crate) fn open_csv(
    path: &Path,
) -> Result<(csv::Reader<std::fs::File>, csv::StringRecord), CsvError> {
    let file = std::fs::File::open(path).map_err(|e| CsvError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let mut rdr = csv::Reader::from_reader(file);
    let headers = rdr
        .headers()
        .map_err(|e| line_error(path, 1, e.to_string()))?
        .clone();
    Ok((rdr, headers))
}
