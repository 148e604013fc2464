//! Progress on the terminal: a bar with rate and ETA per video, and for a batch one per video
//! under an overall bar (log lines instead when stderr is not a terminal).

use eeltrack::jobs::batch::{BatchHooks, Entry, EntryStatus};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::Path;

/// A bar over `len` frames labelled `what`.
pub fn frames_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Progress of a batch of `videos` videos.
pub struct BatchProgress {
    multi: MultiProgress,
    overall: ProgressBar,
    terminal: bool,
    /// The diagnosis' spinner while it runs.
    diagnosis: std::sync::Mutex<Option<ProgressBar>>,
}

impl BatchProgress {
    /// Bars on a terminal, log lines otherwise.
    pub fn new(videos: usize) -> BatchProgress {
        use std::io::IsTerminal;
        let terminal = std::io::stderr().is_terminal();
        let multi = MultiProgress::new();
        let overall = multi.add(ProgressBar::new(videos as u64));
        overall.set_style(
            ProgressStyle::with_template("batch [{bar:40}] {pos}/{len} videos, ETA {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        if !terminal {
            overall.set_draw_target(ProgressDrawTarget::hidden());
        }
        BatchProgress {
            multi,
            overall,
            terminal,
            diagnosis: std::sync::Mutex::new(None),
        }
    }

    /// Clear the bars.
    pub fn done(&self) {
        self.overall.finish_and_clear();
    }
}

impl BatchHooks for BatchProgress {
    fn start(&self, video: &Path, frames: usize) -> Box<dyn Fn(usize) + Sync + Send> {
        if !self.terminal {
            eprintln!("batch: start {}", video.display());
            return Box::new(|_| {});
        }
        let pb = self.multi.insert_before(
            &self.overall,
            frames_bar(
                frames as u64,
                &video
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
        );
        Box::new(move |n| pb.inc(n as u64))
    }
    fn diagnosis_start(&self, runs: usize, reused: bool) {
        let what = if reused {
            format!("batch: diagnosis of the {runs} compared runs is up to date (their inputs are unchanged): kept")
        } else {
            format!("batch: diagnosing the {runs} compared runs (the physics search: minutes for many runs)")
        };
        if !self.terminal || reused {
            self.line(what);
            return;
        }
        let pb = self.multi.add(ProgressBar::new_spinner());
        pb.set_style(
            ProgressStyle::with_template("{spinner} {msg} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        pb.set_message(what);
        pb.enable_steady_tick(std::time::Duration::from_millis(200));
        if let Ok(mut d) = self.diagnosis.lock() {
            *d = Some(pb);
        }
    }
    fn diagnosis_done(&self, seconds: f64) {
        if let Some(pb) = self.diagnosis.lock().ok().and_then(|mut d| d.take()) {
            pb.finish_and_clear();
        }
        self.line(format!("batch: diagnosis done in {seconds:.1} s"));
    }
    fn finish(&self, e: &Entry) {
        self.overall.inc(1);
        let what = if e.status == EntryStatus::Ok {
            if e.recomputed {
                "done"
            } else {
                "up to date"
            }
        } else {
            "FAILED"
        };
        let line = format!(
            "batch: {what} {}{}",
            e.video.display(),
            if e.reason.is_empty() {
                String::new()
            } else {
                format!(": {}", e.reason)
            }
        );
        self.line(line);
    }
}

impl BatchProgress {
    /// A log line: above the bars on a terminal, on stderr otherwise.
    fn line(&self, line: String) {
        if self.terminal {
            self.multi.println(line).ok();
        } else {
            eprintln!("{line}");
        }
    }
}
