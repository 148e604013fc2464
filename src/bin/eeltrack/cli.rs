//! Command-line arguments (clap derive). Doc comments are the `--help` text. SI units: m, s,
//! rad, kg; pixels where it says px.
// The doc comments below are the terminal's `--help` text, not rustdoc: units stay in plain
// brackets (`[s]`, `[m]`) as a user reads them, so rustdoc must not take them for links.
#![allow(rustdoc::broken_intra_doc_links)]

use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand, ValueEnum};
use eeltrack::dynamics::DragMode;
use eeltrack::jobs::process::ProcessConfigFile;
use eeltrack::limits;
use eeltrack::vision::track::Travel;
use std::path::PathBuf;

/// The environment variable through which `eeltrack` tells `eeltrack-vision` its build.
pub const SOURCE_ID_VAR: &str = "EELTRACK_SOURCE_ID";
/// A hash of the sources both executables were built from (`build.rs`).
pub const SOURCE_ID: &str = env!("EELTRACK_SOURCE_ID");

/// The exit code of a command: 0, or 1 with the error and its causes on stderr.
pub fn finish(r: anyhow::Result<()>) -> std::process::ExitCode {
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eeltrack: error: {}", message(&e));
            std::process::ExitCode::from(1)
        }
    }
}

/// An error and its causes in one line, each cause once: typed errors that already print
/// their source (`{path}: cannot read: {source}`) do not repeat it.
pub fn message(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !out.contains(&c) {
            out.push_str(": ");
            out.push_str(&c);
        }
    }
    out
}

/// A value parser for a finite number in [lo, hi] (clap reports the flag and exits 2).
fn f64_in(
    lo: f64,
    hi: f64,
) -> impl Fn(&str) -> Result<f64, limits::LimitError> + Clone + Send + Sync {
    move |s: &str| limits::parse_in(s, lo, hi)
}

/// A value parser for a finite number in (0, hi].
fn f64_pos(hi: f64) -> impl Fn(&str) -> Result<f64, limits::LimitError> + Clone + Send + Sync {
    move |s: &str| limits::parse_positive(s, hi)
}

/// Track a robot eel in pool video, simulate its gait with the REEL II model, and find where the
/// model disagrees. SI units throughout (m, s, rad, kg); `eeltrack COMMAND --help` for details.
#[derive(Debug, Parser)]
#[command(name = "eeltrack", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Track the robot in a video and write its world trajectory (m, rad) and posture.
    ///
    /// Tracks a video (or a folder of numbered images) and writes `<stem>.track.csv` with
    /// columns frame,t,x,y,theta,u,v,area,status,axis_length (t in s; x, y in m in the pool
    /// frame; theta in rad, towards the head, unwrapped; u, v in px; area in m²; status
    /// ok|missing|rejected|interpolated; axis_length in m, the silhouette's equivalent length
    /// along its principal axis, √(12 λ₁/A)), a JSON sidecar `<stem>.track.json` with provenance,
    /// and the posture `<stem>.posture.csv` with columns
    /// frame,t,phi1..phi{N-1},length,area,status,residual (joint angles head to tail in rad;
    /// silhouette length in m along the fitted chain; area in m²; residual in m, the RMS
    /// distance of the silhouette to the chain). Without VIDEO, runs on the shipped sample.
    Process(ProcessArgs),
    /// Simulate a gait with the dynamics engine and write the path (s, m, rad).
    ///
    /// Writes t,x,y,theta,x_mid,y_mid,theta_mid,phi1,... (s; m; rad): x,y,theta are what the
    /// camera sees (silhouette centroid, axis towards the head), *_mid the middle link's pose,
    /// phi the joint angles head to tail.
    Simulate(SimulateArgs),
    /// Compare a track with the simulation of its run's gait: errors in m and rad, ratios.
    ///
    /// Fits the gait phase and initial pose, then reports position RMSE (m), final error (m),
    /// heading RMSE (rad), speed and turn-rate ratios (measured/simulated), the noise floor,
    /// and writes the residual series `<stem>.residuals.csv` (t,along,cross,heading in s, m,
    /// m, rad); with a posture CSV beside the track, how each joint follows its command
    /// (amplitude ratio, lag in ms, peak rates in rad/s). The run description is `--run FILE`,
    /// else `<stem>.run.toml`, else `run.toml` beside the track.
    Compare(CompareArgs),
    /// Fit physical parameters (e.g. --param mu_w) over one or more runs jointly.
    ///
    /// Levenberg–Marquardt over the runs jointly (nuisance gait phase and initial pose per
    /// run); standard errors, 95 % intervals, correlations and loud warnings. With
    /// --train/--test: fit on the training runs, report every test run's error with the
    /// parameters fixed.
    Fit(FitArgs),
    /// Find the missing physics: which effect of the library the runs need, and how much.
    ///
    /// In three stages. The body: each link's length (m) as `process` measured it from the
    /// silhouettes, against the model file's; a body outside its intervals is used from then
    /// on. The joints: the servo effects fitted to the measured joint angles alone (no fluid
    /// model); an adopted one is held fixed, joints the library cannot explain are replayed.
    /// Then the physics on the path: fits the baseline jointly over the runs, screens every
    /// remaining effect by a score test, fits those that could be decisive, ranks by ΔBIC
    /// (naive and autocorrelation-adjusted), referees by leave-one-run-out cross-validation;
    /// adds the decisive winner and searches again. Prints one verdict line per stage in
    /// numbers (SI units) and the residual tests; --report adds the stages, the error ladder
    /// and the path figures; --self-test measures what these experiments can detect.
    Diagnose(DiagnoseArgs),
    /// Track (and compare) every video of a folder or manifest in parallel.
    ///
    /// Tracks every video of a folder (or of a manifest: one path per line), compares each
    /// with its simulation when it has a run description, and writes `summary.csv` and
    /// `summary.json` (every video with its status and reason). Unchanged inputs are not
    /// recomputed; one failed video never stops the others (exit code 1 if any failed).
    Batch(BatchArgs),
    /// Render a synthetic pool video of a simulated gait, with its truth and calibration.
    ///
    /// Renders through a tilted camera, with the exact ground truth (`<stem>.truth.csv`) and
    /// the calibration (`<stem>.calib.toml`).
    Render(RenderArgs),
    /// Make a video's calibration from its pool's marker layout: no pixels to type.
    ///
    /// Finds the dark round markers on the still background of the video's first seconds
    /// (the median of 9 frames), matches them to LAYOUT (a calibration file without `pixel`
    /// lines: `units`, `[[point]]` tables with `name` and `world`, optionally `image_up` and
    /// `[pool] outline`) with one homography of a camera above the pool (RANSAC over 4-point
    /// samples; a mirror image refused), and writes `<stem>.calib.toml` (pixels in px, world
    /// in m, each point's reprojection error in px and mm) and the picture `<stem>.calib.png`
    /// to check it (markers, pool outline, a 0.5 m grid). Writes nothing when it cannot
    /// decide: it names the missing or ambiguous markers, which `--hint` then gives.
    Calibrate(CalibrateArgs),
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// The video (or folder of numbered images) whose camera to calibrate.
    pub video: PathBuf,
    /// The pool's marker layout (TOML): `units`, `[[point]]` tables with `name` and `world`
    /// (a calibration file with its `pixel` lines deleted is one); optional `image_up` (the
    /// pool direction towards the image's top, "+x" | "-x" | "+y" | "-y"; decides a symmetric
    /// layout, default "+y") and `[pool] outline`.
    #[arg(long)]
    pub layout: PathBuf,
    /// The calibration to write (default `<stem>.calib.toml` beside the video; the picture
    /// goes beside it as `<name>.png`). With --page: the page (default `<stem>.calib.html`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// A marker's pixel, for one the detection missed or a symmetric layout: NAME=U,V (column
    /// and row in px; moved to the detected marker within 8 px). Repeatable.
    #[arg(long = "hint", value_name = "NAME=U,V")]
    pub hints: Vec<eeltrack::jobs::calibrate::Hint>,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
    /// Write, instead, one self-contained HTML page with the video's first frames on which
    /// you click the layout's markers in order and copy the finished calibration (for footage
    /// in which nothing can be detected).
    #[arg(long)]
    pub page: bool,
}

/// The help of `--effect`: every effect of the library with its parameters and units.
fn effect_help() -> String {
    use eeltrack::dynamics::effects::catalog::CATALOG;
    let list: Vec<String> = CATALOG
        .iter()
        .map(|d| {
            let ps: Vec<String> = d
                .params
                .iter()
                .map(|p| format!("{} [{}]", p.name, p.unit))
                .collect();
            format!("{} ({})", d.name, ps.join(", "))
        })
        .collect();
    format!(
        "Add an effect (repeatable): NAME or NAME:P=V,... — {}",
        list.join(", ")
    )
}

/// The help of `--gait`: every gait kind.
fn gait_help() -> String {
    let names: Vec<&str> = eeltrack::dynamics::GaitKind::ALL
        .iter()
        .map(|g| g.name())
        .collect();
    format!("{} (paper values by default)", names.join(" | "))
}

#[derive(Debug, Args)]
pub struct ProcessArgs {
    /// Video file (AVI/MJPG or anything OpenCV's FFmpeg backend reads) or image folder.
    pub input: Option<PathBuf>,
    /// Calibration TOML. Default: `<stem>.calib.toml`, else `calib.toml`, beside the video.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Output CSV. Default: `<stem>.track.csv` beside the video.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Write a QA video: outline, centroid, heading arrow, path so far, pool grid (0.5 m).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// TOML file with `[edges]` and `[track]` thresholds; the flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Frame rate [Hz] for image folders, or to override the container's.
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(limits::MIN_FPS, limits::MAX_FPS))]
    pub fps: Option<f64>,
    /// σ of the Gaussian blur before Canny [px] (default 1.0).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(0.0, limits::MAX_BLUR_SIGMA_PX))]
    pub blur_sigma: Option<f64>,
    /// Canny's low hysteresis threshold (default 20).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(0.0, limits::MAX_CANNY))]
    pub canny_low: Option<f64>,
    /// Canny's high hysteresis threshold (default 60).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(0.0, limits::MAX_CANNY))]
    pub canny_high: Option<f64>,
    /// Diameter of the morphological closing kernel [px] (default 5).
    #[arg(long, allow_hyphen_values = true, value_parser = clap::value_parser!(i32).range(0..=limits::MAX_CLOSE_PX as i64))]
    pub close_px: Option<i32>,
    /// Smallest plausible robot silhouette [m²] (default 0.003).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_pos(limits::MAX_AREA_M2))]
    pub min_area: Option<f64>,
    /// Largest plausible robot silhouette [m²] (default 0.2).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_pos(limits::MAX_AREA_M2))]
    pub max_area: Option<f64>,
    /// Smallest elongation (ratio of principal axes) of the robot's blob (default 2).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(1.0, limits::MAX_ELONGATION))]
    pub min_elongation: Option<f64>,
    /// Fastest plausible robot speed for the position gate [m/s] (default 0.6).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_pos(limits::MAX_GATE_SPEED_M_S))]
    pub max_speed: Option<f64>,
    /// Longest run of bad frames to interpolate [frames] (default 8).
    #[arg(long, allow_hyphen_values = true, value_parser = clap::value_parser!(u64).range(0..=limits::MAX_GAP_FRAMES as u64).map(|v| v as usize))]
    pub max_gap: Option<usize>,
    /// Expected direction of travel, used to tell head from tail (default head-first).
    #[arg(long, value_enum)]
    pub travel: Option<Travel>,
    /// Heading of the robot at its first fix [rad], overriding the head/tail choice there.
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_HEADING_RAD, limits::MAX_HEADING_RAD))]
    pub initial_heading: Option<f64>,
    /// Run description for the comparison with the simulation (default `<stem>.run.toml` or
    /// `run.toml` beside the video; without one, no comparison is made). Its gait also tells
    /// the head of a gait without a direction of travel (turn in place, sideways, replays):
    /// the joint angles against the commands at lags within `[sync] max_offset_s` (default
    /// 0.25 s: how far apart the video's first frame and the commands' t = 0 may be [s]), and
    /// its commands' phase is evidence for capture slots missing from the video (repaired
    /// from the motion, with or without it: `repaired_gaps` in the sidecar).
    #[arg(long)]
    pub run: Option<PathBuf>,
}

impl ProcessArgs {
    /// Flags override the config file.
    pub fn apply(&self, c: &mut ProcessConfigFile) {
        let e = &mut c.edges;
        if let Some(v) = self.blur_sigma {
            e.blur_sigma = v;
        }
        if let Some(v) = self.canny_low {
            e.canny_low = v;
        }
        if let Some(v) = self.canny_high {
            e.canny_high = v;
        }
        if let Some(v) = self.close_px {
            e.close_px = v;
        }
        let t = &mut c.track;
        if let Some(v) = self.min_area {
            t.min_area_m2 = v;
        }
        if let Some(v) = self.max_area {
            t.max_area_m2 = v;
        }
        if let Some(v) = self.min_elongation {
            t.min_elongation = v;
        }
        if let Some(v) = self.max_speed {
            t.max_speed = v;
        }
        if let Some(v) = self.max_gap {
            t.max_gap = v;
        }
        if let Some(v) = self.travel {
            t.travel = v;
        }
        if self.initial_heading.is_some() {
            t.initial_heading = self.initial_heading;
        }
    }
}

/// `--effect`, shared by every command that builds a model.
#[derive(Debug, Args)]
pub struct EffectArgs {
    #[arg(long, help = effect_help())]
    pub effect: Vec<String>,
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Track CSV written by `process`.
    pub track: PathBuf,
    /// Run description TOML ([gait], [model]).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Model TOML, overriding the run description's.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Write the summary JSON here (keys: runs[] with name, position_rmse_m, final_error_m,
    /// heading_rmse_rad, speed_ratio, ...).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write report.html (self-contained), report.md, report.json and the figures here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Residual series CSV (default `<stem>.residuals.csv` beside the track).
    #[arg(long)]
    pub residuals: Option<PathBuf>,
    /// Ghost overlay video: the simulated body drawn over the run's video.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    #[command(flatten)]
    pub effects: EffectArgs,
}

#[derive(Debug, Args)]
pub struct DiagnoseArgs {
    /// Track CSVs of the runs (each with its run description), at least two.
    #[arg(required = true, num_args = 2..)]
    pub runs: Vec<PathBuf>,
    /// Baseline parameters always fitted (default: mu_w).
    #[arg(long = "param")]
    pub params: Vec<String>,
    /// Most effects to add.
    #[arg(long, default_value_t = 3)]
    pub max_steps: usize,
    /// Model TOML for every run, overriding the run descriptions'.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Write the diagnosis JSON here (keys: stages[] — body: link_lengths_m,
    /// link_lengths_ci95; joints: candidates, adopted; physics: selected, params —; steps[]
    /// with effect, params, delta_bic, cv_position_rmse_m; selected[]; ladder[]; timing_s).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write report.html, report.md, report.json, the error ladder and the overlays here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// At most this many candidates fitted in full per step: those whose score-test ΔBIC is
    /// below −2.5, best first ("all": every candidate). The others keep their score-test
    /// (first-order) estimates, marked `"method": "score"`.
    #[arg(long, default_value = "2")]
    pub refit: RefitArg,
    /// Instead of diagnosing the runs: inject each effect of the library in turn (at its
    /// default value) into simulations of these runs' gaits, with the noise measured on
    /// their tracks, and report how often diagnose recovers it and how often it names an
    /// effect that was not injected. --json writes the trials.
    #[arg(long)]
    pub self_test: bool,
    /// Noise realisations per injected effect in --self-test.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000).map(|v| v as usize))]
    pub repeats: usize,
    /// The amount of an effect --self-test injects (repeatable), as NAME:P=V,... (SI units,
    /// as for --effect); effects not named are injected at their defaults.
    #[arg(long)]
    pub inject: Vec<String>,
}

/// `--refit N` or `--refit all`.
#[derive(Debug, Clone, Copy)]
pub struct RefitArg(pub usize);

impl std::str::FromStr for RefitArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "all" {
            return Ok(RefitArg(usize::MAX));
        }
        match s.parse::<usize>() {
            Ok(n) if n >= 1 => Ok(RefitArg(n)),
            _ => Err(format!("`{s}`: expected a number ≥ 1 or `all`")),
        }
    }
}

#[derive(Debug, Args)]
pub struct BatchArgs {
    /// Folder of videos (avi, mp4, mov, mkv, m4v) or a manifest file.
    #[arg(required_unless_present = "merge")]
    pub input: Option<PathBuf>,
    /// Videos processed at once (default: 1 per 2 cores, at least 1).
    #[arg(long, allow_hyphen_values = true, value_parser = clap::value_parser!(u64).range(1..=1024).map(|v| v as usize))]
    pub jobs: Option<usize>,
    /// Output folder (default: `eeltrack-batch` in the folder, or beside the manifest).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Process the share I of N (1-based) of the sorted video list, for a cluster job array.
    #[arg(long)]
    pub shard: Option<eeltrack::jobs::batch::Shard>,
    /// Recompute every video, even when its outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Join these shard output folders' summaries into one (in --out).
    #[arg(long, num_args = 1..)]
    pub merge: Vec<PathBuf>,
    /// Write report.html, report.md and report.json for the batch here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Thresholds TOML as for `process --config`.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum LossArg {
    /// Least squares.
    Squared,
    /// Huber: quadratic up to --huber-scale, linear beyond (robust to glitches).
    Huber,
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Track CSVs of the runs to fit (training runs when --test is given).
    pub runs: Vec<PathBuf>,
    /// Parameter to estimate (repeatable): mu_w [kg/m], drag_factor [-], or EFFECT.PARAM such
    /// as current.V_x (an effect the model lacks is added; its fit starts from the effect's
    /// default).
    #[arg(long = "param", required = true)]
    pub params: Vec<String>,
    /// Initial value NAME=VALUE (default: the model's value).
    #[arg(long = "init")]
    pub init: Vec<String>,
    /// Training runs (added to the positional ones).
    #[arg(long)]
    pub train: Vec<PathBuf>,
    /// Test runs: not fitted; their error is reported with the fitted parameters.
    #[arg(long)]
    pub test: Vec<PathBuf>,
    /// Model TOML for every run, overriding the run descriptions'.
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub effects: EffectArgs,

    #[arg(long, value_enum, default_value = "squared")]
    pub loss: LossArg,
    /// Huber scale [m].
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.01, value_parser = f64_pos(10.0))]
    pub huber_scale: f64,
    /// Write the summary JSON here (keys: params{NAME: {value, stderr, ci95}}, runs[], ...).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write report.html, report.md, report.json and the figures here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    /// Adaptive Dormand–Prince 5(4) with --rtol/--atol.
    Dopri5,
    /// Fixed-step classical Runge–Kutta with --dt.
    Rk4,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum DragArg {
    /// At each link's centre (the paper).
    Lumped,
    /// Integrated along each link (Gauss–Legendre), with a drag torque.
    Distributed,
    /// The paper's linear approximation (eq. 2).
    Linear,
}

impl From<DragArg> for DragMode {
    fn from(d: DragArg) -> DragMode {
        match d {
            DragArg::Lumped => DragMode::Lumped,
            DragArg::Distributed => DragMode::Distributed,
            DragArg::Linear => DragMode::Linear,
        }
    }
}

/// The body, the gait and the solver.
#[derive(Debug, Args)]
pub struct GaitArgs {
    #[arg(long, help = gait_help())]
    pub gait: Option<String>,
    /// Replay commanded joint angles from a CSV `t,phi1,...,phi{N-1}` (s, rad, head to tail).
    #[arg(long)]
    pub gait_csv: Option<PathBuf>,
    /// Model TOML (body and fluid); default: the built-in `reel2`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Simulated time [s] (default: the gait's, 20 s; circular 40 s).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_pos(limits::MAX_DURATION_S))]
    pub duration: Option<f64>,
    /// Joint amplitude ε [rad] (paper: π/6).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_AMPLITUDE_RAD, limits::MAX_AMPLITUDE_RAD))]
    pub amplitude: Option<f64>,
    /// Angular frequency ω [rad/s] (paper: π).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_OMEGA_RAD_S, limits::MAX_OMEGA_RAD_S))]
    pub omega: Option<f64>,
    /// Phase shift φ_s between joints [rad] (paper: π/3, two-wave gaits π/2).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_ANGLE_PARAM_RAD, limits::MAX_ANGLE_PARAM_RAD))]
    pub phase: Option<f64>,
    /// Steering offset φ_offs [rad] (paper: π/12 for circular, turn in place, sideways).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_ANGLE_PARAM_RAD, limits::MAX_ANGLE_PARAM_RAD))]
    pub offset: Option<f64>,
    /// Gait time at t = 0 [s] (a phase shift of the whole run).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-1e6, 1e6))]
    pub time_offset: Option<f64>,
    #[command(flatten)]
    pub effects: EffectArgs,
    /// Drag evaluation (overrides the model file).
    #[arg(long, value_enum)]
    pub drag: Option<DragArg>,
    #[arg(long, value_enum, default_value = "dopri5")]
    pub method: MethodArg,
    /// Relative tolerance of dopri5.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1e-8, value_parser = f64_in(1e-14, 0.5))]
    pub rtol: f64,
    /// Absolute tolerance of dopri5.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1e-10, value_parser = f64_pos(1.0))]
    pub atol: f64,
    /// Step of rk4 [s].
    #[arg(long, allow_hyphen_values = true, default_value_t = 1e-3, value_parser = f64_in(limits::MIN_DT_S, 1.0))]
    pub dt: f64,
    /// Initial x [m] of the observed centroid (or of the middle link with --start-middle);
    /// default 0 (render: the pool's centre).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_POSITION_M, limits::MAX_POSITION_M))]
    pub x0: Option<f64>,
    /// Initial y [m]; default 0 (render: the pool's centre).
    #[arg(long, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_POSITION_M, limits::MAX_POSITION_M))]
    pub y0: Option<f64>,
    /// Initial heading [rad].
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = f64_in(-limits::MAX_HEADING_RAD, limits::MAX_HEADING_RAD))]
    pub theta0: f64,
    /// Interpret x0, y0, theta0 as the middle link's pose instead of the observed one.
    #[arg(long)]
    pub start_middle: bool,
}

impl GaitArgs {
    /// The gait flags as the one gait spec run files also fill (`--gait-csv` names a replay).
    pub fn spec(&self) -> eeltrack::dynamics::gait::GaitSpec {
        let name = match (&self.gait, &self.gait_csv) {
            (Some(g), _) => g.clone(),
            (None, Some(_)) => "replay".to_string(),
            (None, None) => "forward".to_string(),
        };
        eeltrack::dynamics::gait::GaitSpec {
            name,
            amplitude: self.amplitude,
            omega: self.omega,
            phase: self.phase,
            offset: self.offset,
            duration: self.duration,
            time_offset: self.time_offset,
            commands: self.gait_csv.clone(),
            joints: None,
        }
    }
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub gait: GaitArgs,
    /// Output samples per second [Hz].
    #[arg(long, allow_hyphen_values = true, default_value_t = 100.0, value_parser = f64_pos(limits::MAX_RATE_HZ))]
    pub rate: f64,
    /// Output CSV.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Draw the path in the pool [m] with the body outlined every second (PNG, or SVG by
    /// extension), and beside it `<stem>.heading.<ext>` (heading [rad] against time [s]) and
    /// `<stem>.joints.<ext>` (joint angles [rad] against time [s]).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub gait: GaitArgs,
    /// Output video (640×480, 15 fps, 3.0 m × 2.0 m pool): `.avi` Motion-JPEG (with
    /// --quality), `.mp4` MPEG-4 Part 2 (FFmpeg's default bit rate; a quarter of the size at quality 12).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Calibration file to write (default `<stem>.calib.toml` beside the video).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Ground-truth CSV to write (default `<stem>.truth.csv` beside the video).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Number of frames with a glare blob.
    #[arg(long, default_value_t = 0)]
    pub glare: usize,
    /// Number of frames the camera drops (repeated frames).
    #[arg(long, default_value_t = 0)]
    pub drop: usize,
    /// Number of capture slots the camera misses and the container does not record: nothing
    /// is written for them, so every later frame's number is early (the truth's `t` is the
    /// true capture time; `process` repairs the clock from the motion).
    #[arg(long, default_value_t = 0)]
    pub lose: usize,
    /// Sensor noise σ [gray levels].
    #[arg(long, allow_hyphen_values = true, default_value_t = 3.0, value_parser = f64_in(0.0, 255.0))]
    pub noise: f64,
    /// JPEG quality of the MJPG stream (0–100).
    #[arg(long, allow_hyphen_values = true, default_value_t = 90, value_parser = clap::value_parser!(i32).range(0..=100))]
    pub quality: i32,
    /// Seed of the scene's randomness.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Render what real pool footage has: tiles 0.15 m with 8 mm grout, sharp moving
    /// caustics, the robot's shadow (offset 2.5 cm, 15 %), motion blur (1/30 s exposure), joint
    /// housings (r 0.014 m, part of the ground truth), a semi-transparent body (80 %), click
    /// noise of 0.3 px on the calibration's pixels, re-encoded repeats for dropped frames.
    #[arg(long)]
    pub realistic: bool,
}
