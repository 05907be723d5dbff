//! Time and peak memory per stage of a command, for the summary a long command prints at its
//! end (`pnm-proc network`, `pnm-proc dry`): which stage held the most memory and how long it
//! took. Peak memory is the process's resident-set high-water mark (Linux `VmHWM`), reset at the
//! start of each stage (`/proc/self/clear_refs`), so a stage's peak is its own and not an
//! earlier stage's. Where `/proc` is unavailable the peaks are reported as unknown.
//!
//! ```
//! let mut meter = output::resources::StageMeter::default();
//! let n: u64 = meter.run("count", || (1..=10).sum());
//! assert_eq!(n, 55);
//! assert_eq!(meter.stages()[0].stage, "count");
//! assert!(meter.summary().starts_with("count "));
//! ```

use serde::Serialize;
use std::time::Instant;

/// The process's resident-set high-water mark in bytes (`VmHWM` of `/proc/self/status`), or
/// `None` where it cannot be read.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Resets the high-water mark to the current resident set (writes `5` to
/// `/proc/self/clear_refs`); false where that is not possible.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// What one stage used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageUse {
    /// The stage's name.
    pub stage: &'static str,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// CPU seconds of the process (all threads).
    pub cpu_s: f64,
    /// Peak resident memory during the stage, bytes (`None`: unknown, or not reset so the
    /// value would be an earlier stage's).
    pub peak_rss_bytes: Option<u64>,
}

/// The stages of a command in the order they ran.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageMeter {
    stages: Vec<StageUse>,
}

impl StageMeter {
    /// Runs `work` as stage `stage`, recording its wall and CPU time and its peak memory.
    pub fn run<R>(&mut self, stage: &'static str, work: impl FnOnce() -> R) -> R {
        let reset = reset_peak_rss();
        let (wall, cpu) = (Instant::now(), crate::timing::process_cpu_seconds());
        let result = work();
        self.stages.push(StageUse {
            stage,
            wall_s: wall.elapsed().as_secs_f64(),
            cpu_s: crate::timing::process_cpu_seconds() - cpu,
            peak_rss_bytes: peak_rss_bytes().filter(|_| reset),
        });
        result
    }

    /// The stages so far.
    pub fn stages(&self) -> &[StageUse] {
        &self.stages
    }

    /// One line per stage: `name  12.3 s wall, 11.9 s CPU, peak 1.23 GB`.
    pub fn summary(&self) -> String {
        let width = self.stages.iter().map(|s| s.stage.len()).max().unwrap_or(0);
        self.stages
            .iter()
            .map(|s| {
                let peak = s.peak_rss_bytes.map_or("unknown".to_string(), |b| {
                    format!("{:.3} GB", b as f64 / 1e9)
                });
                format!(
                    "{:<width$} {:>9.3} s wall, {:>9.3} s CPU, peak {peak}",
                    s.stage, s.wall_s, s.cpu_s
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stage that holds 64 MiB reports a peak of at least that much above a later stage
    /// that holds nothing: the reset makes each peak the stage's own.
    #[test]
    fn each_stage_reports_its_own_peak() {
        let mut meter = StageMeter::default();
        let size = 64 << 20;
        meter.run("big", || {
            let v = vec![1u8; size];
            std::hint::black_box(&v);
        });
        meter.run("small", || ());
        let [big, small] = meter.stages() else {
            panic!("two stages");
        };
        match (big.peak_rss_bytes, small.peak_rss_bytes) {
            (Some(b), Some(s)) => assert!(b >= s + size as u64 / 2, "{b} vs {s}"),
            // No /proc (not Linux): both unknown, never a stale value.
            (b, s) => assert_eq!((b, s), (None, None)),
        }
        assert!(big.wall_s >= 0.0 && big.cpu_s >= 0.0);
        assert_eq!(meter.summary().lines().count(), 2);
    }
}
