//! Which coupling steps get VTK frames, and the frames' file names (PROTOCOL.md section 10).
//!
//! Every process that writes frames (the PNM: particles and pores; the DEM: bonds) applies the
//! same [`FrameSchedule`] to the saturation it sees with each coupling step, so the frames of
//! one step belong together without any extra message. Frames are optional for a DEM of your
//! own: the orchestrator lists in its `.pvd` series whatever frames exist.
//!
//! File names: `vtk/{kind}_{coupling step:06}.vtp` in the process' work directory, with kind
//! `particles`, `pores` or `bonds` ([`frame_file_name`]).

use crate::config::OutputConfig;

/// Decides, step by step, whether a coupling step gets a VTK frame: the first step, then the
/// first step at or below each multiple of the interval (0.9, 0.8, ... for 0.1), including
/// S = 0. Interval 0 means every step.
///
/// ```
/// use protocol::config::OutputConfig;
/// use protocol::frames::FrameSchedule;
/// let mut frames = FrameSchedule::new(&OutputConfig::default());
/// let frame: Vec<bool> = [1.0, 0.95, 0.9, 0.85, 0.62, 0.0].iter().map(|&s| frames.is_frame(s)).collect();
/// assert_eq!(frame, [true, false, true, false, true, true]);
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameSchedule {
    enabled: bool,
    interval: f64,
    last_bucket: Option<i64>,
}

/// Saturations within this of a multiple of the interval count as on it (0.9 / 0.1 is
/// 9.000000000000002 in floating point).
const BUCKET_TOLERANCE: f64 = 1e-9;

impl FrameSchedule {
    /// The schedule of `[output]`.
    pub fn new(cfg: &OutputConfig) -> Self {
        Self {
            enabled: cfg.vtk,
            interval: cfg.vtk_saturation_interval,
            last_bucket: None,
        }
    }

    /// Whether the next coupling step, at `saturation`, is a frame. Call once per step, in order.
    pub fn is_frame(&mut self, saturation: f64) -> bool {
        if !self.enabled {
            return false;
        }
        if self.interval <= 0.0 {
            return true;
        }
        let bucket = (saturation / self.interval - BUCKET_TOLERANCE).ceil() as i64;
        match self.last_bucket {
            Some(last) if bucket >= last => false,
            _ => {
                self.last_bucket = Some(bucket);
                true
            }
        }
    }
}

/// Frame kinds and the process that writes them.
pub const FRAME_KINDS: [(&str, &str); 3] = [
    ("particles", "pnm-proc"),
    ("pores", "pnm-proc"),
    ("bonds", "dem-proc"),
];

/// `vtk/{kind}_{step:06}.vtp`, relative to a process' work directory.
///
/// ```
/// assert_eq!(protocol::frames::frame_file_name("bonds", 42), "vtk/bonds_000042.vtp");
/// ```
pub fn frame_file_name(kind: &str, coupling_step: u64) -> String {
    format!("vtk/{kind}_{coupling_step:06}.vtp")
}

/// The coupling step of a frame file name written by [`frame_file_name`], with its kind.
///
/// ```
/// assert_eq!(protocol::frames::parse_frame_file_name("pores_000007.vtp"), Some(("pores", 7)));
/// assert_eq!(protocol::frames::parse_frame_file_name("notes.txt"), None);
/// ```
pub fn parse_frame_file_name(name: &str) -> Option<(&str, u64)> {
    let stem = name.strip_suffix(".vtp")?;
    let (kind, step) = stem.rsplit_once('_')?;
    if step.len() < 6 || !step.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((kind, step.parse().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schedule(interval: f64, vtk: bool) -> FrameSchedule {
        FrameSchedule::new(&OutputConfig {
            vtk_saturation_interval: interval,
            vtk,
            ..OutputConfig::default()
        })
    }

    #[test]
    fn one_frame_per_decile_of_a_slow_drying() {
        let mut f = schedule(0.1, true);
        let mut frames = Vec::new();
        for k in 0..=1000 {
            let s = 1.0 - k as f64 / 1000.0;
            if f.is_frame(s) {
                frames.push(k);
            }
        }
        assert_eq!(frames, (0..=10).map(|d| d * 100).collect::<Vec<_>>());
    }

    #[test]
    fn zero_interval_is_every_step_and_off_is_none() {
        let mut every = schedule(0.0, true);
        let mut off = schedule(0.1, false);
        for s in [1.0, 1.0, 0.5, 0.0] {
            assert!(every.is_frame(s));
            assert!(!off.is_frame(s));
        }
    }

    #[test]
    fn a_big_drop_gives_one_frame() {
        let mut f = schedule(0.1, true);
        assert!(f.is_frame(1.0));
        assert!(f.is_frame(0.55));
        assert!(!f.is_frame(0.51));
        assert!(f.is_frame(0.5));
    }
}
