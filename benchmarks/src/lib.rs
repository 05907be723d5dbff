//! What several bench binaries share (the binaries are in `src/bin`; they report numbers and
//! assert nothing).

#![deny(missing_docs)]

pub mod runs;
pub mod thesis;

use pnm::drying::synthetic::{lattice, LatticeSpec};
use pnm::drying::DryingNetwork;
use std::path::Path;

/// Mean and sample standard deviation (n - 1; 0 for one value) of `values` (NaN for none):
/// the spread over seeds of the sweep tables.
pub fn mean_and_sample_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// Saturation at time `t` of a drying given step by step as `records`, each `point(record)` =
/// (time after the step, saturation after it): S(t) is linear within a step (the liquid
/// evaporates at the step's constant rate), 1 at t = 0 before the first record, 0 after the last.
pub fn saturation_at<R>(records: &[R], t: f64, point: impl Fn(&R) -> (f64, f64)) -> f64 {
    let k = records.partition_point(|r| point(r).0 < t);
    let Some(r) = records.get(k) else {
        return 0.0;
    };
    let (t1, s1) = point(r);
    let (t0, s0) = if k == 0 {
        (0.0, 1.0)
    } else {
        point(&records[k - 1])
    };
    if t1 <= t0 {
        return s1;
    }
    s0 + (s1 - s0) * (t - t0) / (t1 - t0)
}

/// Seed of the synthetic lattices of the drying benchmarks (fixed so that runs compare).
pub const LATTICE_SEED: u64 = 2024;

/// The drying cases of `drying` and `drying_error`: an n x n x n/2 lattice (`lat<n>`) per size,
/// then the `network.bin` of each `pnm-proc network` directory, named by the directory.
pub fn drying_cases(
    sizes: &[usize],
    networks: &[String],
) -> anyhow::Result<Vec<(String, DryingNetwork)>> {
    let mut cases: Vec<(String, DryingNetwork)> = Vec::new();
    for &n in sizes {
        let spec = LatticeSpec::cube(n, n, (n / 2).max(1), LATTICE_SEED);
        cases.push((format!("lat{n}"), lattice(&spec)));
    }
    for dir in networks {
        let path = Path::new(dir).join("network.bin");
        let built = pnm::network::binary::read(&path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let name = Path::new(dir)
            .file_name()
            .map_or_else(|| dir.clone(), |s| s.to_string_lossy().into_owned());
        cases.push((name, DryingNetwork::from_pore_network(&built)));
    }
    Ok(cases)
}
