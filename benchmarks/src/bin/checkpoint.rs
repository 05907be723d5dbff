//! Checkpoint benchmark (docs/restart.md): the cost of checkpoints on a whole coupled run, the
//! size and time of one checkpoint, and the cost of resuming, with the release binaries.
//!
//! `cargo run --release -p benchmarks --bin checkpoint -- [CONFIG] [--every-steps K]`
//! (default `configs/mono1000.toml`, K = 50; run `cargo build --release --workspace` first).
//! Runs CONFIG twice in this one call, without checkpoints and with one every K steps, and
//! prints both wall and CPU times (children's getrusage, more robust under load), their ratio,
//! the orchestrator's and each peer's `checkpoint` stage per checkpoint, the checkpoint's file
//! sizes, and the overhead this gives at the default interval (`[output] checkpoint_every_s`).
//! Then `run --resume` of the checkpointed directory: the time pnm-proc spends draining again
//! to the checkpoint.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn release_binary(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../target/release")
        .join(name)
}

/// CPU seconds (user + system) of all waited-for children so far: fields 16 and 17
/// (cutime, cstime) of /proc/self/stat, what getrusage(RUSAGE_CHILDREN) reports, in clock
/// ticks of USER_HZ = 100 on Linux.
fn children_cpu() -> f64 {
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

/// `config` with `[output]` checkpoint keys set and its relative input paths made absolute,
/// written into `dir`.
fn variant(config: &Path, dir: &Path, every_steps: u64) -> Result<PathBuf> {
    let base = config.parent().unwrap_or(Path::new("."));
    let mut table: toml::Table = toml::from_str(&std::fs::read_to_string(config)?)?;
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
    let output = table
        .entry("output")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .context("[output]")?;
    output.insert(
        "checkpoint_every_steps".into(),
        toml::Value::Integer(every_steps as i64),
    );
    output.insert("checkpoint_every_s".into(), toml::Value::Float(0.0));
    let path = dir.join(format!("every-{every_steps}.toml"));
    std::fs::write(&path, toml::to_string(&table)?)?;
    Ok(path)
}

struct Timed {
    wall: f64,
    cpu: f64,
    run: serde_json::Value,
}

fn orchestrator(args: &[&std::ffi::OsStr], out: &Path) -> Result<Timed> {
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
    let run = serde_json::from_str(&std::fs::read_to_string(out.join("run.json"))?)?;
    Ok(Timed { wall, cpu, run })
}

fn stage(run: &serde_json::Value, peer: Option<&str>, key: &str) -> f64 {
    let t = match peer {
        Some(p) => &run["peer_timings"][p],
        None => &run["timings"],
    };
    t.get(key).and_then(|v| v.as_f64()).unwrap_or(0.0)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut every = 50u64;
    let mut config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono1000.toml");
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--every-steps" {
            every = args.get(i + 1).context("--every-steps K")?.parse()?;
            i += 2;
        } else {
            config = PathBuf::from(&args[i]);
            i += 1;
        }
    }
    if !release_binary("orchestrator").exists() {
        bail!("run `cargo build --release --workspace` first");
    }
    let dir = std::env::temp_dir().join(format!("drysim-bench-checkpoint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let plain = variant(&config, &dir, 0)?;
    let checked = variant(&config, &dir, every)?;
    let (out_plain, out_checked) = (dir.join("plain"), dir.join("checked"));
    let run = |cfg: &Path, out: &Path| {
        orchestrator(
            &[
                "run".as_ref(),
                cfg.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            out,
        )
    };
    let a = run(&plain, &out_plain)?;
    let b = run(&checked, &out_checked)?;
    let steps = b.run["steps_completed"].as_u64().unwrap_or(0);
    let count = steps.saturating_sub(1) / every;
    println!("## {} ({steps} coupling steps)", config.display());
    println!(
        "no checkpoints:           wall {:8.2} s  cpu {:8.2} s",
        a.wall, a.cpu
    );
    println!(
        "every {every:5} steps ({count:3}): wall {:8.2} s  cpu {:8.2} s  ratio wall {:.4} cpu {:.4}",
        b.wall,
        b.cpu,
        b.wall / a.wall,
        b.cpu / a.cpu
    );
    let per = |s: f64| {
        if count > 0 {
            s / count as f64
        } else {
            f64::NAN
        }
    };
    let orch = stage(&b.run, None, "checkpoint");
    let pnm = stage(&b.run, Some("pnm-proc"), "checkpoint");
    let dem = stage(&b.run, Some("dem-proc"), "checkpoint");
    println!(
        "per checkpoint: orchestrator {:.4} s (peers' writes included), pnm-proc write {:.4} s, dem-proc write {:.4} s",
        per(orch),
        per(pnm),
        per(dem)
    );
    let newest = std::fs::read_dir(out_checked.join("checkpoints"))?
        .flatten()
        .map(|e| e.path())
        .max()
        .context("a checkpoint")?;
    for name in ["orchestrator.state", "pnm-proc.state", "dem-proc.state"] {
        let bytes = std::fs::metadata(newest.join(name))?.len();
        println!("{name:20} {:10} bytes", bytes);
    }
    let default_s = protocol::config::DEFAULT_CHECKPOINT_EVERY_S;
    println!(
        "overhead at the default interval ({default_s} s): {:.5} % of the wall time",
        100.0 * per(orch) / default_s
    );
    let c = orchestrator(
        &["run".as_ref(), "--resume".as_ref(), out_checked.as_os_str()],
        &out_checked,
    )?;
    println!(
        "resume from {}: pnm-proc drains again in {:.3} s; the rest of the run {:.2} s wall",
        newest.display(),
        stage(&c.run, Some("pnm-proc"), "checkpoint"),
        c.wall
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
