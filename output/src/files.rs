//! Writing result files so that a reader never sees half a file.

/// Writes `bytes` to `path` through a temporary file beside it and a rename, so a reader never
/// sees half a file; creates the directory if needed.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(tmp, path)
}
