//! A run: a measured track plus its run description (the gait the ground station commanded,
//! optionally a model file).
//!
//! Run description `<stem>.run.toml` (or `run.toml`) beside the video/track:
//! ```toml
//! [gait]
//! name = "forward"        # forward | backward | circular | turn_in_place | sideways | replay
//! amplitude = 0.5236      # rad
//! omega = 3.1416          # rad/s
//! phase = 1.0472          # rad
//! offset = 0.0            # rad
//! duration = 20.0         # s
//! # commands = "commands.csv"   # with name = "replay": t,phi1..phi4 (rad, head to tail)
//! [model]
//! # file = "reel2.toml"
//! ```
//! Omitted gait values take the paper's for that gait; relative paths are relative to the run
//! file. Unknown keys are refused.

use crate::dynamics::body::Body;
use crate::dynamics::gait::{Gait, GaitKind, Replay, Wave};
use crate::vision::track::Status;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RunError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: line {line}: {message}", path.display())]
    Track {
        path: PathBuf,
        line: u64,
        message: String,
    },
    #[error("no run description for {}; looked for {}. Pass --run FILE or write one (see `eeltrack compare --help`)", track.display(), tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NotFound { track: PathBuf, tried: Vec<PathBuf> },
    #[error(transparent)]
    Dynamics(#[from] crate::dynamics::DynError),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    pub gait: GaitSpec,
    #[serde(default)]
    pub model: ModelSpec,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitSpec {
    pub name: String,
    pub amplitude: Option<f64>,
    pub omega: Option<f64>,
    pub phase: Option<f64>,
    pub offset: Option<f64>,
    pub duration: Option<f64>,
    pub commands: Option<PathBuf>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub file: Option<PathBuf>,
}

/// One measured row that has a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    pub frame: usize,
    /// [s]
    pub t: f64,
    /// Centroid [m] and heading [rad].
    pub pose: [f64; 3],
    pub status: Status,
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
    /// The rows measured directly (status ok).
    pub fn ok(&self) -> impl Iterator<Item = &Fix> {
        self.fixes.iter().filter(|f| f.status == Status::Ok)
    }

    /// Read a track CSV (`frame,t,x,y,theta,u,v,area,status`).
    pub fn read(path: &Path) -> Result<MeasuredTrack, RunError> {
        let file = std::fs::File::open(path).map_err(|e| RunError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let err = |line: u64, message: String| RunError::Track {
            path: path.to_path_buf(),
            line,
            message,
        };
        let mut rdr = csv::Reader::from_reader(file);
        let headers = rdr.headers().map_err(|e| err(1, e.to_string()))?.clone();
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
        let mut fixes = Vec::new();
        let mut rows = 0;
        for (i, rec) in rdr.records().enumerate() {
            let line = i as u64 + 2;
            let rec = rec.map_err(|e| err(line, e.to_string()))?;
            rows += 1;
            let num = |k: usize| -> Result<Option<f64>, RunError> {
                let f = rec.get(k).unwrap_or("");
                if f.is_empty() {
                    return Ok(None);
                }
                f.parse::<f64>()
                    .map(Some)
                    .map_err(|_| err(line, format!("`{}` = `{f}` is not a number", want[k])))
            };
            let status = match rec.get(8).unwrap_or("") {
                "ok" => Status::Ok,
                "interpolated" => Status::Interpolated,
                "missing" => Status::Missing,
                "rejected" => Status::Rejected,
                other => return Err(err(line, format!("unknown status `{other}`"))),
            };
            let frame = num(0)?.ok_or_else(|| err(line, "no frame number".into()))? as usize;
            let t = num(1)?.ok_or_else(|| err(line, "no time".into()))?;
            if let (Some(x), Some(y), Some(th)) = (num(2)?, num(3)?, num(4)?) {
                if matches!(status, Status::Ok | Status::Interpolated) {
                    fixes.push(Fix {
                        frame,
                        t,
                        pose: [x, y, th],
                        status,
                    });
                }
            }
        }
        Ok(MeasuredTrack {
            path: path.to_path_buf(),
            fixes,
            rows,
        })
    }
}

/// A run ready to compare: measured track, commanded gait, model.
#[derive(Debug, Clone)]
pub struct Run {
    pub name: String,
    pub track: MeasuredTrack,
    pub run_file: PathBuf,
    pub gait_name: String,
    pub gait: Gait,
    pub body: Body,
    /// Effects named by the model file or the command line.
    pub effects: Vec<crate::dynamics::effects::catalog::EffectInstance>,
    pub model_label: String,
    /// The video the track came from, with its calibration, when its JSON sidecar says so.
    pub video: Option<(PathBuf, PathBuf)>,
    /// How much of the track lies past the end of a replayed command log and is left out of
    /// the comparison [s].
    pub clipped_s: f64,
}

/// The direction of travel a gait swims in, for the tracker's head/tail choice: head first
/// (forward, circular), tail first (backward), or no preference (the two-wave gaits, replays).
pub fn expected_travel(gait_name: &str) -> crate::vision::track::Travel {
    use crate::vision::track::Travel;
    match gait_name {
        "forward" | "circular" => Travel::HeadFirst,
        "backward" => Travel::TailFirst,
        _ => Travel::Unknown,
    }
}

/// The gait name of a run description, if it can be read.
pub fn gait_name_of(run_file: &Path) -> Option<String> {
    RunFile::load(run_file).ok().map(|f| f.gait.name)
}

/// `pool_run.track.csv` → `pool_run`.
pub fn run_stem(track: &Path) -> String {
    let name = track
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    for suffix in [".track.csv", ".csv", ".avi"] {
        if let Some(s) = name.strip_suffix(suffix) {
            return s.to_string();
        }
    }
    track
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or(name)
}

/// The body of a run description's model (the built-in `reel2` when it names none).
pub fn body_of_run(run_path: &Path) -> Result<Body, RunError> {
    let file = RunFile::load(run_path)?;
    let base = run_path.parent().unwrap_or(Path::new("."));
    let model = file.model.file.as_ref().map(|f| base.join(f));
    Ok(Body::load(model.as_deref())?)
}

/// Find the run description of a track or video: explicit, `<stem>.run.toml`, `run.toml`.
pub fn locate_run(track: &Path, explicit: Option<&Path>) -> Result<PathBuf, RunError> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    let dir = track.parent().unwrap_or(Path::new("."));
    let tried = vec![
        dir.join(format!("{}.run.toml", run_stem(track))),
        dir.join("run.toml"),
    ];
    tried
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or(RunError::NotFound {
            track: track.to_path_buf(),
            tried,
        })
}

impl RunFile {
    pub fn load(path: &Path) -> Result<RunFile, RunError> {
        let text = std::fs::read_to_string(path).map_err(|e| RunError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        toml::from_str(&text).map_err(|e| RunError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The gait on `body`'s joints.
    pub fn gait(&self, path: &Path, body: &Body) -> Result<(String, Gait), RunError> {
        let g = &self.gait;
        let base = path.parent().unwrap_or(Path::new("."));
        if g.name == "replay" {
            let Some(cmd) = &g.commands else {
                return Err(RunError::Parse {
                    path: path.to_path_buf(),
                    message: "gait `replay` needs `commands = \"FILE.csv\"`".into(),
                });
            };
            let replay = Replay::from_csv(&base.join(cmd), body.n_joints())?;
            return Ok((g.name.clone(), Gait::Replay(replay)));
        }
        let kind = GaitKind::parse(&g.name).map_err(|_| RunError::Parse {
            path: path.to_path_buf(),
            message: format!(
                "[gait] name: unknown gait `{}`; expected forward, backward, circular, turn_in_place, sideways or replay",
                g.name
            ),
        })?;
        let mut p = kind.paper_params();
        for (v, slot) in [
            (g.amplitude, &mut p.amplitude),
            (g.omega, &mut p.omega),
            (g.phase, &mut p.phase),
            (g.offset, &mut p.offset),
            (g.duration, &mut p.duration),
        ] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(RunError::Parse {
                        path: path.to_path_buf(),
                        message: "[gait]: every value must be a finite number".into(),
                    });
                }
                *slot = v;
            }
        }
        Ok((
            g.name.clone(),
            Gait::Wave(Wave::named(kind, p, body.n_joints())),
        ))
    }
}

impl Run {
    /// The run's model: its body and its effects.
    pub fn model(&self) -> super::model::Model {
        super::model::Model {
            body: self.body.clone(),
            effects: self.effects.clone(),
        }
    }

    /// Load a run from its track CSV; `run` and `model` override the lookups.
    pub fn load(track: &Path, run: Option<&Path>, model: Option<&Path>) -> Result<Run, RunError> {
        let track_data = MeasuredTrack::read(track)?;
        Run::with_track(track_data, run, model)
    }

    /// A run from a track already in memory (its `path` names where it is, or will be, written).
    pub fn with_track(
        track_data: MeasuredTrack,
        run: Option<&Path>,
        model: Option<&Path>,
    ) -> Result<Run, RunError> {
        let track = track_data.path.clone();
        let track = track.as_path();
        let run_path = locate_run(track, run)?;
        let file = RunFile::load(&run_path)?;
        let base = run_path.parent().unwrap_or(Path::new("."));
        let model_path = model
            .map(Path::to_path_buf)
            .or_else(|| file.model.file.as_ref().map(|f| base.join(f)));
        let body = Body::load(model_path.as_deref())?;
        let effects = match &model_path {
            Some(p) => crate::dynamics::effects::catalog::effects_from_model_file(p)?,
            None => Vec::new(),
        };
        let (gait_name, gait) = file.gait(&run_path, &body)?;
        // A replay ends where its log ends: the simulation never runs past the commands, so
        // the comparison stops there (a track may run a frame or two longer).
        let mut track_data = track_data;
        let mut clipped_s = 0.0;
        if let Gait::Replay(_) = &gait {
            let end = gait.duration();
            let last = track_data.fixes.last().map_or(0.0, |f| f.t);
            track_data.fixes.retain(|f| f.t <= end + 1e-9);
            clipped_s = (last - end).max(0.0);
        }
        // The video and calibration, from the track's sidecar (for the ghost overlay).
        let sidecar = track.with_extension("json");
        let video = std::fs::read_to_string(&sidecar)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|j| {
                let v = j["input"]["path"].as_str()?.to_string();
                let c = j["calibration"]["path"].as_str()?.to_string();
                Some((PathBuf::from(v), PathBuf::from(c)))
            });
        Ok(Run {
            name: run_stem(track),
            track: track_data,
            run_file: run_path,
            gait_name,
            gait,
            body,
            effects,
            model_label: crate::dynamics::body::model_label(model_path.as_deref()),
            video,
            clipped_s,
        })
    }
}
