//! dem-proc's side of `adapters/lammps/bench.py`: relaxes the aggregate of `DIR/packing.csv`
//! under the forces of `DIR/forces.bin` (3N little-endian f64) for exactly N iterations and
//! prints one JSON line with wall and CPU seconds per iteration and per bond-iteration, the same
//! fields as the LAMMPS script. Reports numbers, asserts nothing.
//!
//! `cargo run --release -p benchmarks --bin engines DIR N`

use anyhow::Context;
use dem::BondedAggregate;
use protocol::packing::Packing;
use run_config::DemConfig;
use std::path::Path;
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dir, n] = args.as_slice() else {
        anyhow::bail!("usage: engines DIR ITERATIONS");
    };
    let dir = Path::new(dir);
    let iterations: u64 = n.parse().context("ITERATIONS")?;
    let packing = Packing::read(&dir.join("packing.csv"))?;
    let bytes = std::fs::read(dir.join("forces.bin")).context("forces.bin")?;
    let forces: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect();
    // Exactly `iterations` iterations: a tolerance that is never met.
    let cfg = DemConfig {
        max_iterations: iterations,
        unbalanced_force_tolerance: f64::MIN_POSITIVE,
        ..DemConfig::default()
    };
    let mut aggregate = BondedAggregate::new(&packing, &cfg)?;
    aggregate.set_external_forces(&forces)?;
    let bonds = aggregate.bond_count();
    let (t, c) = (Instant::now(), output::timing::process_cpu_seconds());
    let outcome = aggregate.relax();
    let (wall, cpu) = (
        t.elapsed().as_secs_f64(),
        output::timing::process_cpu_seconds() - c,
    );
    let done = outcome.iterations as f64;
    println!(
        "{}",
        serde_json::json!({
            "engine": "dem-proc",
            "spheres": packing.len(),
            "bonds": bonds,
            "iterations": outcome.iterations,
            "wall_s": wall,
            "cpu_s": cpu,
            "wall_us_per_iteration": 1e6 * wall / done,
            "wall_ns_per_bond_iteration": 1e9 * wall / done / bonds.max(1) as f64,
            "cpu_ns_per_bond_iteration": 1e9 * cpu / done / bonds.max(1) as f64,
        })
    );
    Ok(())
}
