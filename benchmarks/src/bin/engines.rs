//! dem-proc's side of `adapters/lammps/bench.py`: relaxes the aggregate of `DIR/packing.csv`
//! under the forces of `DIR/forces.bin` (3N little-endian f64) for exactly N iterations and
//! prints one JSON line with wall and CPU seconds per iteration and per bond-iteration, the same
//! fields as the LAMMPS script. Reports numbers, asserts nothing.
//!
//! `cargo run --release -p benchmarks --bin engines DIR N`

use anyhow::Context;
use dem_proc::BondedAggregate;
use protocol::config::DemConfig;
use protocol::packing::Packing;
use std::path::Path;
use std::time::Instant;

/// CPU time of this process (user + system, s).
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes into the zeroed struct we pass.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    if rc != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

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
    let (t, c) = (Instant::now(), cpu_seconds());
    let outcome = aggregate.relax();
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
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
