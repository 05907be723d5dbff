//! Files the processes write into the results directory besides the tables: VTK frames for
//! ParaView and the rule that says at which coupling steps they are written.
//!
//! Every process that writes frames (the PNM: particles and pores; the DEM: bonds) applies the
//! same [`FrameSchedule`] to the saturation it sees with each coupling step, so the frames of
//! one step belong together without any extra message. Frames are optional for a DEM of your
//! own: the orchestrator lists in its `.pvd` series whatever frames exist.
//!
//! File names: `vtk/{kind}_{coupling step:06}.vtp` in the process' work directory, with kind
//! `particles`, `pores` or `bonds` ([`frame_file_name`]).

mod frames;
#[cfg(feature = "plots")]
pub mod plot;
mod vtk;

pub use frames::FrameSchedule;
pub use vtk::{DataArray, PolyData};

/// Frame kinds and the process that writes them.
pub const FRAME_KINDS: [(&str, &str); 3] = [
    ("particles", "pnm-proc"),
    ("pores", "pnm-proc"),
    ("bonds", "dem-proc"),
];

/// `vtk/{kind}_{step:06}.vtp`, relative to a process' work directory.
///
/// ```
/// assert_eq!(protocol::output::frame_file_name("bonds", 42), "vtk/bonds_000042.vtp");
/// ```
pub fn frame_file_name(kind: &str, coupling_step: u64) -> String {
    format!("vtk/{kind}_{coupling_step:06}.vtp")
}

/// The coupling step of a frame file name written by [`frame_file_name`], with its kind.
///
/// ```
/// assert_eq!(protocol::output::parse_frame_file_name("pores_000007.vtp"), Some(("pores", 7)));
/// assert_eq!(protocol::output::parse_frame_file_name("notes.txt"), None);
/// ```
pub fn parse_frame_file_name(name: &str) -> Option<(&str, u64)> {
    let stem = name.strip_suffix(".vtp")?;
    let (kind, step) = stem.rsplit_once('_')?;
    if step.len() < 6 || !step.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((kind, step.parse().ok()?))
}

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
