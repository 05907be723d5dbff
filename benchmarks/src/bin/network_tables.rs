//! Network statistics of the packings of `orchestrator sweep` directories, over the seeds of
//! each aggregate, next to thesis Tab. 4.5 and 4.9.
//!
//! `cargo run --release -p benchmarks --bin network_tables -- SWEEP_DIR...`
//!
//! A sweep generates one packing per config, variant and seed
//! (`<config>/<variant>/seed-<seed>/packing/packing.csv`, generated from `packing.toml` there:
//! docs/results.md, "Sweeps"; a sweep from before that has one per case, the same for every
//! strength of a seed, and the first is taken). For each such packing this builds the pore network with the
//! `[network]` section of that config (as the runs did) and prints, as markdown, mean ± sample SD
//! over the seeds of: the main network's pores and throats and its porosities (Tab. 4.5), and
//! the mean, SD and COV of the pore, entry and mass-transfer radii (Tab. 4.9). The thesis
//! numbers are [`benchmarks::thesis`]'s. Reports, asserts nothing.

use anyhow::{Context, Result};
use benchmarks::{mean_and_sample_sd, thesis};
use pnm::network::{NetworkStatistics, PoreNetwork};
use protocol::packing::Packing;
use run_config::RunConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One seed's packing and network.
struct SeedNetwork {
    seed: String,
    mean_radius: f64,
    stats: NetworkStatistics,
}

/// The packing of a seed and the config it was generated with: the seed's shared packing
/// (`packing/packing.csv` and `packing.toml`), or, in a sweep from before packings were
/// shared, the first case's own (`strength-*/packing/packing.csv` and its `case.toml`).
fn seed_packing(seed_dir: &Path) -> Result<Option<(PathBuf, PathBuf)>> {
    if seed_dir.join("packing.toml").is_file() {
        return Ok(Some((
            seed_dir.join("packing.toml"),
            seed_dir.join("packing").join("packing.csv"),
        )));
    }
    Ok(read_dirs(seed_dir)?
        .into_iter()
        .find(|case| case.join("packing/packing.csv").is_file() && case.join("case.toml").is_file())
        .map(|case| {
            (
                case.join("case.toml"),
                case.join("packing").join("packing.csv"),
            )
        }))
}

/// The network of the packing at `packing_path`, built with the `[network]` section of `config`.
fn seed_network(seed_dir: &Path, config_path: &Path, packing_path: &Path) -> Result<SeedNetwork> {
    let config =
        RunConfig::read(config_path).with_context(|| format!("{}", config_path.display()))?;
    let packing = Packing::read(packing_path)
        .with_context(|| format!("reading {}", packing_path.display()))?;
    let cfg = &config.network;
    // The sweep wrote the boundary-layer packing's path absolute into the config.
    let bl = (cfg.boundary_layer && !cfg.boundary_layer_packing.is_empty())
        .then(|| Packing::read(Path::new(&cfg.boundary_layer_packing)))
        .transpose()
        .with_context(|| format!("boundary layer {}", cfg.boundary_layer_packing))?;
    let net = PoreNetwork::build(&packing, cfg, bl.as_ref())
        .with_context(|| format!("network of {}", packing_path.display()))?;
    let radii: Vec<f64> = packing.spheres().iter().map(|s| s.radius).collect();
    Ok(SeedNetwork {
        seed: seed_dir
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("seed-"))
            .unwrap_or("?")
            .to_string(),
        mean_radius: radii.iter().sum::<f64>() / radii.len().max(1) as f64,
        stats: net.statistics(),
    })
}

/// `mean ± SD` of `value` over `seeds`, with `digits` decimals.
fn over(seeds: &[&SeedNetwork], value: impl Fn(&SeedNetwork) -> f64, digits: usize) -> String {
    let values: Vec<f64> = seeds.iter().map(|s| value(s)).collect();
    let (m, s) = mean_and_sample_sd(&values);
    format!("{m:.digits$} ± {s:.digits$}")
}

fn main() -> Result<()> {
    let sweeps: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    anyhow::ensure!(
        !sweeps.is_empty(),
        "usage: network_tables SWEEP_DIR... (directories written by orchestrator sweep)"
    );
    // aggregate (config/variant) -> seeds, each packing once even if two sweeps hold it.
    let mut cases: BTreeMap<String, BTreeMap<String, SeedNetwork>> = BTreeMap::new();
    for sweep in &sweeps {
        for config in read_dirs(sweep)? {
            for variant in read_dirs(&config)? {
                for seed_dir in read_dirs(&variant)? {
                    let Some((config_path, packing_path)) = seed_packing(&seed_dir)? else {
                        continue;
                    };
                    let name = match variant.file_name().and_then(|v| v.to_str()) {
                        Some("default") | None => file_name(&config),
                        Some(v) => format!("{} ({v})", file_name(&config)),
                    };
                    let seeds = cases.entry(name).or_default();
                    let key = file_name(&seed_dir);
                    if let std::collections::btree_map::Entry::Vacant(slot) = seeds.entry(key) {
                        eprintln!("network of {}", seed_dir.display());
                        slot.insert(seed_network(&seed_dir, &config_path, &packing_path)?);
                    }
                }
            }
        }
    }
    let mut names: Vec<&String> = cases.keys().collect();
    names.sort_by_key(|n| {
        let base = n.split(' ').next().unwrap_or(n);
        (
            thesis::CASES
                .iter()
                .position(|c| *c == base)
                .unwrap_or(thesis::CASES.len()),
            (*n).clone(),
        )
    });
    let seeds_of = |n: &String| -> Vec<&SeedNetwork> { cases[n].values().collect() };

    println!("#### Main network over the seeds (Tab. 4.5)\n");
    println!("Mean ± sample SD over the seeds; thesis in brackets. Void porosity = main-network pore volume / aggregate box (the likely meaning of Tab. 4.5's porosity); 1 - solid/box for comparison; network porosity = main void / main cell volume.\n");
    println!("| aggregate | seeds | mean r mm (Tab. 4.5) | pores (Tab. 4.5) | throats (Tab. 4.5) | void porosity (Tab. 4.5) | 1 - solid/box | network porosity |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for n in &names {
        let seeds = seeds_of(n);
        let base = n.split(' ').next().unwrap_or(n);
        let thesis = thesis::table_4_5(base);
        let t = |f: &dyn Fn(&thesis::Table45) -> String| {
            thesis
                .as_ref()
                .map_or(String::new(), |t| format!(" ({})", f(t)))
        };
        println!(
            "| {n} | {} | {}{} | {}{} | {}{} | {}{} | {} | {} |",
            seeds
                .iter()
                .map(|s| s.seed.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            over(&seeds, |s| s.mean_radius * 1e3, 4),
            t(&|t| format!("{:.3}", t.3)),
            over(&seeds, |s| s.stats.main_pores as f64, 0),
            t(&|t| t.0.to_string()),
            over(&seeds, |s| s.stats.main_throats as f64, 0),
            t(&|t| t.1.to_string()),
            over(&seeds, |s| s.stats.void_porosity, 3),
            t(&|t| format!("{:.3}", t.2)),
            over(&seeds, |s| s.stats.solid_porosity, 3),
            over(&seeds, |s| s.stats.network_porosity, 3),
        );
    }

    println!("\n#### Pore and throat radii over the seeds (Tab. 4.9)\n");
    println!("mm; each cell: mean / SD / COV % of the distribution, averaged over the seeds (± SD over the seeds of the mean); thesis (Tab. 4.9, the five small monodisperse aggregates) in brackets.\n");
    println!("| aggregate | pore radius (volume eq.) | entry radius | mass-transfer radius sqrt(abs(S)/pi) |");
    println!("| --- | --- | --- | --- |");
    for n in &names {
        let seeds = seeds_of(n);
        let base = n.split(' ').next().unwrap_or(n);
        let thesis = thesis::table_4_9(base);
        let cell = |k: usize, of: fn(&NetworkStatistics) -> &pnm::network::Summary| {
            let (m, sm) = mean_and_sample_sd(
                &seeds
                    .iter()
                    .map(|s| of(&s.stats).mean * 1e3)
                    .collect::<Vec<_>>(),
            );
            let (sd, _) = mean_and_sample_sd(
                &seeds
                    .iter()
                    .map(|s| of(&s.stats).sd * 1e3)
                    .collect::<Vec<_>>(),
            );
            let (cov, _) = mean_and_sample_sd(
                &seeds
                    .iter()
                    .map(|s| of(&s.stats).cov_percent)
                    .collect::<Vec<_>>(),
            );
            let ours = format!("{m:.4} ± {sm:.4} / {sd:.4} / {cov:.1}");
            match thesis {
                Some(t) => format!("{ours} ({:.4} / {:.4} / {:.2})", t[k].0, t[k].1, t[k].2),
                None => ours,
            }
        };
        println!(
            "| {n} | {} | {} | {} |",
            cell(0, |s| &s.pore_radius),
            cell(1, |s| &s.entry_radius),
            cell(2, |s| &s.mass_transfer_radius),
        );
    }
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("?")
        .to_string()
}

/// The subdirectories of `dir`, sorted.
fn read_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    Ok(dirs)
}
