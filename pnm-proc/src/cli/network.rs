//! `pnm-proc network`: builds the pore network of a packing and writes
//! `pores.csv`, `throats.csv`, `network.bin`, `network.json` and `network.vtk` into `--out`.
//!
//! Exit codes: 0 success, 2 bad input (packing, config, box), 3 the network could not be built,
//! 4 an output file could not be written.

use pnm::network::{build::build_timed, PoreNetwork, Region, StageTimings};
use protocol::packing::Packing;
use run_config::{NetworkConfig, RunConfig};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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
}

/// Packing or geometry refused.
const EXIT_INPUT: u8 = protocol::exit_code::INPUT;
/// Config refused.
const EXIT_CONFIG: u8 = protocol::exit_code::CONFIG;
/// The build failed for another reason.
const EXIT_BUILD: u8 = protocol::exit_code::FAILURE;
/// Results could not be written.
const EXIT_OUTPUT: u8 = protocol::exit_code::FAILURE;

/// Runs the subcommand.
pub fn run(args: NetworkArgs) -> ExitCode {
    match run_inner(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, message)) => {
            tracing::error!("{message}");
            ExitCode::from(code)
        }
    }
}

fn run_inner(args: &NetworkArgs) -> Result<(), (u8, String)> {
    let input = |e: String| (EXIT_INPUT, e);
    let output = |e: String| (EXIT_OUTPUT, e);
    let mut cfg: NetworkConfig = match &args.config {
        Some(path) => {
            RunConfig::read(path)
                .map_err(|e| (EXIT_CONFIG, e.to_string()))?
                .network
        }
        None => NetworkConfig::default(),
    };
    if args.no_boundary_layer {
        cfg.boundary_layer = false;
    }
    let packing = Packing::read(&args.packing)
        .map_err(|e| input(format!("{}: {}", args.packing.display(), with_row(&e))))?;
    let bl_source = if cfg.boundary_layer && !cfg.boundary_layer_packing.is_empty() {
        // Relative BL packing paths are relative to the config file's directory.
        let base = args
            .config
            .as_ref()
            .and_then(|c| c.parent().map(Path::to_path_buf))
            .unwrap_or_default();
        let path = base.join(&cfg.boundary_layer_packing);
        Some(Packing::read(&path).map_err(|e| {
            input(format!(
                "boundary-layer packing {}: {}",
                path.display(),
                with_row(&e)
            ))
        })?)
    } else {
        None
    };
    tracing::info!(
        particles = packing.len(),
        boundary_layer = cfg.boundary_layer,
        "building pore network of {}",
        args.packing.display()
    );
    let (net, timings) = build_timed(&packing, &cfg, bl_source.as_ref()).map_err(|e| {
        use pnm::network::NetworkError as E;
        let code = match e {
            E::SphereOutsideBox { .. } | E::EmptyBox { .. } => EXIT_INPUT,
            _ => EXIT_BUILD,
        };
        (code, e.to_string())
    })?;
    tracing::info!(
        triangulate_s = timings.triangulate,
        pores_s = timings.pores,
        // Includes the entry radii (computed in the throat pass).
        throats_s = timings.throats,
        "built {} pores, {} throats",
        net.pores.len(),
        net.throats.len()
    );
    if !net.hidden_spheres.is_empty() {
        tracing::warn!(
            "{} hidden spheres (no power cell): {:?}",
            net.hidden_spheres.len(),
            &net.hidden_spheres[..net.hidden_spheres.len().min(20)]
        );
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| output(format!("{}: {e}", args.out.display())))?;
    let write = |name: &str, text: String| -> Result<(), (u8, String)> {
        let path = args.out.join(name);
        std::fs::write(&path, text).map_err(|e| output(format!("{}: {e}", path.display())))
    };
    write("pores.csv", pores_csv(&net))?;
    write("throats.csv", throats_csv(&net))?;
    net.write_binary(&args.out.join("network.bin"))
        .map_err(|e| output(e.to_string()))?;
    write("network.json", network_json(&net, &timings, &cfg, args))?;
    write("network.vtk", vtk(&net))?;
    let stats = net.statistics();
    tracing::info!(
        main_pores = stats.main_pores,
        main_throats = stats.main_throats,
        entry_radius_cov_percent = stats.entry_radius.cov_percent,
        "wrote {}",
        args.out.display()
    );
    Ok(())
}

/// The packing error, with the file row added where the error names only the particle (ids
/// run 0, 1, ... from row 2, so the row is id + 2).
fn with_row(e: &protocol::packing::PackingError) -> String {
    use protocol::packing::PackingError as E;
    match e {
        E::NotFinite { id, .. } | E::NonPositiveRadius { id, .. } => {
            format!("row {}: {e}", id + 2)
        }
        _ => e.to_string(),
    }
}

/// `pores.csv`: `id,x,y,z,cell_volume,void_volume,walls,region,ambient`.
pub fn pores_csv(net: &PoreNetwork) -> String {
    let mut s = String::with_capacity(net.pores.len() * 120);
    s.push_str("id,x,y,z,cell_volume,void_volume,walls,region,ambient\n");
    for (id, p) in net.pores.iter().enumerate() {
        let _ = writeln!(
            s,
            "{id},{:?},{:?},{:?},{:?},{:?},{},{},{}",
            p.position[0],
            p.position[1],
            p.position[2],
            p.cell_volume,
            p.void_volume,
            p.walls,
            p.region.name(),
            u8::from(p.ambient)
        );
    }
    s
}

/// `throats.csv`: `id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length`.
pub fn throats_csv(net: &PoreNetwork) -> String {
    let mut s = String::with_capacity(net.throats.len() * 110);
    s.push_str("id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length\n");
    for (id, t) in net.throats.iter().enumerate() {
        let _ = writeln!(
            s,
            "{id},{},{},{},{:?},{:?},{:?},{:?}",
            t.pores[0], t.pores[1], t.walls, t.entry_radius, t.facet_area, t.void_area, t.length
        );
    }
    s
}

fn network_json(
    net: &PoreNetwork,
    timings: &StageTimings,
    cfg: &NetworkConfig,
    args: &NetworkArgs,
) -> String {
    let value = serde_json::json!({
        "packing": args.packing.display().to_string(),
        "config": cfg,
        "box_min": net.box_min,
        "box_max": net.box_max,
        "aggregate_bottom": net.aggregate_bottom,
        "boundary_layer_thickness": net.boundary_layer_thickness,
        "min_throat_length": net.min_throat_length,
        "hidden_spheres": net.hidden_spheres,
        "statistics": net.statistics(),
        "timings_s": timings,
        "units": "SI (m, m^2, m^3, s)",
        "sd_definition": "population standard deviation (divides by n)",
    });
    serde_json::to_string_pretty(&value).unwrap_or_default()
}

/// Legacy VTK (ASCII POLYDATA): pores as points with data, throats as lines with data.
pub fn vtk(net: &PoreNetwork) -> String {
    let np = net.pores.len();
    let nt = net.throats.len();
    let mut s = String::with_capacity(np * 80 + nt * 60);
    s.push_str("# vtk DataFile Version 3.0\ndrysim pore network\nASCII\nDATASET POLYDATA\n");
    let _ = writeln!(s, "POINTS {np} double");
    for p in &net.pores {
        let _ = writeln!(
            s,
            "{:e} {:e} {:e}",
            p.position[0], p.position[1], p.position[2]
        );
    }
    let _ = writeln!(s, "VERTICES {np} {}", 2 * np);
    for i in 0..np {
        let _ = writeln!(s, "1 {i}");
    }
    let _ = writeln!(s, "LINES {nt} {}", 3 * nt);
    for t in &net.throats {
        let _ = writeln!(s, "2 {} {}", t.pores[0], t.pores[1]);
    }
    let _ = writeln!(s, "POINT_DATA {np}");
    let scalar_p = |s: &mut String, name: &str, f: &dyn Fn(&pnm::network::Pore) -> f64| {
        let _ = writeln!(s, "SCALARS {name} double 1\nLOOKUP_TABLE default");
        for p in &net.pores {
            let _ = writeln!(s, "{:e}", f(p));
        }
    };
    scalar_p(&mut s, "void_volume", &|p| p.void_volume);
    scalar_p(&mut s, "cell_volume", &|p| p.cell_volume);
    scalar_p(&mut s, "walls", &|p| f64::from(p.walls));
    scalar_p(&mut s, "boundary_layer", &|p| {
        f64::from(u8::from(p.region == Region::BoundaryLayer))
    });
    scalar_p(&mut s, "ambient", &|p| f64::from(u8::from(p.ambient)));
    // Cells are the vertices first, then the lines.
    let _ = writeln!(s, "CELL_DATA {}", np + nt);
    let scalar_t = |s: &mut String, name: &str, f: &dyn Fn(&pnm::network::Throat) -> f64| {
        let _ = writeln!(s, "SCALARS {name} double 1\nLOOKUP_TABLE default");
        for _ in 0..np {
            s.push_str("0\n");
        }
        for t in &net.throats {
            let _ = writeln!(s, "{:e}", f(t));
        }
    };
    scalar_t(&mut s, "entry_radius", &|t| t.entry_radius);
    scalar_t(&mut s, "facet_area", &|t| t.facet_area);
    scalar_t(&mut s, "void_area", &|t| t.void_area);
    scalar_t(&mut s, "length", &|t| t.length);
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    static COUNTER: AtomicUsize = AtomicUsize::new(0);

    fn temp_dir() -> PathBuf {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("drysim-network-cli-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn run_with(
        packing_text: &str,
        config_text: Option<&str>,
    ) -> (Result<(), (u8, String)>, PathBuf) {
        let dir = temp_dir();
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
        };
        (run_inner(&args), dir)
    }

    const GOOD: &str = "id,x,y,z,radius\n0,0.001,0.001,0.001,0.0005\n1,0.002,0.001,0.001,0.0005\n";

    #[test]
    fn network_cli_bad_inputs_name_the_row_and_exit_2() {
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
            let (code, msg) = res.unwrap_err();
            assert_eq!(code, EXIT_INPUT, "{msg}");
            assert!(msg.contains(needle), "{needle}: {msg}");
        }
        let (res, _) = run_with(
            GOOD,
            Some("[network]\nboundary_layer = false\nbox_min = [0.0, 0.0, 0.0]\nbox_max = [0.0024, 0.003, 0.003]\n"),
        );
        let (code, msg) = res.unwrap_err();
        assert_eq!(code, EXIT_INPUT);
        assert!(
            msg.contains("row 3") && msg.contains("outside the box"),
            "{msg}"
        );
        let (res, _) = run_with(GOOD, Some("[network]\nboundary_layer_thicknes = 1.0\n"));
        let (code, msg) = res.unwrap_err();
        assert_eq!(code, EXIT_CONFIG);
        assert!(msg.contains("boundary_layer_thicknes"), "{msg}");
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
        let pores = std::fs::read_to_string(out.join("pores.csv")).unwrap();
        assert!(pores.starts_with("id,x,y,z,cell_volume,void_volume,walls,region,ambient\n"));
        assert!(pores.contains(",bl,1\n") && pores.contains(",main,0\n"));
        let throats = std::fs::read_to_string(out.join("throats.csv")).unwrap();
        assert!(throats
            .starts_with("id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length\n"));
        let net = PoreNetwork::read_binary(&out.join("network.bin")).unwrap();
        assert_eq!(pores.lines().count(), net.pores.len() + 1);
        assert_eq!(throats.lines().count(), net.throats.len() + 1);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("network.json")).unwrap())
                .unwrap();
        assert_eq!(json["statistics"]["particles"], 100);
        assert!(json["timings_s"]["triangulate"].as_f64().unwrap() >= 0.0);
        let vtk = std::fs::read_to_string(out.join("network.vtk")).unwrap();
        assert!(vtk.contains(&format!("POINTS {} double", net.pores.len())));
        assert!(vtk.contains(&format!("LINES {} ", net.throats.len())));
        let _ = std::fs::remove_dir_all(dir);
    }
}
