//! Finding and removing every iceoryx2 file of a run, to prove none is left behind.
//!
//! iceoryx2 keeps shared-memory segments in /dev/shm and service and node records in its root
//! directory (`/tmp/iceoryx2/` by default). All of a run's files carry its prefix
//! (`ds_<run id>_`), so they can be found by name after the iceoryx2 cleanup has run.

use crate::services::RunId;
use std::path::{Path, PathBuf};

/// Where the shared-memory segments live.
const SHM_DIR: &str = "/dev/shm";

/// The iceoryx2 root directory of a run's configuration.
pub fn iceoryx_root(run: &RunId) -> Option<PathBuf> {
    use iceoryx2::prelude::SemanticString;
    let config = run.iceoryx_config().ok()?;
    Some(PathBuf::from(
        String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned(),
    ))
}

/// Every file or directory of the run still present in /dev/shm or in the iceoryx2 root.
pub fn leftovers(run: &RunId) -> Vec<PathBuf> {
    let prefix = run.prefix();
    let mut found = Vec::new();
    collect(Path::new(SHM_DIR), &prefix, false, &mut found);
    if let Some(root) = iceoryx_root(run) {
        collect(&root, &prefix, true, &mut found);
    }
    found.sort();
    found
}

fn collect(dir: &Path, prefix: &str, recurse: bool, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if recurse && path.is_dir() {
            // Node directories are named by node id, not by prefix: one whose every entry
            // carries the run's prefix belongs to the run as a whole.
            if owned_by_run(&path, prefix) {
                found.push(path);
            } else {
                collect(&path, prefix, true, found);
            }
        }
    }
}

fn owned_by_run(dir: &Path, prefix: &str) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let mut any = false;
    for entry in entries.flatten() {
        if !entry.file_name().to_string_lossy().starts_with(prefix) {
            return false;
        }
        any = true;
    }
    any
}

/// Removes whatever [`leftovers`] finds; returns what was removed. Called after iceoryx2's own
/// cleanup, when no process of the run is alive any more, so removing both the segments and
/// their records together is safe.
pub fn remove_leftovers(run: &RunId) -> Vec<PathBuf> {
    let files = leftovers(run);
    for path in &files {
        let _ = if path.is_dir() {
            std::fs::remove_dir_all(path)
        } else {
            std::fs::remove_file(path)
        };
    }
    files
}
