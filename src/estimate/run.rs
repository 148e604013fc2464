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
use crate::dynamics::gait::{Gait, Replay};
pub use crate::vision::posture_csv::{read_posture_csv, PostureRows};
use crate::vision::track::Status;
pub use crate::vision::track_csv::{Fix, MeasuredTrack, Silhouette};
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
    /// A track or posture CSV that cannot be read, with its line.
    #[error(transparent)]
    Csv(#[from] crate::vision::track_csv::CsvError),
    #[error("no run description for {}; looked for {}. Pass --run FILE or write one (see `eeltrack compare --help`)", track.display(), tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NotFound { track: PathBuf, tried: Vec<PathBuf> },
    #[error("{}: {source}", path.display())]
    Value {
        path: PathBuf,
        source: crate::limits::LimitError,
    },
    #[error(transparent)]
    Dynamics(#[from] crate::dynamics::DynError),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    pub gait: GaitSpec,
    #[serde(default)]
    pub model: ModelRef,
    #[serde(default)]
    pub sync: SyncSpec,
}

/// A run file's `[sync]`: how well the video's clock and the commands' clock agree.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyncSpec {
    /// The largest offset between the video's first frame and the gait's t = 0 \[s\]
    /// (default [`crate::vision::phase::DEFAULT_MAX_OFFSET_S`], 0.25 s): the joint angles are
    /// compared with the commands at lags within it (head or tail of a two-wave gait, the
    /// phase of a repaired clock). A bound of half the gait's period or more says the clock
    /// cannot decide.
    pub max_offset_s: Option<f64>,
}

impl SyncSpec {
    /// The bound in force \[s\].
    pub fn max_offset_s(&self) -> f64 {
        self.max_offset_s
            .unwrap_or(crate::vision::phase::DEFAULT_MAX_OFFSET_S)
    }
}

pub use crate::dynamics::gait::GaitSpec;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
/// A run file's `[model]`: the model file its simulation uses.
pub struct ModelRef {
    pub file: Option<PathBuf>,
}

impl MeasuredTrack {
    /// The rows measured directly (status ok).
    pub fn ok(&self) -> impl Iterator<Item = &Fix> {
        self.fixes.iter().filter(|f| f.status == Status::Ok)
    }

    /// Tracking noise floor of the ok fixes \[m\] (see [`super::noise::position_noise_floor`]).
    pub fn noise_floor(&self) -> f64 {
        super::noise::position_noise_floor(self.ok().map(|f| (f.frame, [f.pose[0], f.pose[1]])))
    }

    /// Whether `other` is the same measurement: the same ok frames at the same times, with
    /// positions that differ by under a tenth of the tracking noise floor (RMS; the smaller of
    /// the two tracks' floors, at least 0.1 mm). Two copies of one track, one nudged by a
    /// micrometre, are one experiment, not two; two trackings of one motion with their own
    /// noise differ by about the floor and stay two.
    pub fn same_measurement(&self, other: &MeasuredTrack) -> bool {
        let (a, b): (Vec<&Fix>, Vec<&Fix>) = (self.ok().collect(), other.ok().collect());
        if a.is_empty()
            || a.len() != b.len()
            || a.iter()
                .zip(&b)
                .any(|(p, q)| p.frame != q.frame || (p.t - q.t).abs() > 1e-6)
        {
            return false;
        }
        let ms = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p.pose[0] - q.pose[0]).powi(2) + (p.pose[1] - q.pose[1]).powi(2))
            .sum::<f64>()
            / a.len() as f64;
        let floor = self.noise_floor().min(other.noise_floor()).max(1e-4);
        ms.sqrt() <= 0.1 * floor
    }
}

/// A run's measured joint angles (`<stem>.posture.csv` beside its track), aligned with the
/// track's ok fixes: the observable that tells a servo that does not follow its commands
/// from a fluid model that is wrong.
#[derive(Debug, Clone)]
pub struct RunPosture {
    pub path: PathBuf,
    /// (index among the track's ok fixes, φ₁…φ_{N−1} head to tail \[rad\]) for every frame whose
    /// track row and posture row are both `ok`.
    pub fixes: Vec<(usize, Vec<f64>)>,
    /// Each joint's measurement noise, from second differences (the estimator of the track's
    /// noise floor) \[rad\].
    pub sigma_rad: Vec<f64>,
    /// Residual weight of each joint [m/rad]: the track's noise floor over the joint's noise,
    /// so that one noise σ of a joint weighs as one noise σ of the position.
    pub weight_m_per_rad: Vec<f64>,
}

/// Smallest joint-angle noise a weight assumes \[rad\] (0.1°: a perfect synthetic posture
/// must not outweigh everything else).
pub const MIN_JOINT_SIGMA_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;
/// Smallest position noise a weight assumes \[m\].
pub const MIN_POSITION_SIGMA_M: f64 = 1e-4;

/// A run ready to compare: measured track, commanded gait, model.
#[derive(Debug, Clone)]
pub struct Run {
    pub name: String,
    pub track: MeasuredTrack,
    pub run_file: PathBuf,
    pub gait_name: String,
    pub gait: Gait,
    /// The run's model: the model file's body and effects (and those the command line adds).
    pub model: crate::dynamics::model::Model,
    pub model_label: String,
    /// The video the track came from, with its calibration, when its JSON sidecar says so.
    pub video: Option<(PathBuf, PathBuf)>,
    /// How much of the track lies past the end of a replayed command log and is left out of
    /// the comparison \[s\].
    pub clipped_s: f64,
    /// Measured joint angles, when the track has a posture CSV beside it (`Run::load`).
    pub posture: Option<RunPosture>,
    /// The run description asks for the measured joint angles to be replayed
    /// (`[gait] joints = "measured"`; `Run::load` does it).
    pub measured_joints: bool,
    /// The body as the video measured it, from the track's sidecar (`body`), when `process`
    /// measured it.
    pub body_measured: Option<crate::vision::link_lengths::BodyMeasurement>,
    /// Every file this run was read from (track, run description, model, command log,
    /// posture): no output of a job may name one of them.
    pub inputs: Vec<PathBuf>,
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

pub use crate::names::run_stem;

/// A run description read once, with the model file it names (or the one that overrides
/// it) loaded: what every job that has a run description carries, so that neither file is
/// parsed twice (`crate::loads` counts). The gait is built from it on demand (a replay reads
/// its command log then).
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub path: PathBuf,
    pub file: RunFile,
    /// The model file used: the override, else the one the run description names; `None`:
    /// the built-in `reel2`.
    pub model_path: Option<PathBuf>,
    pub model: crate::dynamics::model::Model,
}

impl RunSpec {
    /// Read the run description at `path` and its model (`model` overrides the one it names).
    pub fn load(path: &Path, model: Option<&Path>) -> Result<RunSpec, RunError> {
        let file = RunFile::load(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let model_path = model
            .map(Path::to_path_buf)
            .or_else(|| file.model.file.as_ref().map(|f| base.join(f)));
        let model = crate::dynamics::model::Model::load(model_path.as_deref())?;
        Ok(RunSpec {
            path: path.to_path_buf(),
            file,
            model_path,
            model,
        })
    }

    /// The direction of travel its gait swims in ([`expected_travel`]).
    pub fn expected_travel(&self) -> crate::vision::track::Travel {
        expected_travel(&self.file.gait.name)
    }

    /// The gait's name and the gait on the model's joints.
    pub fn gait(&self) -> Result<(String, Gait), RunError> {
        self.file.gait(&self.path, &self.model.body)
    }

    /// The files the run description names (its model file, its command log), resolved beside
    /// it.
    pub fn named_files(&self) -> Vec<PathBuf> {
        let base = self.path.parent().unwrap_or(Path::new("."));
        self.file
            .model
            .file
            .iter()
            .chain(&self.file.gait.commands)
            .map(|f| base.join(f))
            .collect()
    }
}

/// Find the run description of a track or video: explicit, `<stem>.run.toml`, `run.toml`.
pub fn locate_run(track: &Path, explicit: Option<&Path>) -> Result<PathBuf, RunError> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    let dir = track.parent().unwrap_or(Path::new("."));
    let tried = vec![
        crate::names::beside(dir, &run_stem(track), crate::names::RUN_TOML),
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
        crate::loads::parsed(path);
        Self::from_toml(&text, path)
    }

    /// Parse a run description's text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<RunFile, RunError> {
        let file: RunFile = toml::from_str(text).map_err(|e| RunError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if let Some(v) = file.sync.max_offset_s {
            crate::limits::in_range(
                "[sync] max_offset_s [s]",
                v,
                0.0,
                crate::limits::MAX_DURATION_S,
            )
            .map_err(|source| RunError::Value {
                path: path.to_path_buf(),
                source,
            })?;
        }
        Ok(file)
    }

    /// The gait on `body`'s joints.
    pub fn gait(&self, path: &Path, body: &Body) -> Result<(String, Gait), RunError> {
        use crate::dynamics::gait::{GaitSpecError, SpecSource};
        let base = path.parent().unwrap_or(Path::new("."));
        match self.gait.build(base, body.n_joints(), SpecSource::RunFile) {
            Ok(g) => Ok((self.gait.name.clone(), g)),
            Err(GaitSpecError::Replay(e)) => Err(RunError::Dynamics(e)),
            Err(GaitSpecError::Value(source)) => Err(RunError::Value {
                path: path.to_path_buf(),
                source,
            }),
            Err(e) => Err(RunError::Parse {
                path: path.to_path_buf(),
                message: e.to_string(),
            }),
        }
    }
}

impl Run {
    /// Whether the run can be compared with a simulation: something tracked, over at least one
    /// period of its gait.
    pub fn check_comparable(&self) -> Result<(), crate::estimate::EstimateError> {
        use crate::estimate::EstimateError;
        let ok = self.track.ok().count();
        if ok == 0 {
            return Err(EstimateError::NothingTracked {
                track: self.track.path.clone(),
            });
        }
        let first = self.track.ok().next().map(|f| f.t).unwrap_or(0.0);
        let last = self.track.ok().last().map(|f| f.t).unwrap_or(0.0);
        let period = self.gait.period();
        if last - first < period {
            return Err(EstimateError::TooShort {
                track: self.track.path.clone(),
                covered_s: last - first,
                period_s: period,
                gait: self.gait_name.clone(),
            });
        }
        Ok(())
    }

    /// A copy of the run's model to fit or simulate (no servo held fixed).
    pub fn model(&self) -> super::model::Model {
        super::model::Model {
            servo_fixed: false,
            ..self.model.clone()
        }
    }

    /// Load a run from its track CSV, with the posture CSV beside it when there is one;
    /// `run` and `model` override the lookups.
    pub fn load(track: &Path, run: Option<&Path>, model: Option<&Path>) -> Result<Run, RunError> {
        let track_data = MeasuredTrack::read(track)?;
        let run_path = locate_run(track, run)?;
        Run::with_posture(track_data, &RunSpec::load(&run_path, model)?)
    }

    /// [`Run::load`] with the run description already read.
    pub fn load_with(track: &Path, spec: &RunSpec) -> Result<Run, RunError> {
        Run::with_posture(MeasuredTrack::read(track)?, spec)
    }

    /// A run of a track read from its CSV, with the posture CSV beside it when there is one.
    fn with_posture(track_data: MeasuredTrack, spec: &RunSpec) -> Result<Run, RunError> {
        let track = track_data.path.clone();
        let track = track.as_path();
        let mut r = Run::with_spec(track_data, spec)?;
        let posture = crate::names::posture_beside_track(track);
        if posture.is_file() {
            r.attach_posture(&posture)?;
            r.inputs.push(posture.clone());
        }
        if r.measured_joints {
            r.replay_measured_joints(&posture)?;
        }
        Ok(r)
    }

    /// Residuals this run contributes to a fit: 3 per ok fix, one per joint and ok posture.
    pub fn residual_len(&self) -> usize {
        3 * self.track.ok().count()
            + self
                .posture
                .as_ref()
                .map_or(0, |p| p.fixes.iter().map(|f| f.1.len()).sum())
    }

    /// Replace the gait by a replay of the measured joint angles (the posture CSV's ok rows,
    /// smoothed on knots a tenth of the gait's period apart, [`Replay::from_measured`]),
    /// from the track's time 0.
    pub fn replay_measured_joints(&mut self, posture: &Path) -> Result<(), RunError> {
        let err = |message: String| RunError::Parse {
            path: self.run_file.clone(),
            message,
        };
        if !posture.is_file() {
            return Err(err(format!(
                "[gait] joints = \"measured\" needs the posture {} (written by `eeltrack process`)",
                posture.display()
            )));
        }
        let rows = read_posture_csv(posture, self.model.body.n_joints())?;
        let ok: Vec<(f64, Vec<f64>)> = rows
            .iter()
            .filter_map(|(_, t, p)| Some((*t, p.clone()?)))
            .collect();
        let nj = self.model.body.n_joints();
        let t: Vec<f64> = ok.iter().map(|(t, _)| *t).collect();
        let cols: Vec<Vec<f64>> = (0..nj)
            .map(|j| ok.iter().map(|(_, p)| p[j]).collect())
            .collect();
        // The commanded gait's period: the joints follow it, whatever else they do.
        let period = self.gait.period();
        let replay = Replay::from_measured(posture, &t, &cols, period, 0.0).ok_or_else(|| {
            err(format!(
                "{}: too few ok postures (fewer than two stretches of four), or times that do not increase",
                posture.display()
            ))
        })?;
        self.gait = Gait::Replay(replay);
        self.gait_name = "measured joints".into();
        Ok(())
    }

    /// Read the posture CSV `path` and align it with the track (frames whose track row is ok).
    /// A posture of another number of joints than the run's body is an error.
    pub fn attach_posture(&mut self, path: &Path) -> Result<(), RunError> {
        let rows = read_posture_csv(path, self.model.body.n_joints())?;
        self.attach_posture_rows(path, rows)
    }

    /// [`Run::attach_posture`] from rows in memory (`path` names where they are, or will be,
    /// written).
    pub fn attach_posture_rows(&mut self, path: &Path, rows: PostureRows) -> Result<(), RunError> {
        if rows.len() != self.track.rows {
            return Err(RunError::Parse {
                path: path.to_path_buf(),
                message: format!(
                    "{} rows, but the track {} has {}: not the posture of this track; run `eeltrack process` again or remove it",
                    rows.len(),
                    self.track.path.display(),
                    self.track.rows
                ),
            });
        }
        let index: std::collections::HashMap<usize, usize> = self
            .track
            .ok()
            .enumerate()
            .map(|(i, f)| (f.frame, i))
            .collect();
        let fixes: Vec<(usize, Vec<f64>)> = rows
            .iter()
            .filter_map(|(frame, _, phi)| Some((*index.get(frame)?, phi.clone()?)))
            .collect();
        if fixes.len() < 8 {
            self.posture = None;
            return Ok(());
        }
        // Noise per joint from second differences of consecutive ok frames.
        let by_frame: std::collections::BTreeMap<usize, &Vec<f64>> = rows
            .iter()
            .filter_map(|(f, _, p)| Some((*f, p.as_ref()?)))
            .collect();
        let nj = self.model.body.n_joints();
        let mut sigma = Vec::with_capacity(nj);
        for j in 0..nj {
            let mut d2 = Vec::new();
            for (&f, p) in &by_frame {
                if let (Some(a), Some(b)) = (by_frame.get(&(f + 1)), by_frame.get(&(f + 2))) {
                    d2.push(b[j] - 2.0 * a[j] + p[j]);
                }
            }
            sigma.push(super::noise::second_difference_sigma(&mut d2).max(MIN_JOINT_SIGMA_RAD));
        }
        let floor = self.track.noise_floor().max(MIN_POSITION_SIGMA_M);
        self.posture = Some(RunPosture {
            path: path.to_path_buf(),
            fixes,
            weight_m_per_rad: sigma.iter().map(|s| floor / s).collect(),
            sigma_rad: sigma,
        });
        Ok(())
    }

    /// A run from a track already in memory (its `path` names where it is, or will be,
    /// written); `run` and `model` override the lookups.
    pub fn with_track(
        track_data: MeasuredTrack,
        run: Option<&Path>,
        model: Option<&Path>,
    ) -> Result<Run, RunError> {
        let run_path = locate_run(&track_data.path, run)?;
        Run::with_spec(track_data, &RunSpec::load(&run_path, model)?)
    }

    /// A run from a track already in memory and a run description already read.
    pub fn with_spec(track_data: MeasuredTrack, spec: &RunSpec) -> Result<Run, RunError> {
        let track = track_data.path.clone();
        let track = track.as_path();
        let run_path = spec.path.clone();
        let file = &spec.file;
        let model_path = spec.model_path.clone();
        let crate::dynamics::model::Model { body, effects, .. } = spec.model.clone();
        let (gait_name, gait) = spec.gait()?;
        let measured_joints = match file.gait.joints.as_deref() {
            None | Some("commanded") => false,
            Some("measured") => true,
            Some(other) => {
                return Err(RunError::Parse {
                    path: run_path.clone(),
                    message: format!(
                        "[gait] joints = \"{other}\": expected \"commanded\" or \"measured\""
                    ),
                })
            }
        };
        // A replay ends where its log ends: the simulation never runs past the commands, so
        // the comparison stops there (a track may run a frame or two longer).
        // A run file's `duration` is how long the gait was commanded: the same holds for it.
        let mut track_data = track_data;
        let mut clipped_s = 0.0;
        let run_err = |message: String| RunError::Parse {
            path: run_path.clone(),
            message,
        };
        if let Gait::Wave(w) = &gait {
            if w.params.omega == 0.0 {
                return Err(run_err(
                    "[gait] omega = 0: the joints never move, so there is no gait to compare a track with; give omega > 0 (rad/s; the paper's is π)".into(),
                ));
            }
        }
        let end = match (&gait, file.gait.duration) {
            (Gait::Replay(_), d) => Some(d.map_or(gait.duration(), |d| d.min(gait.duration()))),
            (Gait::Wave(_), d) => d,
        };
        if let (Some(d), Gait::Wave(_)) = (file.gait.duration, &gait) {
            let period = gait.period();
            if d < period {
                return Err(run_err(format!(
                    "[gait] duration = {d} s is shorter than one period of the gait ({period:.2} s): a comparison needs at least one period; give the time the gait was commanded, in s"
                )));
            }
        }
        if let Some(end) = end {
            let last = track_data.fixes.last().map_or(0.0, |f| f.t);
            let first_ok = track_data.ok().next().map(|f| f.t);
            track_data.fixes.retain(|f| f.t <= end + 1e-9);
            clipped_s = (last - end).max(0.0);
            if let (Some(t0), None) = (first_ok, track_data.ok().next()) {
                return Err(RunError::Parse {
                    path: track.to_path_buf(),
                    message: format!(
                        "the track's first tracked row is at t = {t0:.3} s, after the commanded gait ends ({end:.3} s, {}): its `t` must count from the start of the run (the video's first frame); subtract the offset",
                        if matches!(gait, Gait::Replay(_)) { "the command log's length" } else { "the run description's duration" }
                    ),
                });
            }
        }
        // The video and calibration, from the track's sidecar (for the ghost overlay).
        let sidecar = crate::names::sidecar_of_track(track);
        let read = crate::vision::sidecar::SidecarRead::read(&sidecar).unwrap_or_default();
        let video = read.video();
        let body_measured = read
            .body
            .filter(|m| m.link_lengths_m.len() == body.links.len());
        let mut inputs = vec![track.to_path_buf(), run_path.clone()];
        inputs.extend(model_path.clone());
        // The tracker's sidecar was read (the body, the video): no output may replace it.
        if sidecar.is_file() {
            inputs.push(sidecar.clone());
        }
        if let Gait::Replay(r) = &gait {
            inputs.push(r.source().to_path_buf());
        }
        Ok(Run {
            inputs,
            name: run_stem(track),
            track: track_data,
            run_file: run_path,
            gait_name,
            gait,
            model: crate::dynamics::model::Model {
                body,
                effects,
                servo_fixed: false,
            },
            model_label: crate::dynamics::body::model_label(model_path.as_deref()),
            video,
            clipped_s,
            posture: None,
            measured_joints,
            body_measured,
        })
    }
}
