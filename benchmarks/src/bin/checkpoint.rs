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

use anyhow::{Context, Result};
use benchmarks::runs::{self, Override};
use std::path::{Path, PathBuf};

/// `config` with `[output]` checkpoint every `every_steps` steps (0: none), written into `dir`.
fn variant(config: &Path, dir: &Path, every_steps: u64) -> Result<PathBuf> {
    runs::variant(
        config,
        dir,
        &format!("every-{every_steps}"),
        &[
            Override {
                section: "output",
                key: "checkpoint_every_steps",
                value: toml::Value::Integer(every_steps as i64),
            },
            Override {
                section: "output",
                key: "checkpoint_every_s",
                value: toml::Value::Float(0.0),
            },
        ],
    )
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
    runs::require_release_build()?;
    let dir = std::env::temp_dir().join(format!("drysim-bench-checkpoint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let plain = variant(&config, &dir, 0)?;
    let checked = variant(&config, &dir, every)?;
    let (out_plain, out_checked) = (dir.join("plain"), dir.join("checked"));
    let a = runs::run_config(&plain, &out_plain)?;
    let b = runs::run_config(&checked, &out_checked)?;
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
    let orch = runs::stage(&b.run, None, "checkpoint");
    let pnm = runs::stage(&b.run, Some("pnm-proc"), "checkpoint");
    let dem = runs::stage(&b.run, Some("dem-proc"), "checkpoint");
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
    let c = runs::orchestrator(
        &["run".as_ref(), "--resume".as_ref(), out_checked.as_os_str()],
        &out_checked,
    )?;
    println!(
        "resume from {}: pnm-proc drains again in {:.3} s; the rest of the run {:.2} s wall",
        newest.display(),
        runs::stage(&c.run, Some("pnm-proc"), "checkpoint"),
        c.wall
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
