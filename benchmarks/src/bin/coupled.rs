//! Coupled-run benchmark: the whole chain (generate, network, drying, forces, DEM) of one
//! configuration with the release binaries, and where the wall time goes.
//!
//! `cargo run --release -p benchmarks --bin coupled -- [CONFIG ...]` (default
//! `configs/mono1000.toml`) builds nothing itself: run `cargo build --release --workspace`
//! first. Per config it prints the wall time, the orchestrator's stage timings, each peer's
//! own stage timings and the exchange share = time in the coupling loop that neither peer spent
//! working (`run.json` `timings.exchange`) / wall time.

use anyhow::Result;
use benchmarks::runs;
use std::path::{Path, PathBuf};

fn seconds(v: &serde_json::Value, key: &str) -> f64 {
    v.get(key).and_then(|x| x.as_f64()).unwrap_or(f64::NAN)
}

fn run(config: &Path) -> Result<()> {
    runs::require_release_build()?;
    let out = std::env::temp_dir().join(format!(
        "drysim-bench-{}-{}",
        std::process::id(),
        config.file_stem().and_then(|s| s.to_str()).unwrap_or("run")
    ));
    let _ = std::fs::remove_dir_all(&out);
    let timed = runs::run_config(config, &out)?;
    let (wall, run) = (timed.wall, timed.run);
    let t = &run["timings"];
    let steps = run["steps_completed"].as_u64().unwrap_or(0);
    let exchange = seconds(t, "exchange");
    println!("## {}", config.display());
    println!(
        "wall {wall:.1} s, {steps} coupling steps, {:.2} ms per step",
        1e3 * wall / steps.max(1) as f64
    );
    println!("| stage | s |\n|---|---:|");
    // The orchestrator's stages and the whole run (`total`); the exchange share follows.
    if let Some(stages) = t.as_object() {
        for (k, v) in stages.iter().filter(|(k, _)| *k != "exchange") {
            println!(
                "| orchestrator {k} | {:.3} |",
                v.as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(peers) = run["peer_timings"].as_object() {
        for (peer, stages) in peers {
            if let Some(stages) = stages.as_object() {
                for (k, v) in stages {
                    println!("| {peer} {k} | {:.3} |", v.as_f64().unwrap_or(f64::NAN));
                }
            }
        }
    }
    println!(
        "exchange {exchange:.3} s = {:.2} % of the wall time, {:.1} us per coupling step\n",
        100.0 * exchange / wall,
        1e6 * exchange / steps.max(1) as f64
    );
    let _ = std::fs::remove_dir_all(&out);
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let configs = if args.is_empty() {
        vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono1000.toml")]
    } else {
        args
    };
    for c in &configs {
        run(c)?;
    }
    Ok(())
}
