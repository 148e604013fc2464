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

/// Write `path` atomically through `fill`.
pub fn atomic_write<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> Result<(), E>,
) -> Result<(), WriteError> {
    let err = |message: String| WriteError {
        path: path.to_path_buf(),
        message,
    };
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

/// A temporary path beside `path` for tools that must write by name (OpenCV's video writer);
/// rename it with [`commit`] once complete. The name keeps the extension, which picks the
/// container.
pub fn temp_sibling(path: &Path) -> Result<PathBuf, WriteError> {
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
    let (_, p) = tmp.keep().map_err(|e| WriteError {
        path: path.to_path_buf(),
        message: e.error.to_string(),
    })?;
    Ok(p)
}

/// Rename a finished temporary file into place.
pub fn commit(tmp: &Path, path: &Path) -> Result<(), WriteError> {
    make_readable(tmp);
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        WriteError {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    })
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    std::io::copy(&mut f, &mut h)?;
    Ok(format!("{:x}", h.finalize()))
}
