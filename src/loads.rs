//! How often each input file was parsed in this process, by path: the evidence that a job
//! reads each of its inputs once (the run description, the model file). Counting costs one
//! lock per parse; nothing reads the counts but the tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

static COUNTS: Mutex<BTreeMap<PathBuf, usize>> = Mutex::new(BTreeMap::new());

fn key(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Count one parse of `path`.
pub fn parsed(path: &Path) {
    if let Ok(mut c) = COUNTS.lock() {
        *c.entry(key(path)).or_insert(0) += 1;
    }
}

/// How often `path` has been parsed in this process.
pub fn times_parsed(path: &Path) -> usize {
    COUNTS
        .lock()
        .map(|c| c.get(&key(path)).copied().unwrap_or(0))
        .unwrap_or(0)
}
