//! `pnm-proc network --packing FILE [--config FILE] --out DIR`: builds the pore network of a
//! packing and writes into `--out`:
//! - `network.bin`: the network itself, what `pnm-proc dry` reads (always written);
//! - `network.json`: the box, the statistics of thesis Tab. 4.5 and 4.9, the stage timings;
//! - exports for a researcher: `pores.csv`, `throats.csv` and `network.vtp` (pores as points,
//!   throats as lines, for ParaView), by `--exports`: `auto` (default) writes them for networks
//!   of at most `--exports-max-pores` pores (default 1e6: about 1 kB of export per pore, so at most
//!   ~1 GB; a 1e6-sphere network has 6.8 M pores, whose exports would take most of the command's
//!   time and memory), `all` always, `none` never.
//!
//! The network is built straight into network.bin (`pnm::network::stream`: never held whole,
//! unless the exports need it). At the end the wall and CPU time and the peak memory of each
//! stage (read; triangulate: layout and triangulation; network: pores, throats and MS-P entry
//! radii written as they are computed, and network.json; exports) are logged
//! (`output::resources`).
//!
//! Exit codes (`Error::exit_code`): 0 done; 3 config refused (also a missing boundary-layer
//! packing); 4 packing or box refused (the message names the file and row); 1 the build failed
//! or a file could not be written.

use super::inputs::boundary_layer_packing;
use crate::error::Error;
use output::resources::StageMeter;
use output::{CsvTable, DataArray, PolyData};
use pnm::network::build::default_threads;
use pnm::network::stream::{self, Written};
use pnm::network::{NetworkError, PoreNetwork, Region};
use protocol::packing::Packing;
use run_config::{NetworkConfig, RunConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `pnm-proc network`.
#[derive(clap::Args)]
pub struct NetworkArgs {
    /// The packing file (`id,x,y,z,radius`, metres).
    #[arg(long)]
    pub packing: PathBuf,
    /// Run configuration (TOML); its `[network]` section is used. Defaults apply without it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Build the main network alone, walls at the sphere extents (overrides the config).
    #[arg(long)]
    pub no_boundary_layer: bool,
    /// Which exports (pores.csv, throats.csv, network.vtp) to write besides network.bin.
    #[arg(long, value_enum, default_value_t = Exports::Auto)]
    pub exports: Exports,
    /// `--exports auto` writes the exports up to this many pores.
    #[arg(long, default_value_t = DEFAULT_EXPORTS_MAX_PORES)]
    pub exports_max_pores: usize,
}

/// Which exports `pnm-proc network` writes (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Exports {
    /// Up to `--exports-max-pores` pores.
    Auto,
    /// Always.
    All,
    /// Never (network.bin and network.json only).
    None,
}

/// Default of `--exports-max-pores` (see the module docs).
pub const DEFAULT_EXPORTS_MAX_PORES: usize = 1_000_000;

/// The file `pnm-proc dry` reads from a network directory.
pub const NETWORK_FILE: &str = "network.bin";

/// Runs the subcommand: inputs, build, files.
pub fn run(args: &NetworkArgs) -> Result<(), Error> {
    let mut meter = StageMeter::default();
    let result = stages(args, &mut meter);
    tracing::info!("time and peak memory by stage:\n{}", meter.summary());
    result
}

fn stages(args: &NetworkArgs, meter: &mut StageMeter) -> Result<(), Error> {
    let (cfg, packing, bl_source) = meter.run("read", || -> Result<_, Error> {
        let mut cfg: NetworkConfig = match &args.config {
            Some(path) => RunConfig::read(path)?.network,
            None => NetworkConfig::default(),
        };
        if args.no_boundary_layer {
            cfg.boundary_layer = false;
        }
        let packing = Packing::read(&args.packing)
            .map_err(|e| Error::packing("packing", args.packing.clone(), e))?;
        let bl_source = boundary_layer_packing(args.config.as_deref(), &cfg)?;
        Ok((cfg, packing, bl_source))
    })?;
    tracing::info!(
        particles = packing.len(),
        boundary_layer = cfg.boundary_layer,
        "building pore network of {}",
        args.packing.display()
    );
    let tri = meter.run("triangulate", || {
        stream::triangulate(&packing, &cfg, bl_source.as_ref()).map_err(Error::Network)
    })?;
    drop((packing, bl_source));
    // The network is built straight into network.bin (never held whole: 2.2 GB at 1e6
    // spheres); it is kept in memory only for the exports.
    let exports = |pores: usize| match args.exports {
        Exports::All => true,
        Exports::None => false,
        Exports::Auto => pores <= args.exports_max_pores,
    };
    let written = meter.run("network", || -> Result<_, Error> {
        std::fs::create_dir_all(&args.out).map_err(Error::write(&args.out))?;
        let written = stream::write_network(
            tri,
            &cfg,
            default_threads(),
            &args.out.join(NETWORK_FILE),
            &exports,
        )
        .map_err(|e| match e {
            NetworkError::Io { .. } | NetworkError::Encode(_) => Error::WriteNetwork(e),
            e => Error::Network(e),
        })?;
        let json = args.out.join("network.json");
        output::write_atomic(&json, network_json(&written, &cfg, args)?.as_bytes())
            .map_err(Error::write(json))?;
        Ok(written)
    })?;
    let timings = &written.timings;
    tracing::info!(
        triangulate_s = timings.triangulate,
        plan_s = timings.plan,
        pores_s = timings.pores,
        throats_s = timings.throats,
        statistics_s = timings.statistics,
        "built and wrote {} pores, {} throats",
        written.pores,
        written.throats
    );
    let hidden = &written.hidden_spheres;
    if !hidden.is_empty() {
        tracing::warn!(
            "{} hidden spheres (no power cell): {:?}",
            hidden.len(),
            &hidden[..hidden.len().min(20)]
        );
    }
    if let Some(net) = &written.network {
        meter.run("exports", || -> Result<(), Error> {
            write_pores_csv(&args.out.join("pores.csv"), net)?;
            write_throats_csv(&args.out.join("throats.csv"), net)?;
            let vtp = args.out.join("network.vtp");
            network_vtp(net).write(&vtp).map_err(Error::write(vtp))
        })?;
    } else if args.exports == Exports::Auto {
        tracing::info!(
            "pores.csv, throats.csv and network.vtp not written ({} pores, more than \
             --exports-max-pores {}); `--exports all` writes them",
            written.pores,
            args.exports_max_pores
        );
    }
    let stats = &written.statistics;
    tracing::info!(
        main_pores = stats.main_pores,
        main_throats = stats.main_throats,
        entry_radius_cov_percent = stats.entry_radius.cov_percent,
        "wrote {}",
        args.out.display()
    );
    Ok(())
}

/// One row of `pores.csv`.
#[derive(Default, Serialize)]
struct PoreRow {
    id: usize,
    x: f64,
    y: f64,
    z: f64,
    cell_volume: f64,
    void_volume: f64,
    walls: u8,
    /// `main` or `bl`.
    region: &'static str,
    /// 1 for an ambient boundary-layer pore.
    ambient: u8,
}

fn write_pores_csv(path: &Path, net: &PoreNetwork) -> Result<(), Error> {
    let mut table = CsvTable::<PoreRow>::create_export(path)?;
    for (id, p) in net.pores.iter().enumerate() {
        table.push(&PoreRow {
            id,
            x: p.position[0],
            y: p.position[1],
            z: p.position[2],
            cell_volume: p.cell_volume,
            void_volume: p.void_volume,
            walls: p.walls,
            region: p.region.name(),
            ambient: u8::from(p.ambient),
        })?;
    }
    Ok(table.finish()?)
}

/// One row of `throats.csv`.
#[derive(Default, Serialize)]
struct ThroatRow {
    id: usize,
    pore_a: u32,
    pore_b: u32,
    walls: u8,
    entry_radius: f64,
    facet_area: f64,
    void_area: f64,
    length: f64,
}

fn write_throats_csv(path: &Path, net: &PoreNetwork) -> Result<(), Error> {
    let mut table = CsvTable::<ThroatRow>::create_export(path)?;
    for (id, t) in net.throats.iter().enumerate() {
        table.push(&ThroatRow {
            id,
            pore_a: t.pores[0],
            pore_b: t.pores[1],
            walls: t.walls,
            entry_radius: t.entry_radius,
            facet_area: t.facet_area,
            void_area: t.void_area,
            length: t.length,
        })?;
    }
    Ok(table.finish()?)
}

fn network_json(net: &Written, cfg: &NetworkConfig, args: &NetworkArgs) -> Result<String, Error> {
    let value = serde_json::json!({
        "packing": args.packing.display().to_string(),
        "config": cfg,
        "box_min": net.box_min,
        "box_max": net.box_max,
        "aggregate_bottom": net.aggregate_bottom,
        "boundary_layer_thickness": net.boundary_layer_thickness,
        "min_throat_length": net.min_throat_length,
        "hidden_spheres": net.hidden_spheres,
        "statistics": net.statistics,
        "timings_s": net.timings,
        "units": "SI (m, m^2, m^3, s)",
        "sd_definition": "population standard deviation (divides by n)",
    });
    Ok(serde_json::to_string_pretty(&value)?)
}

/// Pores as points (vertex cells) with their data, throats as lines with theirs; the vertex
/// cells carry zeros in the throat arrays (VTK orders cells vertices first, then lines).
fn network_vtp(net: &PoreNetwork) -> PolyData {
    let mut vtp = PolyData::new(net.pores.iter().map(|p| p.position).collect());
    vtp.vertices = true;
    vtp.lines = net.throats.iter().map(|t| t.pores.map(u64::from)).collect();
    let pores = |name: &str, f: &dyn Fn(&pnm::network::Pore) -> f64| {
        DataArray::scalars(name, net.pores.iter().map(f).collect())
    };
    vtp.point_data = vec![
        pores("void_volume", &|p| p.void_volume),
        pores("cell_volume", &|p| p.cell_volume),
        pores("walls", &|p| f64::from(p.walls)),
        pores("boundary_layer", &|p| {
            f64::from(u8::from(p.region == Region::BoundaryLayer))
        }),
        pores("ambient", &|p| f64::from(u8::from(p.ambient))),
    ];
    let throats = |name: &str, f: &dyn Fn(&pnm::network::Throat) -> f64| {
        let values = std::iter::repeat_n(0.0, net.pores.len())
            .chain(net.throats.iter().map(f))
            .collect();
        DataArray::scalars(name, values)
    };
    vtp.cell_data = vec![
        throats("entry_radius", &|t| t.entry_radius),
        throats("facet_area", &|t| t.facet_area),
        throats("void_area", &|t| t.void_area),
        throats("length", &|t| t.length),
    ];
    vtp
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with(packing_text: &str, config_text: Option<&str>) -> (Result<(), Error>, PathBuf) {
        let dir = tempdir();
        let packing = dir.join("packing.csv");
        std::fs::write(&packing, packing_text).unwrap();
        let config = config_text.map(|t| {
            let p = dir.join("run.toml");
            std::fs::write(&p, t).unwrap();
            p
        });
        let args = NetworkArgs {
            packing,
            config,
            out: dir.join("out"),
            no_boundary_layer: false,
            exports: Exports::Auto,
            exports_max_pores: DEFAULT_EXPORTS_MAX_PORES,
        };
        (run(&args), dir)
    }

    fn tempdir() -> PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("drysim-network-cli-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    const GOOD: &str = "id,x,y,z,radius\n0,0.001,0.001,0.001,0.0005\n1,0.002,0.001,0.001,0.0005\n";

    #[test]
    fn network_cli_bad_inputs_name_the_row_and_exit_4() {
        let cases = [
            (
                "id,x,y,z,radius\n0,0.001,0.001,0.001,0.0005\n1,NaN,0.001,0.001,0.0005\n",
                "row 3",
            ),
            (
                "id,x,y,z,radius\n0,0.001,0.001,0.001,0.0005\n1,0.002,0.001,0.001,0\n",
                "row 3",
            ),
            ("id,x,y,z,radius\n0,0.001,0.001,0.001,-0.0005\n", "row 2"),
            ("id,x,y,z,radius\n0,0.001,0.001,0.001,abc\n", "row 2"),
            ("", "empty"),
            ("id,x,y,z,r\n0,0.001,0.001,0.001,0.0005\n", "header"),
        ];
        for (text, needle) in cases {
            let (res, _) = run_with(text, None);
            let e = res.unwrap_err();
            let msg = output::logging::report(&e);
            assert_eq!(e.exit_code(), protocol::exit_code::INPUT, "{msg}");
            assert!(
                msg.contains(needle) && msg.contains("packing.csv"),
                "{needle}: {msg}"
            );
        }
        let (res, _) = run_with(
            GOOD,
            Some("[network]\nboundary_layer = false\nbox_min = [0.0, 0.0, 0.0]\nbox_max = [0.0024, 0.003, 0.003]\n"),
        );
        let e = res.unwrap_err();
        assert_eq!(e.exit_code(), protocol::exit_code::INPUT);
        let msg = output::logging::report(&e);
        assert!(
            msg.contains("row 3") && msg.contains("outside the box"),
            "{msg}"
        );
        let (res, _) = run_with(GOOD, Some("[network]\nboundary_layer_thicknes = 1.0\n"));
        let e = res.unwrap_err();
        assert_eq!(e.exit_code(), protocol::exit_code::CONFIG);
        let msg = output::logging::report(&e);
        assert!(msg.contains("boundary_layer_thicknes"), "{msg}");
        let (res, _) = run_with(
            GOOD,
            Some("[network]\nboundary_layer_packing = \"missing.csv\"\n"),
        );
        let e = res.unwrap_err();
        assert_eq!(e.exit_code(), protocol::exit_code::CONFIG);
        let msg = output::logging::report(&e);
        assert!(msg.contains("missing.csv"), "{msg}");
    }

    #[test]
    fn network_cli_writes_all_files() {
        // The Mono 100 packing dem-proc generates (committed with the configs).
        let packing = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/packings/mono100.csv");
        let (res, dir) = run_with(
            &std::fs::read_to_string(packing).unwrap(),
            Some("[network]\nboundary_layer_thickness = 1e-3\n"),
        );
        res.unwrap();
        let out = dir.join("out");
        let net = PoreNetwork::read_binary(&out.join(NETWORK_FILE)).unwrap();
        // The CSV exports hold every pore and throat, each value as `{:?}` writes it (the
        // shortest text that reads back to the same number).
        let pores = std::fs::read_to_string(out.join("pores.csv")).unwrap();
        let mut lines = pores.lines();
        assert_eq!(
            lines.next(),
            Some("id,x,y,z,cell_volume,void_volume,walls,region,ambient")
        );
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), net.pores.len());
        for (id, (row, p)) in rows.iter().zip(&net.pores).enumerate() {
            let region = if p.region == Region::Main {
                "main"
            } else {
                "bl"
            };
            let expected = format!(
                "{id},{:?},{:?},{:?},{:?},{:?},{},{region},{}",
                p.position[0],
                p.position[1],
                p.position[2],
                p.cell_volume,
                p.void_volume,
                p.walls,
                u8::from(p.ambient)
            );
            assert_eq!(*row, expected);
        }
        assert!(pores.contains(",bl,1\n") && pores.contains(",main,0\n"));
        let throats = std::fs::read_to_string(out.join("throats.csv")).unwrap();
        assert!(throats
            .starts_with("id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length\n"));
        assert_eq!(throats.lines().count(), net.throats.len() + 1);
        let t = &net.throats[7];
        assert_eq!(
            throats.lines().nth(8).unwrap(),
            format!(
                "7,{},{},{},{:?},{:?},{:?},{:?}",
                t.pores[0],
                t.pores[1],
                t.walls,
                t.entry_radius,
                t.facet_area,
                t.void_area,
                t.length
            )
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("network.json")).unwrap())
                .unwrap();
        assert_eq!(json["statistics"]["particles"], 100);
        assert_eq!(
            json["statistics"]["aggregate_height"].as_f64(),
            Some(net.aggregate_height)
        );
        assert!(json["timings_s"]["triangulate"].as_f64().unwrap() >= 0.0);
        let vtp = std::fs::read_to_string(out.join("network.vtp")).unwrap();
        assert!(vtp.contains(&format!(
            "NumberOfPoints=\"{}\" NumberOfVerts=\"{}\" NumberOfLines=\"{}\"",
            net.pores.len(),
            net.pores.len(),
            net.throats.len()
        )));
        assert!(vtp.contains("Name=\"entry_radius\""));
        let _ = std::fs::remove_dir_all(dir);
    }

    /// Above `--exports-max-pores` only network.bin and network.json are written with
    /// `--exports auto`; `--exports all` writes the exports whatever the size, `none` never.
    #[test]
    fn exports_follow_the_size_rule() {
        let packing = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/packings/mono100.csv");
        let dir = tempdir();
        let exports = ["pores.csv", "throats.csv", "network.vtp"];
        for (tag, exports_mode, max, written) in [
            ("auto-small", Exports::Auto, 10, false),
            ("auto-large", Exports::Auto, DEFAULT_EXPORTS_MAX_PORES, true),
            ("all", Exports::All, 10, true),
            ("none", Exports::None, DEFAULT_EXPORTS_MAX_PORES, false),
        ] {
            let out = dir.join(tag);
            run(&NetworkArgs {
                packing: packing.clone(),
                config: None,
                out: out.clone(),
                no_boundary_layer: true,
                exports: exports_mode,
                exports_max_pores: max,
            })
            .unwrap();
            assert!(out.join(NETWORK_FILE).exists() && out.join("network.json").exists());
            for f in exports {
                assert_eq!(out.join(f).exists(), written, "{tag}: {f}");
            }
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
