//! `pnm-proc dry --network DIR --config CONFIG --out DIR`: dries a pore network with the TPNM and
//! writes its kinetics, saturation profiles and plots.
//!
//! Input (a network directory, read through [`NetworkSource`] so the reader can be pointed at the
//! network stage's binary file later):
//! - `pores.csv`: `id,x,y,z,cell_volume,void_volume,walls,region,ambient` (region `main` or `bl`,
//!   ambient 0/1; ids must be 0, 1, 2, ... in row order);
//! - `throats.csv`: `id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length`;
//! - `network.json` (optional): key `aggregate_height` (m) is the main aggregate height H. Without
//!   it, `[drying] aggregate_height_m` of the config is used, else the extent (max - min) of the
//!   main pores' z.
//!
//! Output in `--out`:
//! - `drying.csv`: `step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore`;
//!   row 0 is the initial state (invaded_pore -1, rate = initial rate), row k the state right
//!   after the k-th pore emptied with the total rate during the interval that ended there;
//! - `profiles.csv`: the slice saturations when S first fell to 0.9, 0.8, ..., 0.1;
//! - `drying_rate.png`, `saturation_time.png`, `profiles.png`, `mlc_ratio.png`;
//! - `config.toml`: the configuration used.
//!
//! Exit codes: 0 done; 2 invalid config or network (the message names the file, row or key);
//! 1 I/O or solver failure.

use super::drying_output::{initial_record, plot_all, write_profiles_csv, DryingTable};
use anyhow::{bail, Context, Result};
use pnm::drying::{
    Dryer, DryingNetwork, DryingPore, DryingThroat, ProfileRecorder, Region, Slices,
};
use run_config::{DryingConfig, RunConfig};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `pnm-proc dry`.
#[derive(clap::Args)]
pub struct DryArgs {
    /// Network directory (pores.csv, throats.csv, optional network.json).
    #[arg(long)]
    pub network: PathBuf,
    /// Run configuration (TOML); its `[drying]` section is used.
    #[arg(long)]
    pub config: PathBuf,
    /// Results directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Input refused (exit code 4, `protocol::exit_code::INPUT`), as opposed to I/O or solver failures (1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct InputError(String);

/// Where a drying network comes from.
pub trait NetworkSource {
    /// Loads the network; `cfg` supplies fallbacks such as the aggregate height.
    fn load(&self, cfg: &DryingConfig) -> Result<DryingNetwork>;
}

/// The CSV files the network stage writes.
pub struct CsvNetworkDir {
    /// The directory.
    pub dir: PathBuf,
}

struct Table {
    file: String,
    columns: HashMap<String, usize>,
    rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    fn read(path: &Path, required: &[&str]) -> Result<Self> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {file}"))?;
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| InputError(format!("{file}: empty file, expected a header")))?;
        let columns: HashMap<String, usize> = header
            .split(',')
            .enumerate()
            .map(|(i, h)| (h.trim().to_string(), i))
            .collect();
        for r in required {
            if !columns.contains_key(*r) {
                return Err(InputError(format!("{file}: header lacks column `{r}`")).into());
            }
        }
        let rows = lines
            .map(|(i, l)| (i + 1, l.split(',').map(|s| s.trim().to_string()).collect()))
            .collect();
        Ok(Self {
            file,
            columns,
            rows,
        })
    }

    fn field<'a>(&self, line: usize, row: &'a [String], col: &str) -> Result<&'a str> {
        let i = self.columns[col];
        row.get(i).map(|s| s.as_str()).ok_or_else(|| {
            InputError(format!("{} line {line}: missing column `{col}`", self.file)).into()
        })
    }

    fn num<T: std::str::FromStr>(&self, line: usize, row: &[String], col: &str) -> Result<T> {
        let s = self.field(line, row, col)?;
        s.parse().map_err(|_| {
            InputError(format!(
                "{} line {line}: column `{col}`: cannot parse {s:?}",
                self.file
            ))
            .into()
        })
    }
}

impl NetworkSource for CsvNetworkDir {
    fn load(&self, cfg: &DryingConfig) -> Result<DryingNetwork> {
        let pores_t = Table::read(
            &self.dir.join("pores.csv"),
            &["id", "x", "y", "z", "void_volume", "region", "ambient"],
        )?;
        let mut pores = Vec::with_capacity(pores_t.rows.len());
        let mut clamped = 0usize;
        for (line, row) in &pores_t.rows {
            let id: usize = pores_t.num(*line, row, "id")?;
            if id != pores.len() {
                bail!(InputError(format!(
                    "{} line {line}: pore id {id}, expected {} (ids must count up from 0)",
                    pores_t.file,
                    pores.len()
                )));
            }
            let region = match pores_t.field(*line, row, "region")? {
                "main" => Region::Main,
                "bl" => Region::BoundaryLayer,
                other => bail!(InputError(format!(
                    "{} line {line}: column `region`: {other:?}, expected `main` or `bl`",
                    pores_t.file
                ))),
            };
            let ambient = match pores_t.field(*line, row, "ambient")? {
                "0" => false,
                "1" => true,
                other => bail!(InputError(format!(
                    "{} line {line}: column `ambient`: {other:?}, expected 0 or 1",
                    pores_t.file
                ))),
            };
            let void: f64 = pores_t.num(*line, row, "void_volume")?;
            if !void.is_finite() {
                bail!(InputError(format!(
                    "{} line {line}: column `void_volume`: {void}, expected a finite volume",
                    pores_t.file
                )));
            }
            if void < 0.0 {
                clamped += 1;
            }
            pores.push(DryingPore {
                // As the in-memory adapter does (drying/from_network.rs): strongly overlapping
                // spheres give cell - solid < 0; such a pore holds no liquid.
                volume: void.max(0.0),
                position: [
                    pores_t.num(*line, row, "x")?,
                    pores_t.num(*line, row, "y")?,
                    pores_t.num(*line, row, "z")?,
                ],
                region,
                ambient,
            });
        }
        if clamped > 0 {
            tracing::info!(
                pores = clamped,
                "negative void volumes (overlapping spheres) set to zero"
            );
        }
        let throats_t = Table::read(
            &self.dir.join("throats.csv"),
            &[
                "pore_a",
                "pore_b",
                "entry_radius",
                "facet_area",
                "void_area",
                "length",
            ],
        )?;
        let mut throats = Vec::with_capacity(throats_t.rows.len());
        for (line, row) in &throats_t.rows {
            throats.push(DryingThroat {
                pores: [
                    throats_t.num(*line, row, "pore_a")?,
                    throats_t.num(*line, row, "pore_b")?,
                ],
                entry_radius: throats_t.num(*line, row, "entry_radius")?,
                facet_area: throats_t.num(*line, row, "facet_area")?,
                void_area: throats_t.num(*line, row, "void_area")?,
                length: throats_t.num(*line, row, "length")?,
            });
        }
        let json_path = self.dir.join("network.json");
        let from_json = if json_path.exists() {
            let text = std::fs::read_to_string(&json_path)
                .with_context(|| format!("cannot read {}", json_path.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| InputError(format!("{}: invalid JSON: {e}", json_path.display())))?;
            match v.get("aggregate_height") {
                None => None,
                Some(h) => Some(h.as_f64().ok_or_else(|| {
                    InputError(format!(
                        "{}: key `aggregate_height` must be a number",
                        json_path.display()
                    ))
                })?),
            }
        } else {
            None
        };
        let height = match from_json.or(cfg.aggregate_height_m) {
            Some(h) => h,
            None => {
                let zs = pores
                    .iter()
                    .filter(|p| p.region == Region::Main)
                    .map(|p| p.position[2]);
                let (lo, hi) = zs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| {
                    (a.min(z), b.max(z))
                });
                hi - lo
            }
        };
        Ok(DryingNetwork {
            pores,
            throats,
            height,
        })
    }
}

/// Runs the subcommand.
pub fn run(args: DryArgs) -> ExitCode {
    match run_inner(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            use pnm::drying::DryingError;
            let config = e.downcast_ref::<protocol::config::ConfigError>().is_some()
                || matches!(
                    e.downcast_ref::<DryingError>(),
                    Some(DryingError::Config(_))
                );
            let input = e.downcast_ref::<InputError>().is_some()
                || matches!(
                    e.downcast_ref::<DryingError>(),
                    Some(DryingError::Network(_))
                );
            tracing::error!("pnm-proc dry: {e:#}");
            let code = if config {
                protocol::exit_code::CONFIG
            } else if input {
                protocol::exit_code::INPUT
            } else {
                protocol::exit_code::FAILURE
            };
            ExitCode::from(code)
        }
    }
}

fn run_inner(args: &DryArgs) -> Result<()> {
    let run_cfg = RunConfig::read(&args.config)?;
    let cfg = &run_cfg.drying;
    let source = CsvNetworkDir {
        dir: args.network.clone(),
    };
    let net = source.load(cfg)?;
    tracing::info!(
        pores = net.pores.len(),
        throats = net.throats.len(),
        height_m = net.height,
        "network read"
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    std::fs::write(args.out.join("config.toml"), run_cfg.to_toml_string())
        .context("cannot write config.toml")?;
    let slices = Slices::bottom_up(&net, cfg.profile_slices);
    let started = Instant::now();
    let mut dryer = Dryer::new(net, cfg)?;
    let drying_csv = args.out.join("drying.csv");
    let mut table = DryingTable::create(&drying_csv)
        .with_context(|| format!("cannot write {}", drying_csv.display()))?;
    table.push(&initial_record(&dryer))?;
    let mut profiles = ProfileRecorder::deciles();
    profiles.observe(dryer.saturation(), 0.0, &slices, dryer.liquid_volumes());
    let mut next_log = 0.9;
    while let Some(r) = dryer.step() {
        let r = r?;
        profiles.observe(r.saturation, r.time, &slices, dryer.liquid_volumes());
        if r.saturation <= next_log {
            tracing::info!(
                step = r.step,
                saturation = r.saturation,
                time_h = r.time / 3600.0,
                clusters = r.clusters,
                "drying"
            );
            next_log -= 0.1;
        }
        table
            .push(&r)
            .with_context(|| format!("cannot write {}", drying_csv.display()))?;
    }
    let stats = dryer.solver_stats();
    tracing::info!(
        steps = dryer.steps(),
        drying_time_h = dryer.time() / 3600.0,
        wall_s = started.elapsed().as_secs_f64(),
        factorizations = stats.factorizations,
        "dry"
    );
    let profiles_csv = args.out.join("profiles.csv");
    write_profiles_csv(&profiles_csv, &profiles, &slices, dryer.network())
        .with_context(|| format!("cannot write {}", profiles_csv.display()))?;
    if let Err(e) = plot_all(
        &args.out,
        table.records(),
        &profiles,
        &slices,
        dryer.network(),
    ) {
        tracing::warn!("plots not written: {e}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pnm::drying::synthetic::{lattice, LatticeSpec};
    use std::fmt::Write as _;

    fn write_network(dir: &Path, net: &DryingNetwork, height: Option<f64>) {
        std::fs::create_dir_all(dir).unwrap();
        let mut p = String::from("id,x,y,z,cell_volume,void_volume,walls,region,ambient\n");
        for (i, q) in net.pores.iter().enumerate() {
            let region = if q.region == Region::Main {
                "main"
            } else {
                "bl"
            };
            let _ = writeln!(
                p,
                "{i},{:e},{:e},{:e},{:e},{:e},0,{region},{}",
                q.position[0],
                q.position[1],
                q.position[2],
                2.0 * q.volume,
                q.volume,
                u8::from(q.ambient)
            );
        }
        std::fs::write(dir.join("pores.csv"), p).unwrap();
        let mut t =
            String::from("id,pore_a,pore_b,walls,entry_radius,facet_area,void_area,length\n");
        for (i, th) in net.throats.iter().enumerate() {
            let _ = writeln!(
                t,
                "{i},{},{},0,{:e},{:e},{:e},{:e}",
                th.pores[0], th.pores[1], th.entry_radius, th.facet_area, th.void_area, th.length
            );
        }
        std::fs::write(dir.join("throats.csv"), t).unwrap();
        if let Some(h) = height {
            std::fs::write(
                dir.join("network.json"),
                format!("{{\"aggregate_height\": {h:e}}}"),
            )
            .unwrap();
        }
    }

    #[test]
    fn drying_cli_reads_csv_and_writes_results() {
        let root = std::env::temp_dir().join(format!("drysim-dry-cli-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let net = lattice(&LatticeSpec::cube(4, 6, 3, 8));
        write_network(&root.join("net"), &net, Some(net.height));
        let config = root.join("run.toml");
        std::fs::write(&config, "[drying]\nprofile_slices = 6\n").unwrap();
        let args = DryArgs {
            network: root.join("net"),
            config: config.clone(),
            out: root.join("out"),
        };
        run_inner(&args).unwrap();
        // The CSV round trip gives the same network as the one written.
        let read = CsvNetworkDir {
            dir: root.join("net"),
        }
        .load(&DryingConfig::default())
        .unwrap();
        assert_eq!(read, net);
        let drying = std::fs::read_to_string(root.join("out/drying.csv")).unwrap();
        let lines: Vec<&str> = drying.lines().collect();
        assert_eq!(
            lines[0],
            "step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore"
        );
        assert_eq!(lines.len(), 1 + 1 + 4 * 4 * 6);
        assert!(lines[1].starts_with("0,0e0,1e0,") && lines[1].ends_with(",-1"));
        let profiles = std::fs::read_to_string(root.join("out/profiles.csv")).unwrap();
        assert!(profiles.lines().count() > 9);
        for png in [
            "drying_rate.png",
            "saturation_time.png",
            "profiles.png",
            "mlc_ratio.png",
        ] {
            let meta = std::fs::metadata(root.join("out").join(png)).unwrap();
            assert!(meta.len() > 1000, "{png}");
        }
        // A slightly negative void volume (overlapping spheres) is read as an empty pore, as
        // the in-memory adapter does; a NaN one is refused with its line and column.
        let pores = std::fs::read_to_string(root.join("net/pores.csv")).unwrap();
        let mut rows: Vec<String> = pores.lines().map(str::to_string).collect();
        let mut fields: Vec<String> = rows[1].split(',').map(str::to_string).collect();
        fields[5] = "-2.2e-12".into();
        rows[1] = fields.join(",");
        std::fs::write(root.join("net/pores.csv"), rows.join("\n") + "\n").unwrap();
        let read = CsvNetworkDir {
            dir: root.join("net"),
        }
        .load(&DryingConfig::default())
        .unwrap();
        assert_eq!(read.pores[0].volume, 0.0);
        fields[5] = "NaN".into();
        rows[1] = fields.join(",");
        std::fs::write(root.join("net/pores.csv"), rows.join("\n") + "\n").unwrap();
        let msg = format!("{:#}", run_inner(&args).unwrap_err());
        assert!(
            msg.contains("line 2") && msg.contains("void_volume"),
            "{msg}"
        );
        std::fs::write(root.join("net/pores.csv"), &pores).unwrap();
        // A bad row is refused with its file, line and column.
        std::fs::write(
            root.join("net/pores.csv"),
            pores.replacen(",main,", ",liquid,", 1),
        )
        .unwrap();
        let err = run_inner(&args).unwrap_err();
        assert!(err.downcast_ref::<InputError>().is_some());
        let msg = format!("{err:#}");
        assert!(
            msg.contains("pores.csv line 2") && msg.contains("region"),
            "{msg}"
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
