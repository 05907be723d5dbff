//! Wall-clock time per stage of a process, the way rapier's pipeline counters keep it: one
//! [`Counters`] per process, stages named once, time added by running the stage through it.
//!
//! ```
//! let mut counters = output::timing::Counters::new(&["drying", "forces"]);
//! let sum: u64 = counters.time("drying", || (1..=10).sum());
//! assert_eq!(sum, 55);
//! counters.time("forces", || ());
//! assert!(counters.seconds("drying") >= 0.0);
//! let json = counters.to_json();
//! assert!(json.starts_with("{\n  \"drying\": "));
//! ```

use std::time::{Duration, Instant};

/// Accumulated wall-clock time of each named stage, in the order the stages were named.
#[derive(Clone, Debug, Default)]
pub struct Counters {
    stages: Vec<(&'static str, Duration)>,
}

impl Counters {
    /// Counters for `stages`, all at zero; the order is the order of `timings.json`.
    pub fn new(stages: &[&'static str]) -> Self {
        Self {
            stages: stages.iter().map(|&s| (s, Duration::ZERO)).collect(),
        }
    }

    /// Runs `work` and adds its wall-clock time to `stage` (named in [`Counters::new`] or, if
    /// not, appended as a new stage).
    pub fn time<R>(&mut self, stage: &'static str, work: impl FnOnce() -> R) -> R {
        let started = Instant::now();
        let result = work();
        self.add(stage, started.elapsed());
        result
    }

    /// Adds `elapsed` to `stage`.
    pub fn add(&mut self, stage: &'static str, elapsed: Duration) {
        match self.stages.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, total)) => *total += elapsed,
            None => self.stages.push((stage, elapsed)),
        }
    }

    /// Seconds spent in `stage` so far (0 for a stage never run).
    pub fn seconds(&self, stage: &str) -> f64 {
        self.stages
            .iter()
            .find(|(s, _)| *s == stage)
            .map_or(0.0, |(_, d)| d.as_secs_f64())
    }

    /// Every stage with its seconds, in order.
    pub fn stages(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.stages.iter().map(|&(s, d)| (s, d.as_secs_f64()))
    }

    /// `{"stage": seconds, ...}` as pretty JSON (the `timings.json` a peer writes into its work
    /// directory, PROTOCOL.md section 10).
    pub fn to_json(&self) -> String {
        let mut text = String::from("{");
        for (i, (stage, seconds)) in self.stages().enumerate() {
            if i > 0 {
                text.push(',');
            }
            text.push_str(&format!("\n  \"{stage}\": {seconds:?}"));
        }
        text.push_str(if self.stages.is_empty() { "}" } else { "\n}" });
        text
    }

    /// Writes [`Counters::to_json`] to `path` atomically.
    pub fn write_json(&self, path: &std::path::Path) -> std::io::Result<()> {
        crate::write_atomic(path, self.to_json().as_bytes())
    }
}

/// CPU seconds this process has used so far (user + system, all threads): on a shared machine
/// a fairer cost than wall time, which counts the time other jobs held the cores.
pub fn process_cpu_seconds() -> f64 {
    seconds_of(rustix::time::clock_gettime(
        rustix::time::ClockId::ProcessCPUTime,
    ))
}

/// CPU seconds the calling thread has used so far.
pub fn thread_cpu_seconds() -> f64 {
    seconds_of(rustix::time::clock_gettime(
        rustix::time::ClockId::ThreadCPUTime,
    ))
}

fn seconds_of(t: rustix::time::Timespec) -> f64 {
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// A JSON (or any serde) map `{"stage": seconds, ...}` in stage order, as [`Counters::to_json`].
impl serde::Serialize for Counters {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.stages())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn stages_accumulate_in_their_order_and_parse_as_json() {
        let mut c = Counters::new(&["a", "b"]);
        c.add("b", Duration::from_millis(250));
        c.add("a", Duration::from_millis(500));
        c.add("b", Duration::from_millis(250));
        c.add("late", Duration::from_secs(1));
        let order: Vec<_> = c.stages().collect();
        assert_eq!(order, [("a", 0.5), ("b", 0.5), ("late", 1.0)]);
        assert_eq!(c.seconds("missing"), 0.0);
        let json = c.to_json();
        assert_eq!(json, "{\n  \"a\": 0.5,\n  \"b\": 0.5,\n  \"late\": 1.0\n}");
        assert_eq!(Counters::default().to_json(), "{}");
        // The serde form (run.json embeds it) is the same document.
        assert_eq!(serde_json::to_string_pretty(&c).unwrap(), json);
    }

    #[test]
    fn cpu_clocks_count_work_and_not_sleep() {
        let (p0, t0) = (process_cpu_seconds(), thread_cpu_seconds());
        std::thread::sleep(Duration::from_millis(50));
        let (p1, t1) = (process_cpu_seconds(), thread_cpu_seconds());
        // Sleeping costs (almost) no CPU.
        assert!(t1 - t0 < 0.025, "thread CPU {t0} -> {t1} while asleep");
        // Work until the thread clock moved by 20 ms (however loaded the machine is): the
        // process clock, which counts this thread too, moved at least as much.
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut x = 1u64;
        while thread_cpu_seconds() - t1 < 0.02 {
            assert!(
                Instant::now() < deadline,
                "the thread CPU clock does not advance"
            );
            for _ in 0..10_000 {
                x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
            }
        }
        let p2 = process_cpu_seconds();
        assert!(
            p1 >= p0 && p2 - p1 >= 0.02 - 1e-3,
            "process CPU {p1} -> {p2}"
        );
    }
}
