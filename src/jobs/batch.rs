//! `eeltrack batch`: every video of a folder (or a manifest) tracked in parallel, each compared
//! with its simulation when it has a run description; resumable, failure-isolated, shardable.
//!
//! Outputs go to the batch's output folder, one set per video (`<name>.track.csv`,
//! `<name>.track.json`, `<name>.compare.json` when compared; the name is the video's stem,
//! made unique where two videos share one: [`output_name`]), plus `summary.csv` and
//! `summary.json` listing every video with its status, and `diagnosis.json` (`diagnose` across
//! the runs) when at least two videos have run descriptions. A video whose inputs are unchanged —
//! the key is the SHA-256 of the video, calibration and run file contents, the parameters and
//! the tool version — is not recomputed. Every file is written to a temporary file and renamed,
//! so a batch killed mid-way loses nothing finished and leaves nothing half-written.

use crate::estimate::metrics::Comparison;
use crate::estimate::run::{locate_run, Run, RunSpec};
use crate::jobs::compare::compare;
use crate::jobs::process::{ProcessConfigFile, ProcessJob};
use crate::output::{atomic_write, atomic_write_str, sha256_file};
use crate::vision::calib::Calibration;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Video extensions a folder scan picks up.
pub const VIDEO_EXTENSIONS: [&str; 5] = ["avi", "mp4", "mov", "mkv", "m4v"];

/// Whether a video of a batch was processed. JSON and CSV: `ok`, `failed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EntryStatus {
    Ok,
    Failed,
}

impl std::fmt::Display for EntryStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EntryStatus::Ok => "ok",
            EntryStatus::Failed => "failed",
        })
    }
}

/// One video's entry in the summary. Column names are an interface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub video: PathBuf,
    pub status: EntryStatus,
    /// Why it failed (empty when ok).
    pub reason: String,
    /// Whether this run of the batch computed it (false: the outputs were up to date).
    pub recomputed: bool,
    pub frames: usize,
    pub ok: usize,
    pub interpolated: usize,
    pub rejected: usize,
    pub missing: usize,
    /// Comparison with the simulation, when the video has a run description.
    pub gait: String,
    pub position_rmse_m: Option<f64>,
    pub speed_ratio: Option<f64>,
    pub noise_floor_m: Option<f64>,
    pub track_csv: PathBuf,
    /// Input key (see the module doc).
    pub key: String,
}

/// The whole batch's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub videos: Vec<Entry>,
    pub succeeded: usize,
    pub failed: usize,
    /// How many videos this invocation computed (0 on a re-run with nothing changed).
    pub recomputed: usize,
    /// `I/N` when this is a shard, for provenance.
    pub shard: Option<String>,
    /// For a shard: the whole list it is a share of (how many videos, and the SHA-256 of their
    /// sorted paths), so that a merge can tell shards of one split from shards of another.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_of: Option<SplitOf>,
    pub tool_version: String,
    /// The diagnosis across the batch's compared runs (verdict and selected effects), when at
    /// least two runs have run descriptions.
    #[serde(default)]
    pub diagnosis: Option<BatchDiagnosis>,
}

/// The video list a shard was cut from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitOf {
    pub videos: usize,
    pub key: String,
}

impl SplitOf {
    fn of(videos: &[PathBuf]) -> SplitOf {
        use sha2::{Digest, Sha256};
        let mut sorted: Vec<String> = videos.iter().map(|v| v.display().to_string()).collect();
        sorted.sort();
        let mut h = Sha256::new();
        for v in &sorted {
            h.update(v.as_bytes());
            h.update(b"\n");
        }
        SplitOf {
            videos: videos.len(),
            key: format!("{:x}", h.finalize()),
        }
    }
}

/// What `diagnose` found across a batch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchDiagnosis {
    pub runs: Vec<PathBuf>,
    pub selected: Vec<String>,
    pub verdict: Vec<String>,
    /// Hash of the input keys of the runs it covers (it is recomputed when one changes).
    pub key: String,
    /// The full diagnosis JSON, written beside the summary as `diagnosis.json`.
    pub json: PathBuf,
}

/// Which share of the batch to process: the videos whose index (sorted by path) is
/// congruent to I−1 modulo N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// A `--shard` value that is not I/N with 1 ≤ I ≤ N.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ShardError(String);

impl std::str::FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Shard, ShardError> {
        let bad = |m: String| ShardError(m);
        let (a, b) = s
            .split_once('/')
            .ok_or_else(|| bad(format!("--shard `{s}`: expected I/N, e.g. 1/4")))?;
        let (i, n): (usize, usize) = (
            a.trim()
                .parse()
                .map_err(|_| bad(format!("--shard `{s}`: `{a}` is not a number")))?,
            b.trim()
                .parse()
                .map_err(|_| bad(format!("--shard `{s}`: `{b}` is not a number")))?,
        );
        if n == 0 || i == 0 || i > n {
            return Err(bad(format!("--shard `{s}`: need 1 ≤ I ≤ N")));
        }
        Ok(Shard { index: i, count: n })
    }
}

/// Settings of a batch.
#[derive(Debug, Clone)]
pub struct BatchJob {
    pub videos: Vec<PathBuf>,
    pub out: PathBuf,
    pub jobs: usize,
    pub force: bool,
    pub shard: Option<Shard>,
    pub config: ProcessConfigFile,
    /// The run descriptions read so far: each is parsed once per batch, for its video's key,
    /// tracking, comparison, the diagnosis and the report.
    pub specs: RunSpecs,
}

/// The run descriptions a batch has read, by path (with their models): the key, the tracker,
/// the comparison, the diagnosis and the report all use the one parse of each. One that cannot
/// be read is not kept (its error is said again where it is needed).
#[derive(Debug, Clone, Default)]
pub struct RunSpecs(Arc<Mutex<std::collections::BTreeMap<PathBuf, Arc<RunSpec>>>>);

impl RunSpecs {
    /// The run description at `path`, read on first use.
    pub fn get(&self, path: &Path) -> Result<Arc<RunSpec>, crate::estimate::run::RunError> {
        if let Some(s) = self.0.lock().ok().and_then(|m| m.get(path).cloned()) {
            return Ok(s);
        }
        let s = Arc::new(RunSpec::load(path, None)?);
        if let Ok(mut m) = self.0.lock() {
            m.insert(path.to_path_buf(), s.clone());
        }
        Ok(s)
    }
}

impl BatchJob {
    /// A batch of the videos in `input` (a folder or a manifest), into `out` (default
    /// `eeltrack-batch` in the folder or beside the manifest), `jobs` videos at once (default:
    /// one per two cores, at least one).
    pub fn new(
        input: &Path,
        out: Option<PathBuf>,
        jobs: Option<usize>,
        force: bool,
        shard: Option<Shard>,
        config: ProcessConfigFile,
    ) -> anyhow::Result<BatchJob> {
        if !input.exists() {
            anyhow::bail!("{}: no such folder or manifest", input.display());
        }
        let videos = discover(input)?;
        let base = if input.is_dir() {
            input.to_path_buf()
        } else {
            input.parent().map(Path::to_path_buf).unwrap_or_default()
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Ok(BatchJob {
            videos,
            out: out.unwrap_or_else(|| base.join("eeltrack-batch")),
            jobs: jobs.unwrap_or((cores / 2).max(1)),
            force,
            shard,
            config,
            specs: RunSpecs::default(),
        })
    }

    /// How many videos this invocation processes (its shard's share).
    pub fn selected(&self) -> usize {
        self.shard.map_or(self.videos.len(), |s| {
            (0..self.videos.len())
                .filter(|i| i % s.count == s.index - 1)
                .count()
        })
    }
}

/// `--report DIR` is written after every video: a path that exists and is not a folder is
/// refused before any work.
pub fn check_report_dir(report: Option<&Path>) -> anyhow::Result<()> {
    if let Some(r) = report.filter(|r| r.exists() && !r.is_dir()) {
        anyhow::bail!(
            "--report {}: exists and is not a folder; the report is a folder (report.html and its figures): give a folder path",
            r.display()
        );
    }
    Ok(())
}

impl Summary {
    /// The diagnosis' verdict in one line: the adopted effects' sentences (each starts with
    /// its name), else the first sentence; `None` without a diagnosis.
    pub fn verdict_line(&self) -> Option<String> {
        let d = self.diagnosis.as_ref()?;
        let adopted: Vec<&str> = d
            .verdict
            .iter()
            .filter(|v| d.selected.iter().any(|e| v.starts_with(&format!("{e}: "))))
            .map(String::as_str)
            .collect();
        Some(if adopted.is_empty() {
            d.verdict.first().cloned().unwrap_or_default()
        } else {
            adopted.join("; then ")
        })
    }
}

/// The videos of a folder (sorted) or of a manifest (one path per line, relative to the
/// manifest; `#` comments and blank lines ignored).
pub fn discover(input: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if input.is_dir() {
        let rd =
            std::fs::read_dir(input).map_err(|e| anyhow::anyhow!("{}: {e}", input.display()))?;
        let mut v: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.is_file()
                    && p.extension()
                        .map(|e| {
                            VIDEO_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str())
                        })
                        .unwrap_or(false)
                    && !p
                        .file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with(".eeltrack-"))
            })
            .collect();
        v.sort();
        let v: Vec<PathBuf> = v.into_iter().map(absolute).collect();
        if v.is_empty() {
            return Err(anyhow::anyhow!(
                "{}: no videos ({}) in this folder",
                input.display(),
                VIDEO_EXTENSIONS.join(", ")
            ));
        }
        return Ok(v);
    }
    let is_video = |p: &Path| {
        p.extension().is_some_and(|e| {
            VIDEO_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str())
        })
    };
    if is_video(input) {
        return Err(anyhow::anyhow!(
            "{}: a video, not a folder or a manifest: give the folder that holds it (or a manifest listing it), or track it alone with `eeltrack process {}`",
            input.display(),
            input.display()
        ));
    }
    let bytes = std::fs::read(input)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the manifest: {e}", input.display()))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a manifest (a text file of video paths, one per line): not UTF-8 text at byte {}",
            input.display(),
            e.utf8_error().valid_up_to()
        )
    })?;
    // A byte-order mark (written by some editors) is not part of the first path.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let base = input.parent().unwrap_or(Path::new("."));
    let mut v: Vec<PathBuf> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let p = base.join(l);
        if !is_video(&p) {
            return Err(anyhow::anyhow!(
                "{}: line {}: `{l}` is not a video ({}); a manifest lists one video path per line (`#` starts a comment)",
                input.display(),
                i + 1,
                VIDEO_EXTENSIONS.join(", ")
            ));
        }
        // A listed video that is not there fails alone (`process_one`), as any video does.
        v.push(absolute(p));
    }
    v.sort();
    v.dedup();
    if v.is_empty() {
        return Err(anyhow::anyhow!(
            "{}: the manifest lists no videos",
            input.display()
        ));
    }
    Ok(v)
}

/// A path made absolute against the working directory (summaries name videos so that they
/// can be merged and read from anywhere).
fn absolute(p: PathBuf) -> PathBuf {
    std::path::absolute(&p).unwrap_or(p)
}

fn stem(video: &Path) -> String {
    video
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".into())
}

/// The name of `video`'s outputs in the batch of `videos` (`<name>.track.csv`, …): its stem;
/// where two videos of the batch share a stem (`forward.mp4`, `forward.avi`; `day1/forward.avi`,
/// `day2/forward.avi`), each of them also gets its extension (`forward-mp4`), then its folder's
/// name (`day1-forward-avi`), then its place in the batch (`forward-avi-3`) until no two
/// names are the same. Computed over the whole list, so that every shard of one manifest
/// names each video alike.
pub fn output_name(videos: &[PathBuf], video: &Path) -> String {
    let ext = |v: &Path| {
        v.extension()
            .map(|e| e.to_string_lossy().to_lowercase())
            .unwrap_or_default()
    };
    let parent = |v: &Path| {
        v.parent()
            .and_then(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let levels: [&dyn Fn(&Path) -> String; 3] =
        [&|v| stem(v), &|v| format!("{}-{}", stem(v), ext(v)), &|v| {
            format!("{}-{}-{}", parent(v), stem(v), ext(v))
        }];
    let mut candidate = String::new();
    for level in levels {
        candidate = level(video);
        if videos
            .iter()
            .filter(|v| v.as_path() != video)
            .all(|v| level(v) != candidate)
        {
            return candidate;
        }
    }
    let place = videos.iter().position(|v| v == video).unwrap_or(0);
    format!("{candidate}-{}", place + 1)
}

/// The build of this program: the SHA-256 of its executable (computed once), so that a
/// rebuilt tool recomputes every video, whatever its version number says.
fn build_id() -> &'static str {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| {
        std::env::current_exe()
            .and_then(|p| sha256_file(&p))
            .unwrap_or_else(|_| format!("version {}", env!("CARGO_PKG_VERSION")))
    })
}

/// The input key of one video, or why it cannot be computed: the build, the contents of the
/// video, its calibration, its run description and every file that names (model, commands),
/// and the thresholds.
fn input_key(
    video: &Path,
    calib: &Path,
    run: Option<&Path>,
    named: &[PathBuf],
    cfg: &ProcessConfigFile,
) -> anyhow::Result<String> {
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(build_id().as_bytes());
    h.update(
        sha256_file(video)
            .map_err(|e| anyhow::anyhow!("{}: {e}", video.display()))?
            .as_bytes(),
    );
    let mut files = vec![calib.to_path_buf()];
    if let Some(r) = run {
        files.push(r.to_path_buf());
        files.extend(named.iter().cloned());
    }
    for f in files {
        h.update(f.to_string_lossy().as_bytes());
        h.update(std::fs::read(&f).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?);
    }
    h.update(serde_json::to_string(cfg).unwrap_or_default().as_bytes());
    Ok(format!("{:x}", h.finalize()))
}

/// A video's stamp: its summary entry and the SHA-256 of every output it wrote. The video is
/// up to date only when its key is unchanged and every output is still there, unchanged.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Stamp {
    entry: Entry,
    outputs: Vec<(PathBuf, String)>,
}

impl Stamp {
    /// The stamp of `entry` over the outputs that exist.
    fn of(entry: &Entry, outputs: &[PathBuf]) -> anyhow::Result<Stamp> {
        let mut hashed = Vec::new();
        for o in outputs.iter().filter(|o| o.is_file()) {
            hashed.push((
                o.clone(),
                sha256_file(o).map_err(|e| anyhow::anyhow!("{}: {e}", o.display()))?,
            ));
        }
        Ok(Stamp {
            entry: entry.clone(),
            outputs: hashed,
        })
    }

    fn outputs_intact(&self) -> bool {
        self.outputs
            .iter()
            .all(|(p, h)| sha256_file(p).is_ok_and(|x| &x == h))
    }
}

/// Every output `process_one` may write for a video whose outputs are called `name`.
fn outputs_of(out: &Path, name: &str) -> Vec<PathBuf> {
    let track_csv = crate::names::beside(out, name, crate::names::TRACK_CSV);
    vec![
        ProcessJob::sidecar(&track_csv),
        ProcessJob::posture_output(&track_csv),
        crate::names::beside(out, name, crate::names::COMPARE_JSON),
        crate::names::beside(out, name, crate::names::RESIDUALS_CSV),
        track_csv,
    ]
}

/// The stamp file beside a video's outputs, holding its key and its summary entry; written
/// last, so that its presence means every output of the video is complete.
fn stamp_path(out: &Path, name: &str) -> PathBuf {
    crate::names::beside(out, name, crate::names::BATCH_JSON)
}

/// What the caller sees of a running batch (progress bars, log lines).
pub trait BatchHooks: Sync {
    /// A video starts; the returned closure receives frame increments.
    fn start(&self, _video: &Path, _frames: usize) -> Box<dyn Fn(usize) + Sync + Send> {
        Box::new(|_| {})
    }
    /// A video is done (computed, reused or failed).
    fn finish(&self, _entry: &Entry) {}
    /// The diagnosis across the batch's `runs` compared runs starts (`reused`: its runs are
    /// unchanged and the previous one is kept, nothing is computed).
    fn diagnosis_start(&self, _runs: usize, _reused: bool) {}
    /// The diagnosis is done, after `seconds`.
    fn diagnosis_done(&self, _seconds: f64) {}
}

/// No output at all.
impl BatchHooks for () {}

/// A video that failed with unchanged inputs would fail again: its entry is stamped with the
/// reason (no outputs), so that a rerun reuses it.
fn failed(mut e: Entry, reason: String, stamp: &Path) -> Entry {
    e.reason = reason;
    if let Ok(st) = Stamp::of(&e, &[]) {
        let _ = atomic_write_str(
            stamp,
            &serde_json::to_string_pretty(&st).unwrap_or_default(),
        );
    }
    e
}

fn process_one(video: &Path, job: &BatchJob, workers: usize, hooks: &dyn BatchHooks) -> Entry {
    let out = &job.out;
    let name = output_name(&job.videos, video);
    let track_csv = crate::names::beside(out, &name, crate::names::TRACK_CSV);
    let mut e = Entry {
        video: video.to_path_buf(),
        status: EntryStatus::Failed,
        reason: String::new(),
        recomputed: false,
        frames: 0,
        ok: 0,
        interpolated: 0,
        rejected: 0,
        missing: 0,
        gait: String::new(),
        position_rmse_m: None,
        speed_ratio: None,
        noise_floor_m: None,
        track_csv: track_csv.clone(),
        key: String::new(),
    };
    if !video.is_file() {
        e.reason = format!(
            "{}: no such video (listed in the manifest); the other videos are processed",
            video.display()
        );
        return e;
    }
    let calib = match Calibration::locate(video, None) {
        Ok(c) => c,
        Err(err) => {
            e.reason = err.to_string();
            return e;
        }
    };
    // The run description, read once (with its model) for the key, the tracker and the
    // comparison; one that cannot be read fails the video (after the key: reused while the
    // inputs are unchanged).
    let run_path = locate_run(video, None).ok();
    let run = run_path.as_deref().map(|p| job.specs.get(p));
    let named = match &run {
        Some(Ok(r)) => r.named_files(),
        _ => Vec::new(),
    };
    let key = match input_key(video, &calib, run_path.as_deref(), &named, &job.config) {
        Ok(k) => k,
        Err(r) => {
            e.reason = r.to_string();
            return e;
        }
    };
    e.key = key.clone();
    let stamp = stamp_path(out, &name);
    if !job.force {
        if let Some(prev) = std::fs::read_to_string(&stamp)
            .ok()
            .and_then(|t| serde_json::from_str::<Stamp>(&t).ok())
            // A failure with unchanged inputs would fail again: it is reused too.
            .filter(|p| {
                p.entry.key == key
                    && (p.entry.status != EntryStatus::Ok
                        || (p.entry.track_csv.is_file() && p.outputs_intact()))
            })
        {
            return Entry {
                recomputed: false,
                ..prev.entry
            };
        }
    }
    let outputs = outputs_of(out, &name);
    e.recomputed = true;
    let run = match run.transpose() {
        Ok(r) => r,
        Err(err) => return failed(e, err.to_string(), &stamp),
    };
    let mut track = job.config.track;
    if let Some(r) = &run {
        track.travel = r.expected_travel();
    }
    let pjob = ProcessJob {
        input: video.to_path_buf(),
        calib,
        output: track_csv.clone(),
        overlay: None,
        edges: job.config.edges,
        track,
        fps: None,
        run: run.as_deref().cloned(),
    };
    let frames = crate::vision::pipeline::probe(video)
        .map(|i| i.frame_count)
        .unwrap_or(0);
    let tick = hooks.start(video, frames);
    let done = match crate::jobs::process::process_with_workers(&pjob, &*tick, Some(workers)) {
        Ok(d) => d,
        Err(err) => return failed(e, err.to_string(), &stamp),
    };
    let c = &done.sidecar.counts;
    e.frames = done.sidecar.input.frames;
    e.ok = c["ok"];
    e.interpolated = c["interpolated"];
    e.rejected = c["rejected"];
    e.missing = c["missing"];
    if let Some(rf) = &run {
        let compared = Run::load_with(&track_csv, rf)
            .map_err(anyhow::Error::from)
            .and_then(|r| {
                let res = crate::names::beside(out, &name, crate::names::RESIDUALS_CSV);
                let o = compare(&r, &res, None)?;
                atomic_write_str(
                    &crate::names::beside(out, &name, crate::names::COMPARE_JSON),
                    &serde_json::to_string_pretty(&o.json).unwrap_or_default(),
                )
                .map_err(anyhow::Error::from)?;
                Ok((r.gait_name.clone(), o.comparison.metrics))
            });
        match compared {
            Ok((g, m)) => {
                e.gait = g;
                e.position_rmse_m = Some(m.position_rmse_m);
                e.speed_ratio = m.speed_ratio;
                e.noise_floor_m = Some(m.noise_floor_m);
            }
            // Tracking succeeded and its outputs are written: the video is not failed
            // because its comparison could not run; the summary says why there is none.
            Err(r) => {
                e.reason = format!("tracked; the comparison was not made: {r}");
            }
        }
    }
    if e.gait.is_empty() {
        // No comparison this time: an earlier run's must not pass for this one's.
        for stale in [crate::names::COMPARE_JSON, crate::names::RESIDUALS_CSV] {
            let _ = std::fs::remove_file(crate::names::beside(out, &name, stale));
        }
    }
    if e.ok == 0 {
        e.reason = done.sidecar.nothing_tracked();
        return e; // no stamp: nothing worth keeping; the next run tries again
    }
    e.status = EntryStatus::Ok;
    if let Err(err) = Stamp::of(&e, &outputs).and_then(|st| {
        atomic_write_str(
            &stamp,
            &serde_json::to_string_pretty(&st).unwrap_or_default(),
        )
        .map_err(anyhow::Error::from)
    }) {
        e.status = EntryStatus::Failed;
        e.reason = err.to_string();
    }
    e
}

/// Run the batch.
pub fn run_batch(job: &BatchJob, hooks: &dyn BatchHooks) -> anyhow::Result<Summary> {
    std::fs::create_dir_all(&job.out).map_err(|e| {
        anyhow::anyhow!(
            "{}: cannot create the output folder: {e}",
            job.out.display()
        )
    })?;
    let _lock = lock_out(&job.out)?;
    remove_stale_temporaries(&job.out);
    let selected: Vec<PathBuf> = match job.shard {
        Some(s) => job
            .videos
            .iter()
            .enumerate()
            .filter(|(i, _)| i % s.count == s.index - 1)
            .map(|(_, v)| v.clone())
            .collect(),
        None => job.videos.clone(),
    };
    let jobs = job.jobs.max(1);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = (cores / jobs).max(1);
    // `jobs` plain threads take the next video when they finish one: at most `jobs` videos
    // are ever in flight (a rayon pool would let a thread that waits for its video's
    // detector steal the next video), so a kill loses at most `jobs` videos' work.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(Vec::with_capacity(selected.len()));
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(selected.len()) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(v) = selected.get(i) else { break };
                let e = process_one(v, job, workers, hooks);
                hooks.finish(&e);
                done.lock().unwrap_or_else(|p| p.into_inner()).push(e);
            });
        }
    });
    let entries = done.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut summary = summarize(
        entries,
        job.shard.map(|s| format!("{}/{}", s.index, s.count)),
    );
    summary.split_of = job.shard.map(|_| SplitOf::of(&job.videos));
    summary.diagnosis = diagnose_batch(&job.out, &summary.videos, &job.specs, hooks);
    write_summary(&job.out, &summary)?;
    Ok(summary)
}

/// Diagnose across every compared run of the batch (at least two), reusing the previous
/// diagnosis when none of its runs changed. A failure of the diagnosis is its verdict, never
/// the batch's failure.
pub fn diagnose_batch(
    out: &Path,
    videos: &[Entry],
    specs: &RunSpecs,
    hooks: &dyn BatchHooks,
) -> Option<BatchDiagnosis> {
    let compared: Vec<&Entry> = videos
        .iter()
        .filter(|e| e.status == EntryStatus::Ok && !e.gait.is_empty())
        .collect();
    if compared.len() < 2 {
        return None;
    }
    let mut h = Sha256::new();
    for e in &compared {
        h.update(e.key.as_bytes());
    }
    let key = format!("{:x}", h.finalize());
    let json = out.join("diagnosis.json");
    let previous = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Summary>(&t).ok())
        .and_then(|s| s.diagnosis)
        .filter(|d| d.key == key && json.exists());
    hooks.diagnosis_start(compared.len(), previous.is_some());
    if previous.is_some() {
        return previous;
    }
    let started = std::time::Instant::now();
    let runs: anyhow::Result<Vec<Run>> = compared
        .iter()
        .map(|e| {
            let rf = locate_run(&e.video, None).map_err(anyhow::Error::from)?;
            let spec = specs.get(&rf)?;
            Run::load_with(&e.track_csv, &spec).map_err(anyhow::Error::from)
        })
        .collect();
    let mu = crate::estimate::model::Param::parse("mu_w").expect("mu_w is a body parameter");
    let (selected, verdict) = match runs
        .and_then(|r| Ok(crate::estimate::diagnose::diagnose(&r, &[mu], 3)?))
    {
        Ok(d) => {
            let j = crate::report::diagnosis::to_json(&d);
            let _ = atomic_write_str(&json, &serde_json::to_string_pretty(&j).unwrap_or_default());
            (d.selected, d.verdict)
        }
        Err(e) => (vec![], vec![format!("the diagnosis could not run: {e}")]),
    };
    hooks.diagnosis_done(started.elapsed().as_secs_f64());
    Some(BatchDiagnosis {
        runs: compared.iter().map(|e| e.video.clone()).collect(),
        selected,
        verdict,
        key,
        json,
    })
}

/// Hold `out` for this batch: an advisory lock on `out/.batch.lock`, which the system
/// releases when the process ends however it ends. A second batch (or merge) into the same
/// folder would redo the work and remove the first's temporaries; it is refused.
fn lock_out(out: &Path) -> anyhow::Result<std::fs::File> {
    let path = out.join(".batch.lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| anyhow::anyhow!("{}: cannot create the lock file: {e}", path.display()))?;
    match f.try_lock() {
        Ok(()) => Ok(f),
        Err(std::fs::TryLockError::WouldBlock) => Err(anyhow::anyhow!(
            "{}: another batch is writing into this folder (it holds {}); wait for it to finish or give another --out",
            out.display(),
            path.display()
        )),
        Err(std::fs::TryLockError::Error(e)) => Err(anyhow::anyhow!(
            "{}: cannot lock: {e}",
            path.display()
        )),
    }
}

/// A batch killed mid-way (SIGKILL cannot be caught) leaves its temporary files: hidden
/// `.eeltrack-*` files in the output folder, never an output. The next run removes them.
fn remove_stale_temporaries(dir: &Path) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(".eeltrack-") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Counts over entries, sorted by video path.
pub fn summarize(mut videos: Vec<Entry>, shard: Option<String>) -> Summary {
    videos.sort_by(|a, b| a.video.cmp(&b.video));
    Summary {
        succeeded: videos
            .iter()
            .filter(|e| e.status == EntryStatus::Ok)
            .count(),
        failed: videos
            .iter()
            .filter(|e| e.status != EntryStatus::Ok)
            .count(),
        recomputed: videos.iter().filter(|e| e.recomputed).count(),
        videos,
        shard,
        split_of: None,
        tool_version: env!("CARGO_PKG_VERSION").into(),
        diagnosis: None,
    }
}

/// `summary.json` and `summary.csv` in `dir`.
pub fn write_summary(dir: &Path, s: &Summary) -> anyhow::Result<()> {
    atomic_write_str(
        &dir.join("summary.json"),
        &serde_json::to_string_pretty(s).unwrap_or_default(),
    )
    .map_err(anyhow::Error::from)?;
    atomic_write(&dir.join("summary.csv"), |w| -> Result<(), csv::Error> {
        let mut wr = csv::Writer::from_writer(w);
        wr.write_record([
            "video",
            "status",
            "reason",
            "recomputed",
            "frames",
            "ok",
            "interpolated",
            "rejected",
            "missing",
            "gait",
            "position_rmse_m",
            "speed_ratio",
            "noise_floor_m",
        ])?;
        let f = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
        for e in &s.videos {
            wr.write_record([
                e.video.display().to_string(),
                e.status.to_string(),
                e.reason.clone(),
                e.recomputed.to_string(),
                e.frames.to_string(),
                e.ok.to_string(),
                e.interpolated.to_string(),
                e.rejected.to_string(),
                e.missing.to_string(),
                e.gait.clone(),
                f(e.position_rmse_m),
                f(e.speed_ratio),
                f(e.noise_floor_m),
            ])?;
        }
        wr.flush()?;
        Ok(())
    })
    .map_err(anyhow::Error::from)
}

/// Join shard summaries (each `DIR/summary.json`) into one.
pub fn merge(dirs: &[PathBuf]) -> anyhow::Result<Summary> {
    let mut all = Vec::new();
    let mut shards: Vec<(Shard, Option<SplitOf>, &PathBuf)> = Vec::new();
    let mut seen: Vec<PathBuf> = Vec::new();
    for d in dirs {
        let canonical = d.canonicalize().unwrap_or_else(|_| d.clone());
        if seen.contains(&canonical) {
            anyhow::bail!(
                "--merge {}: the same shard folder is given twice; give each shard once",
                d.display()
            );
        }
        seen.push(canonical);
        let p = d.join("summary.json");
        let text =
            std::fs::read_to_string(&p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        let s: Summary = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not a batch summary: {e}", p.display()))?;
        let shard: Shard = s
            .shard
            .as_deref()
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: not a shard's summary (no `shard`): --merge joins the folders of `batch --shard I/N`",
                    p.display()
                )
            })?
            .parse()
            .map_err(|e: ShardError| anyhow::anyhow!("{}: {e}", p.display()))?;
        // A shard's outputs live beside its summary: resolve them there, wherever the
        // shard's folder was written from or has moved to since.
        for mut e in s.videos {
            if let Some(name) = e.track_csv.file_name() {
                e.track_csv = d.join(name);
            }
            if e.status == EntryStatus::Ok && !e.track_csv.is_file() {
                anyhow::bail!(
                    "{}: the summary lists {} as tracked, but its track {} is not there: merge complete shard folders (the summaries and every output)",
                    p.display(),
                    e.video.display(),
                    e.track_csv.display()
                );
            }
            all.push(e);
        }
        shards.push((shard, s.split_of, d));
    }
    check_split(&shards)?;
    all.sort_by(|a, b| a.video.cmp(&b.video));
    all.dedup_by(|a, b| a.video == b.video);
    Ok(summarize(all, None))
}

/// The shards of a merge form exactly one complete split of one video list: one N, every
/// index 1…N once, the same list (when the summaries say which).
fn check_split(shards: &[(Shard, Option<SplitOf>, &PathBuf)]) -> anyhow::Result<()> {
    let Some((first, split, dir)) = shards.first() else {
        anyhow::bail!("--merge: no shard folders given");
    };
    for (s, sp, d) in shards {
        if s.count != first.count {
            anyhow::bail!(
                "--merge: {} is shard {}/{} but {} is shard {}/{}: shards of different splits do not make one batch",
                dir.display(),
                first.index,
                first.count,
                d.display(),
                s.index,
                s.count
            );
        }
        if let (Some(a), Some(b)) = (split, sp) {
            if a != b {
                anyhow::bail!(
                    "--merge: {} and {} are shards of different video lists ({} and {} videos): merge the shards of one batch",
                    dir.display(),
                    d.display(),
                    a.videos,
                    b.videos
                );
            }
        }
    }
    for i in 1..=first.count {
        let with: Vec<&PathBuf> = shards
            .iter()
            .filter(|(s, _, _)| s.index == i)
            .map(|(_, _, d)| *d)
            .collect();
        match with.len() {
            0 => anyhow::bail!(
                "--merge: shard {i}/{} is missing (given: {}); merge all {} shards",
                first.count,
                shards
                    .iter()
                    .map(|(s, _, d)| format!("{} = {}/{}", d.display(), s.index, s.count))
                    .collect::<Vec<_>>()
                    .join(", "),
                first.count
            ),
            1 => {}
            _ => anyhow::bail!(
                "--merge: shard {i}/{} is given twice ({}); give each shard once",
                first.count,
                with.iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
    Ok(())
}

/// [`merge`], then the diagnosis across all shards' compared runs, written into `out`.
pub fn merge_into(dirs: &[PathBuf], out: &Path) -> anyhow::Result<Summary> {
    // The joined summary and diagnosis would replace a shard's own.
    let out_c = out.canonicalize().unwrap_or_else(|_| out.to_path_buf());
    if let Some(d) = dirs
        .iter()
        .find(|d| d.canonicalize().unwrap_or_else(|_| d.to_path_buf()) == out_c)
    {
        anyhow::bail!(
            "--out {} is one of the shards being merged ({}): its summary and diagnosis would be overwritten; give another --out",
            out.display(),
            d.display()
        );
    }
    let _lock = lock_out(out)?;
    let mut s = merge(dirs)?;
    s.diagnosis = diagnose_batch(out, &s.videos, &RunSpecs::default(), &());
    write_summary(out, &s)?;
    Ok(s)
}

/// The track's sidecar, when it has one.
fn sidecar_of(track_csv: &Path) -> Option<crate::vision::sidecar::SidecarRead> {
    crate::vision::sidecar::SidecarRead::read(&ProcessJob::sidecar(track_csv))
}

/// The warning of a track whose head could not be told from its tail (its sidecar's
/// `head_tail.ambiguous`), for the report (which names the video).
fn head_tail_warning(track_csv: &Path) -> Option<String> {
    sidecar_of(track_csv)?
        .head_tail
        .filter(|h| h.ambiguous)
        .map(|_| crate::jobs::process::AMBIGUOUS_HEAD.to_string())
}

/// The frames of a track that are not `ok`, grouped by status and reason, from its sidecar's
/// `issues` (empty when there is no sidecar).
fn non_ok_frames(track_csv: &Path) -> Vec<(String, Vec<usize>)> {
    let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
    let issues = sidecar_of(track_csv).and_then(|s| s.issues);
    for i in issues.into_iter().flatten() {
        let key = format!("{} ({})", i.status, i.reason);
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(g) => g.1.push(i.frame),
            None => groups.push((key, vec![i.frame])),
        }
    }
    groups
}

/// The batch's report (see [`crate::report::experiment`]): every video's tracking quality
/// and QA frame, its path against the baseline model's and the diagnosed model's, where the
/// model fails, the diagnosis with its error ladder, and the models on the video as stills.
/// Returns the path of `report.html`.
///
/// A report whose inputs are unchanged (the build, the summary, the diagnosis, and every
/// track, sidecar and run description it reads: `report_key`) and whose files are all
/// still there, unchanged, is not rebuilt: `report.stamp.json` in `dir` holds the key and
/// each file's SHA-256, and is written last.
pub fn report(dir: &Path, s: &Summary, specs: &RunSpecs) -> anyhow::Result<PathBuf> {
    let html = dir.join("report.html");
    let stamp_file = dir.join(REPORT_STAMP);
    let key = report_key(s, specs)?;
    let stored: Option<ReportStamp> = std::fs::read_to_string(&stamp_file)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    if let Some(st) = stored {
        let intact = st
            .files
            .iter()
            .all(|(p, h)| sha256_file(&dir.join(p)).is_ok_and(|x| &x == h));
        if st.key == key && intact && st.files.iter().any(|(p, _)| dir.join(p) == html) {
            return Ok(html);
        }
    }
    // Rebuilt: the old stamp goes first, so that an interrupted rebuild is never taken for
    // an up-to-date report.
    if stamp_file.exists() {
        std::fs::remove_file(&stamp_file)
            .map_err(|e| anyhow::anyhow!("{}: {e}", stamp_file.display()))?;
    }
    let written = build_report(dir, s, specs)?;
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))? {
        let entry = entry.map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        let name = entry.file_name();
        let path = entry.path();
        if name == REPORT_STAMP || !path.is_file() || name.to_string_lossy().starts_with('.') {
            continue;
        }
        let h = sha256_file(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        files.push((PathBuf::from(name), h));
    }
    files.sort();
    let stamp = ReportStamp { key, files };
    atomic_write_str(
        &stamp_file,
        &serde_json::to_string_pretty(&stamp).unwrap_or_default(),
    )?;
    Ok(written)
}

/// The report folder's stamp: [`report_key`] and the SHA-256 of every file in the folder
/// (names relative to it) when the report was written.
const REPORT_STAMP: &str = "report.stamp.json";

#[derive(Debug, Serialize, Deserialize)]
struct ReportStamp {
    key: String,
    files: Vec<(PathBuf, String)>,
}

/// What a batch report is made of, in one SHA-256: the build; the summary, less whether this
/// invocation computed each video (a rerun with nothing changed says 0 where the first run
/// said 10); the diagnosis JSON; each video's track and sidecar (the sidecar holds the
/// video's own hash) and its run description with the files it names.
fn report_key(s: &Summary, specs: &RunSpecs) -> anyhow::Result<String> {
    let mut v = serde_json::to_value(s)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("recomputed");
        if let Some(videos) = o.get_mut("videos").and_then(|x| x.as_array_mut()) {
            for e in videos.iter_mut().filter_map(|e| e.as_object_mut()) {
                e.remove("recomputed");
            }
        }
    }
    // A reused entry is read back from its stamp, whose decimal text does not always return
    // the last bit of a float: numbers enter the key at 12 significant digits.
    fn rounded(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Number(n) if !(n.is_i64() || n.is_u64()) => {
                if let Some(x) = n.as_f64() {
                    *v = serde_json::Value::String(format!("{x:.11e}"));
                }
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(rounded),
            serde_json::Value::Object(o) => o.values_mut().for_each(rounded),
            _ => {}
        }
    }
    rounded(&mut v);
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(build_id().as_bytes());
    h.update(v.to_string().as_bytes());
    let mut files: Vec<PathBuf> = s.diagnosis.iter().map(|d| d.json.clone()).collect();
    for e in &s.videos {
        files.push(e.track_csv.clone());
        files.push(ProcessJob::sidecar(&e.track_csv));
        if let Ok(rf) = locate_run(&e.video, None) {
            if let Ok(spec) = specs.get(&rf) {
                files.extend(spec.named_files());
            }
            files.push(rf);
        }
    }
    for f in files {
        h.update(f.to_string_lossy().as_bytes());
        // A file that is not there is part of the key too (as its absence).
        match std::fs::read(&f) {
            Ok(bytes) => h.update(Sha256::digest(&bytes)),
            Err(_) => h.update(b"(missing)"),
        }
    }
    Ok(format!("{:x}", h.finalize()))
}

fn build_report(dir: &Path, s: &Summary, specs: &RunSpecs) -> anyhow::Result<PathBuf> {
    use crate::estimate::fit::{fit, FitSetup};
    use crate::estimate::metrics::compare_run;
    use crate::estimate::model::{Model, Nuisance, Param};
    use crate::report::diagnosis::DiagnosisDoc;
    use crate::report::experiment::{write_experiment_report, Experiment, RunSection};
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let doc: Option<DiagnosisDoc> = s.diagnosis.as_ref().and_then(|d| {
        let text = std::fs::read_to_string(&d.json).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).ok()?;
        DiagnosisDoc::from_json(&v).ok()
    });
    let diagnosis_problem = match (&s.diagnosis, &doc) {
        (None, _) => Some("fewer than two videos were compared with a simulation".to_string()),
        (Some(d), None) => Some(d.verdict.join(" ")),
        _ => None,
    };
    let after_label = doc
        .as_ref()
        .filter(|d| !d.selected.is_empty())
        .map(|d| format!("+ {}", d.selected.join(" + ")));
    let with_params = |mut m: Model, params: &crate::estimate::diagnose::ParamValues| {
        for (name, v) in params {
            if let Some(p) = Param::parse(name) {
                p.set(&mut m, v.value);
            }
        }
        m
    };
    // The model fixed, its nuisance parameters (gait phase, initial pose) fitted to the run.
    let compare_with = |run: &Run, m: Model| -> anyhow::Result<(Comparison, Model, Nuisance)> {
        let f = fit(&FitSetup::new(std::slice::from_ref(run), vec![m]))?;
        let c = compare_run(run, &f.models[0], &f.nuisance[0])?;
        Ok((c, f.models[0].clone(), f.nuisance[0]))
    };
    let mut sections = Vec::new();
    let all: Vec<PathBuf> = s.videos.iter().map(|e| e.video.clone()).collect();
    for e in &s.videos {
        let name = output_name(&all, &e.video);
        let mut r = RunSection {
            name: name.clone(),
            video: e
                .video
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            gait: e.gait.clone(),
            frames: e.frames,
            ok: e.ok,
            interpolated: e.interpolated,
            rejected: e.rejected,
            missing: e.missing,
            noise_floor_m: e.noise_floor_m,
            problem: (!e.reason.is_empty())
                .then(|| e.reason.clone())
                .or_else(|| head_tail_warning(&e.track_csv)),
            non_ok: non_ok_frames(&e.track_csv),
            qa_still: None,
            before: None,
            after: None,
            models_still: None,
        };
        if e.status == EntryStatus::Ok {
            let loaded = match locate_run(&e.video, None) {
                Ok(rf) if !e.gait.is_empty() => specs
                    .get(&rf)
                    .and_then(|spec| Run::load_with(&e.track_csv, &spec)),
                _ => Run::load(&e.track_csv, None, None),
            };
            match loaded {
                Err(err) => r.problem = Some(format!("cannot read its track: {err}")),
                Ok(run) => {
                    let frames: Vec<usize> = run.track.fixes.iter().map(|f| f.frame).collect();
                    if let Some(&mid) = frames.get(frames.len() / 2) {
                        let png = dir.join(format!("{name}.qa.png"));
                        match crate::jobs::overlay::qa_still(&run, mid, &png) {
                            Ok(()) => r.qa_still = Some(png),
                            Err(err) => r.problem = Some(format!("no QA frame: {err:#}")),
                        }
                    }
                    if !e.gait.is_empty() {
                        let base = doc.as_ref().map_or_else(
                            || run.model(),
                            |d| with_params(run.model(), &d.baseline.params),
                        );
                        let mut models = Vec::new();
                        match compare_with(&run, base) {
                            Ok((c, m, n)) => {
                                r.before = Some(c);
                                models.push(("baseline model".to_string(), m, n));
                            }
                            Err(err) => r.problem = Some(format!("cannot compare: {err:#}")),
                        }
                        if let (Some(d), Some(label), true) =
                            (&doc, &after_label, r.before.is_some())
                        {
                            match compare_with(&run, with_params(run.model(), d.final_params())) {
                                Ok((c, m, n)) => {
                                    r.after = Some(c);
                                    models.push((format!("model {label}"), m, n));
                                }
                                Err(err) => {
                                    r.problem =
                                        Some(format!("cannot compare the diagnosed model: {err:#}"))
                                }
                            }
                        }
                        if let (Some(&last), false) = (frames.last(), models.is_empty()) {
                            let png = dir.join(format!("{name}.models.png"));
                            let refs: Vec<(&str, &Model, &Nuisance)> =
                                models.iter().map(|(l, m, n)| (l.as_str(), m, n)).collect();
                            match crate::jobs::overlay::models_still(&run, &refs, last, &png) {
                                Ok(()) => r.models_still = Some(png),
                                Err(err) => {
                                    r.problem = Some(format!("no still of the models: {err:#}"))
                                }
                            }
                        }
                    }
                }
            }
        }
        sections.push(r);
    }
    let experiment = Experiment {
        title: "eeltrack: experiment report".into(),
        runs: &sections,
        diagnosis: doc.as_ref(),
        diagnosis_problem,
        after_label,
    };
    Ok(write_experiment_report(
        &experiment,
        dir,
        &serde_json::to_value(s).unwrap_or_default(),
    )?)
}
