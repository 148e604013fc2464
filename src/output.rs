//! Writing results safely: every file is written to a temporary file in the destination's
//! folder and renamed into place, so an interrupted or failed run never leaves a half-written
//! or half-overwritten output.

use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
#[error("{}: cannot write: {message}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    pub message: String,
}

/// Whether two paths name the same file: the same file once resolved when both exist, else
/// the same absolute path.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        (Err(_), Err(_)) => std::path::absolute(a).ok() == std::path::absolute(b).ok(),
        _ => false,
    }
}

/// Refuse a job's outputs before any work: none may name one of its inputs or another of its
/// outputs, and none may replace anything but a regular file (a device node, a folder, a
/// fifo, a symbolic link). `what` names, for each output, the flag that sets it.
pub fn check_outputs(outputs: &[(&Path, &str)], inputs: &[&Path]) -> Result<(), WriteError> {
    for (k, (out, flag)) in outputs.iter().enumerate() {
        let err = |message: String| WriteError {
            path: out.to_path_buf(),
            message,
        };
        if let Some(inp) = inputs.iter().find(|i| same_file(i, out)) {
            return Err(err(format!(
                "this output would overwrite the input {}; choose another {flag}",
                inp.display()
            )));
        }
        if let Some((other, oflag)) = outputs[..k].iter().find(|(o, _)| same_file(o, out)) {
            return Err(err(format!(
                "{flag} and {oflag} name the same file {}; give them different paths",
                other.display()
            )));
        }
        check_replaceable(out)?;
    }
    Ok(())
}

/// An output may replace only a regular file (or nothing).
pub fn check_replaceable(path: &Path) -> Result<(), WriteError> {
    let kind = match std::fs::symlink_metadata(path) {
        Err(_) => return Ok(()),
        Ok(m) if m.file_type().is_file() => return Ok(()),
        Ok(m) if m.file_type().is_dir() => "a folder",
        Ok(m) if m.file_type().is_symlink() => "a symbolic link",
        Ok(_) => "a device node, fifo or socket",
    };
    Err(WriteError {
        path: path.to_path_buf(),
        message: format!(
            "is {kind}, not a regular file; an output only ever replaces a regular file: give a file path"
        ),
    })
}

/// The temporaries being written (`.eeltrack-*` beside their outputs), so that an interrupt
/// can remove them: a temporary file removes itself when its writer drops it, but a process
/// killed by a signal drops nothing.
static TEMPORARIES: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// A temporary's entry in [`TEMPORARIES`], for as long as it lives.
#[derive(Debug)]
struct Registered(PathBuf);

impl Registered {
    fn new(path: &Path) -> Registered {
        TEMPORARIES
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(path.to_path_buf());
        Registered(path.to_path_buf())
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        let mut t = TEMPORARIES.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(i) = t.iter().position(|p| p == &self.0) {
            t.swap_remove(i);
        }
    }
}

/// On SIGINT or SIGTERM, remove every temporary being written and exit with 130 or 143 (128 +
/// the signal, as a shell reports it): an interrupted job leaves its finished outputs and
/// nothing else. Each executable calls it once, first.
pub fn remove_temporaries_on_signal() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            let list = TEMPORARIES
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone();
            for p in list {
                let _ = std::fs::remove_file(p);
            }
            std::process::exit(128 + sig);
        }
    });
    Ok(())
}

/// A video output must name its container by its extension: `.avi` (Motion-JPEG) or `.mp4`
/// (MPEG-4). Checked before any work, so that a job does not fail at its end.
pub fn check_video_output(path: &Path, flag: &str) -> Result<(), WriteError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if ext == "avi" || ext == "mp4" {
        return Ok(());
    }
    Err(WriteError {
        path: path.to_path_buf(),
        message: format!(
            "{flag}: a video is written as a Motion-JPEG .avi or an MPEG-4 .mp4; give a path ending in .avi or .mp4"
        ),
    })
}

/// Write `path` atomically through `fill`.
pub fn atomic_write<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> Result<(), E>,
) -> Result<(), WriteError> {
    let err = |message: String| WriteError {
        path: path.to_path_buf(),
        message,
    };
    check_replaceable(path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".eeltrack-")
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|e| {
            err(format!(
                "cannot create a temporary file in {}: {e}",
                dir.display()
            ))
        })?;
    let _registered = Registered::new(tmp.path());
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        fill(&mut w).map_err(|e| err(e.to_string()))?;
        w.flush().map_err(|e| err(e.to_string()))?;
    }
    tmp.as_file().sync_all().map_err(|e| err(e.to_string()))?;
    make_readable(tmp.path());
    tmp.persist(path).map_err(|e| err(e.error.to_string()))?;
    Ok(())
}

/// Temporary files are created private (0600); a finished output gets the usual 0644.
fn make_readable(path: &Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644));
    }
    #[cfg(not(unix))]
    let _ = path;
}

/// Write a string atomically.
pub fn atomic_write_str(path: &Path, text: &str) -> Result<(), WriteError> {
    atomic_write(path, |w| w.write_all(text.as_bytes()))
}

/// A temporary file beside an output, for tools that must write by name (OpenCV's video
/// writer): removed when dropped, unless [`commit`] renamed it into place. Any early return
/// (a writer that cannot open, a failed frame) therefore leaves nothing behind.
#[derive(Debug)]
pub struct TempSibling {
    path: Option<tempfile::TempPath>,
    /// Dropped after `path` (fields drop in order): the file is gone before its entry.
    _registered: Registered,
}

impl TempSibling {
    pub fn path(&self) -> &Path {
        self.path.as_deref().unwrap_or(Path::new(""))
    }
}

impl std::ops::Deref for TempSibling {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<Path> for TempSibling {
    fn as_ref(&self) -> &Path {
        self.path()
    }
}

/// A temporary path beside `path`; rename it with [`commit`] once complete. The name keeps
/// the extension, which picks the container.
pub fn temp_sibling(path: &Path) -> Result<TempSibling, WriteError> {
    check_replaceable(path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(".eeltrack-")
        .suffix(&ext)
        .tempfile_in(&dir)
        .map_err(|e| WriteError {
            path: path.to_path_buf(),
            message: format!("cannot create a temporary file in {}: {e}", dir.display()),
        })?;
    let registered = Registered::new(tmp.path());
    Ok(TempSibling {
        path: Some(tmp.into_temp_path()),
        _registered: registered,
    })
}

/// Rename a finished temporary file into place (on failure the temporary is removed).
pub fn commit(mut tmp: TempSibling, path: &Path) -> Result<(), WriteError> {
    let t = tmp.path.take().ok_or_else(|| WriteError {
        path: path.to_path_buf(),
        message: "the temporary file was already committed".into(),
    })?;
    check_replaceable(path)?; // `t` drops (and is removed) on this return
    make_readable(&t);
    t.persist(path).map_err(|e| WriteError {
        path: path.to_path_buf(),
        message: e.error.to_string(),
    })?; // a failed persist hands `t` back inside the error, which drops it: removed
    Ok(())
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    std::io::copy(&mut f, &mut h)?;
    Ok(format!("{:x}", h.finalize()))
}
