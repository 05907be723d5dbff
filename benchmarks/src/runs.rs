//! Whole coupled runs for the bench binaries that time them (`checkpoint`, `coupled`,
//! `two_way`): the release binaries, config variants, and CPU time of the children.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Path of a release binary of this workspace (`target/release/<name>`).
pub fn release_binary(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../target/release")
        .join(name)
}

/// Fails with the command to run when the release orchestrator has not been built.
pub fn require_release_build() -> Result<()> {
    let orchestrator = release_binary("orchestrator");
    if !orchestrator.exists() {
        bail!(
            "{} missing: run `cargo build --release --workspace` first",
            orchestrator.display()
        );
    }
    Ok(())
}

/// CPU seconds (user + system) of all waited-for children so far, their descendants included:
/// fields 16 and 17 (cutime, cstime) of /proc/self/stat, what getrusage(RUSAGE_CHILDREN)
/// reports, in clock ticks of USER_HZ = 100 on Linux.
pub fn children_cpu() -> f64 {
    const USER_HZ: f64 = 100.0;
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the command name start with field 3 (state).
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let field = |n: usize| {
        fields
            .get(n - 3)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (field(16) + field(17)) / USER_HZ
}

/// One key of a config variant: `[section] key = value`.
pub struct Override {
    /// Section name, e.g. `"coupling"`.
    pub section: &'static str,
    /// Key inside the section.
    pub key: &'static str,
    /// The value it gets.
    pub value: toml::Value,
}

/// `config` with `overrides` applied and its relative input paths made absolute, written into
/// `dir` as `<name>.toml`.
pub fn variant(config: &Path, dir: &Path, name: &str, overrides: &[Override]) -> Result<PathBuf> {
    let base = config.parent().unwrap_or(Path::new("."));
    let text =
        std::fs::read_to_string(config).with_context(|| format!("read {}", config.display()))?;
    let mut table: toml::Table = toml::from_str(&text)?;
    for (section, key) in [("run", "packing"), ("network", "boundary_layer_packing")] {
        if let Some(v) = table
            .get_mut(section)
            .and_then(|s| s.as_table_mut())
            .and_then(|s| s.get_mut(key))
        {
            if let Some(p) = v.as_str().filter(|p| !p.is_empty() && !p.starts_with('/')) {
                *v = toml::Value::String(base.join(p).canonicalize()?.display().to_string());
            }
        }
    }
    for o in overrides {
        table
            .entry(o.section)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .with_context(|| format!("[{}] is not a table", o.section))?
            .insert(o.key.into(), o.value.clone());
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&table)?)?;
    Ok(path)
}

/// A finished orchestrator call: its wall time, the CPU of the orchestrator and every process
/// it started, and its `run.json`.
pub struct Timed {
    /// Wall seconds of the call.
    pub wall: f64,
    /// CPU seconds (user + system) of the orchestrator and its children.
    pub cpu: f64,
    /// The results directory's `run.json`.
    pub run: serde_json::Value,
}

/// Runs the release orchestrator with `args` (logging at warn) and reads `out/run.json`.
pub fn orchestrator(args: &[&std::ffi::OsStr], out: &Path) -> Result<Timed> {
    let (cpu0, started) = (children_cpu(), Instant::now());
    let status = std::process::Command::new(release_binary("orchestrator"))
        .args(args)
        .env("DRYSIM_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .status()
        .context("start orchestrator")?;
    let (wall, cpu) = (started.elapsed().as_secs_f64(), children_cpu() - cpu0);
    if !status.success() {
        bail!(
            "orchestrator {args:?} failed ({status}); see {}",
            out.display()
        );
    }
    let text = std::fs::read_to_string(out.join("run.json")).context("run.json")?;
    Ok(Timed {
        wall,
        cpu,
        run: serde_json::from_str(&text)?,
    })
}

/// `orchestrator run CONFIG --out OUT`.
pub fn run_config(config: &Path, out: &Path) -> Result<Timed> {
    orchestrator(
        &[
            "run".as_ref(),
            config.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        out,
    )
}

/// A stage time of `run.json` (`timings`, or a peer's `peer_timings`), 0 when absent.
pub fn stage(run: &serde_json::Value, peer: Option<&str>, key: &str) -> f64 {
    let t = match peer {
        Some(p) => &run["peer_timings"][p],
        None => &run["timings"],
    };
    t.get(key).and_then(|v| v.as_f64()).unwrap_or(0.0)
}
