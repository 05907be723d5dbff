//! `pnm-proc dry --network DIR --config CONFIG --out DIR`: dries a pore network with the TPNM and
//! writes its kinetics, saturation profiles and plots.
//!
//! Input: the network directory `pnm-proc network` wrote; its `network.bin` is read and adapted
//! for drying exactly as `pnm-proc serve` and the tests do it (`PoreNetwork::read_binary`,
//! then `pnm::coupling::PnmSide`, which uses `pnm::drying::from_pore_network`), so the drying of
//! a network and of the coupled run that builds the same network are the same, byte for byte.
//! The aggregate height H is the network's. The CSV files of the directory are exports only.
//!
//! Output in `--out`:
//! - `drying.csv`: `step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore`;
//!   row 0 is the initial state (invaded_pore -1, rate = initial rate), row k the state right
//!   after the k-th pore emptied with the total rate during the interval that ended there;
//! - `profiles.csv`: the slice saturations when S first fell to 0.9, 0.8, ..., 0.1;
//! - `drying_rate.png`, `saturation_time.png`, `profiles.png`, `mlc_ratio.png`;
//! - `config.toml`: the configuration used.
//!
//! At the end the wall and CPU time and the peak memory of each stage (read, dryer setup,
//! drying, output) are logged (`output::resources`).
//!
//! Exit codes (`Error::exit_code`): 0 done; 3 config refused; 4 network file or network refused
//! (the message names the file, pore or throat); 1 solver failure or a file not written.

use super::drying_output::{plot_all, write_profiles_csv, DryingTable};
use super::network::NETWORK_FILE;
use crate::error::Error;
use output::resources::StageMeter;
use pnm::coupling::PnmSide;
use pnm::drying::negative_void_pores;
use pnm::forces::ForceOptions;
use pnm::network::PoreNetwork;
use run_config::RunConfig;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `pnm-proc dry`.
#[derive(clap::Args)]
pub struct DryArgs {
    /// Network directory written by `pnm-proc network` (its network.bin is read).
    #[arg(long)]
    pub network: PathBuf,
    /// Run configuration (TOML); its `[drying]` section is used.
    #[arg(long)]
    pub config: PathBuf,
    /// Results directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Saturation drop between two progress lines of the log.
const LOG_INTERVAL: f64 = 0.1;

/// Runs the subcommand: inputs, drying, files; logs the time and peak memory of each stage.
pub fn run(args: &DryArgs) -> Result<(), Error> {
    let mut meter = StageMeter::default();
    let result = stages(args, &mut meter);
    tracing::info!("time and peak memory by stage:\n{}", meter.summary());
    result
}

fn stages(args: &DryArgs, meter: &mut StageMeter) -> Result<(), Error> {
    let path = args.network.join(NETWORK_FILE);
    let (run_cfg, net) = meter.run("read", || -> Result<_, Error> {
        let run_cfg = RunConfig::read(&args.config)?;
        let net = PoreNetwork::read_binary(&path).map_err(Error::ReadNetwork)?;
        Ok((run_cfg, net))
    })?;
    let cfg = &run_cfg.drying;
    tracing::info!(
        pores = net.pores.len(),
        main_pores = net.main_pore_count(),
        throats = net.throats.len(),
        height_m = net.aggregate_height,
        negative_void_pores_set_to_zero = negative_void_pores(&net),
        "network read"
    );
    std::fs::create_dir_all(&args.out).map_err(Error::write(&args.out))?;
    let config_copy = args.out.join("config.toml");
    output::write_atomic(&config_copy, run_cfg.to_toml_string().as_bytes())
        .map_err(Error::write(config_copy))?;
    let started = Instant::now();
    let (mut side, mut table) = meter.run("dryer_setup", || -> Result<_, Error> {
        let side = PnmSide::new(net, cfg, ForceOptions::default())
            .map_err(|source| Error::UndryableNetwork { path, source })?;
        let table = DryingTable::create(&args.out.join("drying.csv"), side.dryer())?;
        Ok((side, table))
    })?;
    meter.run("drying", || -> Result<(), Error> {
        while !side.dryer().is_dry() {
            let steps = side.drain(LOG_INTERVAL)?;
            for r in &steps {
                table.push(r)?;
            }
            if let Some(r) = steps.last() {
                tracing::info!(
                    step = r.step,
                    saturation = r.saturation,
                    time_h = r.time / 3600.0,
                    clusters = r.clusters,
                    "drying"
                );
            }
        }
        Ok(())
    })?;
    let dryer = side.dryer();
    let stats = dryer.solver_stats();
    tracing::info!(
        steps = dryer.steps(),
        drying_time_h = dryer.time() / 3600.0,
        wall_s = started.elapsed().as_secs_f64(),
        factorizations = stats.factorizations,
        "dry"
    );
    meter.run("output", || -> Result<(), Error> {
        write_profiles_csv(
            &args.out.join("profiles.csv"),
            side.profiles(),
            side.slices(),
            dryer.network(),
        )?;
        if let Err(e) = plot_all(
            &args.out,
            table.rows(),
            side.profiles(),
            side.slices(),
            dryer.network(),
        ) {
            tracing::warn!("plots not written: {e}");
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::network::{self, NetworkArgs};
    use super::*;
    use std::path::Path;

    fn tempdir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("drysim-dry-cli-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// `network` then `dry` on the committed Mono 100 packing: every main pore dries, the files
    /// are there, and the profiles are normalised by the network's aggregate height.
    #[test]
    fn drying_cli_reads_the_network_file_and_writes_results() {
        let root = tempdir("ok");
        let packing = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/packings/mono100.csv");
        let config = root.join("run.toml");
        std::fs::write(&config, "[drying]\nprofile_slices = 6\n").unwrap();
        network::run(&NetworkArgs {
            packing,
            config: Some(config.clone()),
            out: root.join("net"),
            no_boundary_layer: false,
            exports: network::Exports::Auto,
            exports_max_pores: network::DEFAULT_EXPORTS_MAX_PORES,
        })
        .unwrap();
        let args = DryArgs {
            network: root.join("net"),
            config: config.clone(),
            out: root.join("out"),
        };
        run(&args).unwrap();
        let net = PoreNetwork::read_binary(&root.join("net").join(NETWORK_FILE)).unwrap();
        let drying = std::fs::read_to_string(root.join("out/drying.csv")).unwrap();
        let lines: Vec<&str> = drying.lines().collect();
        assert_eq!(
            lines[0],
            "step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore,liquid_adjustment_kg,topology_changes"
        );
        assert_eq!(lines.len(), 2 + net.main_pore_count());
        assert!(lines[1].starts_with("0,0e0,1e0,") && lines[1].ends_with(",-1,0e0,0"));
        assert!(lines.last().unwrap().contains(",0e0,"), "ends dry");
        // 9 targets x 6 slices; slice k's normalised height is (h_k - bottom) / H of the network.
        let profiles = std::fs::read_to_string(root.join("out/profiles.csv")).unwrap();
        let rows: Vec<Vec<f64>> = profiles
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 9 * 6);
        for r in &rows {
            let expected = (r[4] - net.aggregate_bottom) / net.aggregate_height;
            assert!((r[5] - expected).abs() <= 1e-12, "{r:?}");
        }
        for png in [
            "drying_rate.png",
            "saturation_time.png",
            "profiles.png",
            "mlc_ratio.png",
        ] {
            let meta = std::fs::metadata(root.join("out").join(png)).unwrap();
            assert!(meta.len() > 1000, "{png}");
        }
        assert!(root.join("out/config.toml").is_file());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn drying_cli_refuses_a_missing_or_foreign_network_file() {
        let root = tempdir("bad");
        let config = root.join("run.toml");
        std::fs::write(&config, "").unwrap();
        let args = DryArgs {
            network: root.join("net"),
            config,
            out: root.join("out"),
        };
        let e = run(&args).unwrap_err();
        assert_eq!(e.exit_code(), protocol::exit_code::INPUT);
        let msg = output::logging::report(&e);
        assert!(msg.contains("network.bin"), "{msg}");
        std::fs::create_dir_all(root.join("net")).unwrap();
        std::fs::write(root.join("net").join(NETWORK_FILE), "id,x,y,z\n").unwrap();
        let e = run(&args).unwrap_err();
        assert_eq!(e.exit_code(), protocol::exit_code::INPUT);
        let msg = output::logging::report(&e);
        assert!(
            msg.contains("not a valid pore network file") && msg.contains("magic"),
            "{msg}"
        );
        assert!(!root.join("out/drying.csv").exists());
        let _ = std::fs::remove_dir_all(&root);
    }
}
