//! The results of a sweep: the key numbers of each case read back from its results directory
//! (`damage.json`, `drying.csv`, `steps.csv`, `packing/packing.json`), and their mean, sample
//! SD, min and max over the seeds, as `cases.csv`, `summary.csv`, `summary.md` and plots.
//! Everything is taken in the order of the sweep file, never in the order the cases finished.

use super::definition::{scale_name, Case, SharedPacking, Sweep};
use super::execute::{is_completed, run_status};
use super::SweepError;
use output::plot::{spread_plot, SpreadPoint};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// One key result of a case.
pub struct Metric {
    /// Column name (`summary.csv` adds `_mean`, `_std`, `_min`, `_max`).
    pub key: &'static str,
    /// Decimals in `summary.md`: after the point, or of the mantissa for a [`SCIENTIFIC`]
    /// metric.
    decimals: usize,
    /// A count (written without decimals in `cases.csv`).
    count: bool,
}

/// Marks a metric spanning decades (utilisation, Pi): `summary.md` writes it as `1.23e-3`.
const SCIENTIFIC: usize = 100;

const fn metric(key: &'static str, decimals: usize, count: bool) -> Metric {
    Metric {
        key,
        decimals,
        count,
    }
}

/// The key results, in column order. `pi` and `first_break_saturation` exist only for cases
/// where a bond was made / broke, the packing columns only for generated packings: their
/// statistics are over the cases that have them. The force columns (`forces.csv`, thesis
/// Tab. 5.1-5.7): mean |F| and COV over the loaded particles at the first coupling step at or
/// below S = 0.7, 0.5, 0.3, and the mean and COV over the coupling steps of the largest |F|.
pub const METRICS: [Metric; 24] = [
    metric("drying_time_h", 3, false),
    metric("mean_radius_mm", 4, false),
    metric("coordination_number", 2, false),
    metric("rattler_percent", 1, false),
    metric("bonds", 0, true),
    metric("bonds_broken", 0, true),
    metric("broken_tension", 0, true),
    metric("broken_shear", 0, true),
    metric("damage_percent", 1, false),
    metric("max_bond_utilisation", SCIENTIFIC + 2, false),
    metric("pi", SCIENTIFIC + 2, false),
    metric("max_capillary_force_mn", 3, false),
    metric("first_break_saturation", 3, false),
    metric("coupling_steps", 0, true),
    metric("unconverged_steps", 0, true),
    metric("dem_iterations", 0, true),
    metric("force_mean_mn_s70", 3, false),
    metric("force_cov_percent_s70", 1, false),
    metric("force_mean_mn_s50", 3, false),
    metric("force_cov_percent_s50", 1, false),
    metric("force_mean_mn_s30", 3, false),
    metric("force_cov_percent_s30", 1, false),
    metric("max_force_mean_mn", 3, false),
    metric("max_force_cov_percent", 1, false),
];

/// Saturations of the force columns (thesis Tab. 5.1-5.4): the first coupling step at or
/// below each, key suffix.
const FORCE_SATURATIONS: [(f64, &str); 3] = [(0.7, "s70"), (0.5, "s50"), (0.3, "s30")];

/// Index of a metric in [`METRICS`].
fn at(key: &str) -> usize {
    let i = METRICS.iter().position(|m| m.key == key);
    debug_assert!(i.is_some(), "no metric {key}");
    i.unwrap_or(0)
}

/// What one case left behind.
pub struct CaseOutcome {
    /// `run.json` status (`missing` without one).
    pub status: String,
    /// `run.json` exit code, when it has one.
    pub exit_code: Option<u8>,
    /// [`METRICS`] of a completed case whose files could be read.
    pub values: Option<Vec<Option<f64>>>,
    /// Seconds from `run.json` (wall time): total, packing, DEM relaxation, PNM drying.
    pub seconds: [Option<f64>; 4],
}

impl CaseOutcome {
    /// Completed, with readable results.
    pub fn completed(&self) -> bool {
        self.status == "completed" && self.values.is_some()
    }
}

/// Every case's outcome, in sweep order.
pub fn read_all(sweep: &Sweep, out: &Path) -> Vec<CaseOutcome> {
    sweep
        .cases
        .iter()
        .map(|case| {
            let dir = out.join(&case.dir);
            // The seed's shared packing, or the one the run generated itself.
            let packing = match case.packing {
                Some(p) => out.join(&sweep.packings[p].dir),
                None => dir.clone(),
            };
            read_case(&dir, &packing.join("packing").join("packing.json"))
        })
        .collect()
}

/// The outcome of the case in `dir`, whose packing's statistics are `packing_json` (when it
/// was generated).
pub fn read_case(dir: &Path, packing_json: &Path) -> CaseOutcome {
    let run = read_json(&dir.join("run.json")).ok();
    let status = run_status(dir).unwrap_or_else(|| "missing".into());
    let exit_code = run
        .as_ref()
        .and_then(|r| r["exit_code"].as_u64())
        .and_then(|c| u8::try_from(c).ok());
    let seconds = run.as_ref().map_or([None; 4], |r| {
        [
            r["timings"]["total"].as_f64(),
            r["timings"]["packing"].as_f64(),
            r["peer_timings"]["dem-proc"]["relax"].as_f64(),
            r["peer_timings"]["pnm-proc"]["drying"].as_f64(),
        ]
    });
    let values = if is_completed(dir) {
        match metrics(dir, packing_json) {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::warn!(
                    "{}: results not read: {}",
                    dir.display(),
                    output::logging::report(&e)
                );
                None
            }
        }
    } else {
        None
    };
    CaseOutcome {
        status,
        exit_code,
        values,
        seconds,
    }
}

/// The [`METRICS`] of the completed run in `dir`.
fn metrics(dir: &Path, packing: &Path) -> Result<Vec<Option<f64>>, SweepError> {
    let damage = read_json(&dir.join("damage.json"))?;
    let mut v = vec![None; METRICS.len()];
    let n = |key: &str| damage[key].as_f64();
    v[at("bonds")] = n("bonds_initiated");
    v[at("bonds_broken")] = n("bonds_broken");
    v[at("broken_tension")] = n("broken_tension");
    v[at("broken_shear")] = n("broken_shear");
    v[at("damage_percent")] = n("damage_percent");
    v[at("max_bond_utilisation")] = n("max_bond_utilisation");
    v[at("pi")] = n("pi");
    v[at("max_capillary_force_mn")] = n("max_capillary_force_n").map(|f| f * 1e3);
    v[at("first_break_saturation")] = n("first_break_saturation");
    v[at("coupling_steps")] = n("coupling_steps");
    v[at("drying_time_h")] = last_drying_time_s(&dir.join("drying.csv"))?.map(|t| t / 3600.0);
    let (iterations, unconverged) = dem_effort(&dir.join("steps.csv"))?;
    v[at("dem_iterations")] = Some(iterations);
    v[at("unconverged_steps")] = Some(unconverged);
    for (key, value) in force_metrics(&dir.join("forces.csv"))? {
        v[at(&key)] = value;
    }
    if packing.exists() {
        let p = read_json(packing)?;
        v[at("mean_radius_mm")] = p["mean_radius"].as_f64().map(|r| r * 1e3);
        v[at("coordination_number")] = p["coordination_number"].as_f64();
        v[at("rattler_percent")] = match (p["rattlers"].as_f64(), p["particles"].as_f64()) {
            (Some(r), Some(n)) if n > 0.0 => Some(100.0 * r / n),
            _ => None,
        };
    }
    Ok(v)
}

fn read_json(path: &Path) -> Result<Value, SweepError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SweepError::io(format!("cannot read {}", path.display()), e))?;
    serde_json::from_str(&text).map_err(|e| {
        SweepError::io(
            format!("{} is not valid JSON", path.display()),
            std::io::Error::other(e),
        )
    })
}

fn csv_error(path: &Path, source: csv::Error) -> SweepError {
    SweepError::Table {
        path: path.to_path_buf(),
        source,
    }
}

/// `time_s` of the last row of `drying.csv` (the drying time to the end of the run).
fn last_drying_time_s(path: &Path) -> Result<Option<f64>, SweepError> {
    #[derive(serde::Deserialize)]
    struct Row {
        time_s: f64,
    }
    let mut last = None;
    let mut reader = csv::Reader::from_path(path).map_err(|e| csv_error(path, e))?;
    for row in reader.deserialize::<Row>() {
        last = Some(row.map_err(|e| csv_error(path, e))?.time_s);
    }
    Ok(last)
}

/// Relaxation iterations summed over `steps.csv`, and the steps that did not converge.
fn dem_effort(path: &Path) -> Result<(f64, f64), SweepError> {
    #[derive(serde::Deserialize)]
    struct Row {
        dem_iterations: u64,
        dem_converged: u32,
    }
    let (mut iterations, mut unconverged) = (0u64, 0u64);
    let mut reader = csv::Reader::from_path(path).map_err(|e| csv_error(path, e))?;
    for row in reader.deserialize::<Row>() {
        let row = row.map_err(|e| csv_error(path, e))?;
        iterations += row.dem_iterations;
        unconverged += u64::from(row.dem_converged == 0);
    }
    Ok((iterations as f64, unconverged as f64))
}

/// The force columns of [`METRICS`] from `forces.csv`.
fn force_metrics(path: &Path) -> Result<Vec<(String, Option<f64>)>, SweepError> {
    #[derive(serde::Deserialize)]
    struct Row {
        saturation: f64,
        loaded_particles: u64,
        force_mean_n: f64,
        force_cov: f64,
        force_max_n: f64,
    }
    let mut reader = csv::Reader::from_path(path).map_err(|e| csv_error(path, e))?;
    let rows: Vec<Row> = reader
        .deserialize()
        .collect::<Result<_, _>>()
        .map_err(|e| csv_error(path, e))?;
    let mut out = Vec::new();
    for (s, suffix) in FORCE_SATURATIONS {
        let row = rows.iter().find(|r| r.saturation <= s);
        out.push((
            format!("force_mean_mn_{suffix}"),
            row.map(|r| r.force_mean_n * 1e3),
        ));
        out.push((
            format!("force_cov_percent_{suffix}"),
            row.map(|r| 100.0 * r.force_cov),
        ));
    }
    // Steps without loaded particles have no largest force.
    let maxima: Vec<f64> = rows
        .iter()
        .filter(|r| r.loaded_particles > 0)
        .map(|r| r.force_max_n * 1e3)
        .collect();
    let stats = Stats::of(&maxima);
    out.push(("max_force_mean_mn".into(), stats.map(|s| s.mean)));
    out.push((
        "max_force_cov_percent".into(),
        stats.and_then(|s| s.std.map(|sd| 100.0 * sd / s.mean)),
    ));
    Ok(out)
}

/// Mean, sample SD (n - 1; `None` for one value), min and max.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Values.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation, `None` below two values.
    pub std: Option<f64>,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stats {
    /// The statistics of `values` (summed in their order), `None` if there are none.
    pub fn of(values: &[f64]) -> Option<Self> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let std = (n > 1).then(|| {
            (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        });
        Some(Self {
            n,
            mean,
            std,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The cases of one config, variant and strength scale: one row of the summary.
struct Group<'a> {
    config: &'a str,
    variant: &'a str,
    strength_scale: f64,
    /// Seeds of the completed cases.
    seeds: Vec<u64>,
    not_completed: usize,
    stats: Vec<Option<Stats>>,
}

fn groups<'a>(sweep: &'a Sweep, outcomes: &[CaseOutcome]) -> Vec<Group<'a>> {
    let key = |c: &Case| {
        (
            c.config.clone(),
            c.variant.clone(),
            c.strength_scale.to_bits(),
        )
    };
    let mut keys: Vec<(String, String, u64)> = Vec::new();
    for c in &sweep.cases {
        if !keys.contains(&key(c)) {
            keys.push(key(c));
        }
    }
    keys.iter()
        .map(|k| {
            let members: Vec<(&Case, &CaseOutcome)> = sweep
                .cases
                .iter()
                .zip(outcomes)
                .filter(|(c, _)| &key(c) == k)
                .collect();
            let first = members[0].0;
            let done: Vec<(&Case, &Vec<Option<f64>>)> = members
                .iter()
                .filter_map(|(c, o)| o.completed().then_some((*c, o.values.as_ref()?)))
                .collect();
            let stats = (0..METRICS.len())
                .map(|m| Stats::of(&done.iter().filter_map(|(_, v)| v[m]).collect::<Vec<_>>()))
                .collect();
            Group {
                config: &first.config,
                variant: &first.variant,
                strength_scale: first.strength_scale,
                seeds: done.iter().map(|(c, _)| c.seed).collect(),
                not_completed: members.len() - done.len(),
                stats,
            }
        })
        .collect()
}

/// A number as the tables write it: Rust's shortest round-trip form; counts as integers.
fn number(v: f64, count: bool) -> String {
    if count && v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    }
}

/// Writes `cases.csv`, `summary.csv`, `summary.md`, `costs.csv` and the plots into `out`.
pub fn write_all(
    sweep: &Sweep,
    outcomes: &[CaseOutcome],
    out: &Path,
    name: &str,
) -> Result<(), SweepError> {
    write_cases(sweep, outcomes, &out.join("cases.csv"))?;
    write_costs(sweep, outcomes, out, &out.join("costs.csv"))?;
    let groups = groups(sweep, outcomes);
    write_summary_csv(&groups, &out.join("summary.csv"))?;
    let md = summary_markdown(&groups, sweep.variants.len() > 1, name);
    let path = out.join("summary.md");
    output::write_atomic(&path, md.as_bytes())
        .map_err(|e| SweepError::io(format!("cannot write {}", path.display()), e))?;
    if let Err(e) = write_plots(&groups, &out.join("plots")) {
        tracing::warn!("sweep plots not written: {e}");
    }
    Ok(())
}

fn write_table(path: &Path, rows: Vec<Vec<String>>) -> Result<(), SweepError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for row in rows {
        w.write_record(&row).map_err(|e| csv_error(path, e))?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| SweepError::io(format!("cannot write {}", path.display()), e.into_error()))?;
    output::write_atomic(path, &bytes)
        .map_err(|e| SweepError::io(format!("cannot write {}", path.display()), e))
}

fn write_cases(sweep: &Sweep, outcomes: &[CaseOutcome], path: &Path) -> Result<(), SweepError> {
    let mut header: Vec<String> = [
        "config",
        "variant",
        "seed",
        "strength_scale",
        "dir",
        "status",
    ]
    .map(String::from)
    .to_vec();
    header.extend(METRICS.iter().map(|m| m.key.to_string()));
    let mut rows = vec![header];
    for (c, o) in sweep.cases.iter().zip(outcomes) {
        let mut row = vec![
            c.config.clone(),
            c.variant.clone(),
            c.seed.to_string(),
            format!("{:?}", c.strength_scale),
            c.dir.display().to_string(),
            o.status.clone(),
        ];
        for (m, metric) in METRICS.iter().enumerate() {
            row.push(
                o.values
                    .as_ref()
                    .and_then(|v| v[m])
                    .map_or_else(String::new, |x| number(x, metric.count)),
            );
        }
        rows.push(row);
    }
    write_table(path, rows)
}

/// `costs.csv`: a row per case (its own times; a shared packing's generation is not in them)
/// and a row per shared packing (its generation).
fn write_costs(
    sweep: &Sweep,
    outcomes: &[CaseOutcome],
    out: &Path,
    path: &Path,
) -> Result<(), SweepError> {
    let mut rows = vec![[
        "dir",
        "status",
        "wall_s",
        "packing_wall_s",
        "dem_relax_wall_s",
        "pnm_drying_wall_s",
    ]
    .map(String::from)
    .to_vec()];
    for (c, o) in sweep.cases.iter().zip(outcomes) {
        let mut row = vec![c.dir.display().to_string(), o.status.clone()];
        row.extend(
            o.seconds
                .iter()
                .map(|s| s.map_or_else(String::new, |s| format!("{s:.3}"))),
        );
        rows.push(row);
    }
    for p in &sweep.packings {
        let seconds = read_json(&out.join(&p.dir).join(SharedPacking::TIMING))
            .ok()
            .and_then(|v| v["wall_s"].as_f64());
        let wall = seconds.map_or_else(String::new, |s| format!("{s:.3}"));
        let status = if seconds.is_some() {
            "generated"
        } else {
            "missing"
        };
        rows.push(vec![
            p.dir.join("packing").display().to_string(),
            status.into(),
            wall.clone(),
            wall,
            String::new(),
            String::new(),
        ]);
    }
    write_table(path, rows)
}

fn write_summary_csv(groups: &[Group], path: &Path) -> Result<(), SweepError> {
    let mut header: Vec<String> = [
        "config",
        "variant",
        "strength_scale",
        "seeds",
        "completed",
        "not_completed",
    ]
    .map(String::from)
    .to_vec();
    for m in &METRICS {
        for s in ["mean", "std", "min", "max"] {
            header.push(format!("{}_{s}", m.key));
        }
    }
    let mut rows = vec![header];
    for g in groups {
        let mut row = vec![
            g.config.to_string(),
            g.variant.to_string(),
            format!("{:?}", g.strength_scale),
            g.seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(" "),
            g.seeds.len().to_string(),
            g.not_completed.to_string(),
        ];
        for s in &g.stats {
            match s {
                Some(s) => row.extend([
                    format!("{:?}", s.mean),
                    s.std.map_or_else(String::new, |v| format!("{v:?}")),
                    format!("{:?}", s.min),
                    format!("{:?}", s.max),
                ]),
                None => row.extend(std::iter::repeat_n(String::new(), 4)),
            }
        }
        rows.push(row);
    }
    write_table(path, rows)
}

/// `mean ± SD` with the metric's decimals (`mean` alone for one seed, `-` for none).
fn cell(s: Option<&Stats>, m: &Metric) -> String {
    let text = |v: f64| {
        if m.decimals >= SCIENTIFIC {
            let d = m.decimals - SCIENTIFIC;
            format!("{v:.d$e}")
        } else {
            let d = m.decimals;
            format!("{v:.d$}")
        }
    };
    match s {
        None => "-".into(),
        Some(Stats {
            mean, std: None, ..
        }) => text(*mean),
        Some(Stats {
            mean,
            std: Some(sd),
            ..
        }) => format!("{} ± {}", text(*mean), text(*sd)),
    }
}

fn summary_markdown(groups: &[Group], with_variants: bool, name: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Sweep {name}\n");
    let _ = writeln!(
        s,
        "Mean ± sample SD over the seeds (n - 1), damage also as min to max; every number is read \
         back from the cases' results directories (cases.csv). Z = coordination number and \
         rattlers of the generated packing; Pi = largest capillary force / weakest bond \
         strength; first break S over the seeds where a bond broke.\n"
    );
    let columns = [
        ("bonds", "bonds"),
        ("Z", "coordination_number"),
        ("rattlers %", "rattler_percent"),
        ("mean r mm", "mean_radius_mm"),
        ("drying h", "drying_time_h"),
        ("broken", "bonds_broken"),
        ("tension", "broken_tension"),
        ("shear", "broken_shear"),
        ("damage %", "damage_percent"),
        ("max utilisation", "max_bond_utilisation"),
        ("Pi", "pi"),
        ("first break S", "first_break_saturation"),
        ("unconverged steps", "unconverged_steps"),
    ];
    s.push_str(&markdown_table(groups, with_variants, &columns, true));
    let _ = writeln!(
        s,
        "\nCapillary forces (mN, before force_scale; thesis Tab. 5.1-5.7): mean |F| and COV over \
         the loaded particles at the first coupling step at or below S, and the mean and COV of \
         the largest |F| over the coupling steps.\n"
    );
    let forces = [
        ("mean S 0.7", "force_mean_mn_s70"),
        ("COV % S 0.7", "force_cov_percent_s70"),
        ("mean S 0.5", "force_mean_mn_s50"),
        ("COV % S 0.5", "force_cov_percent_s50"),
        ("mean S 0.3", "force_mean_mn_s30"),
        ("COV % S 0.3", "force_cov_percent_s30"),
        ("mean of max", "max_force_mean_mn"),
        ("COV % of max", "max_force_cov_percent"),
        ("coupling steps", "coupling_steps"),
    ];
    s.push_str(&markdown_table(groups, with_variants, &forces, false));
    s
}

/// A Markdown table of `columns` (`(title, metric key)`), one row per group, with a last
/// column of the damage range when `damage_range`.
fn markdown_table(
    groups: &[Group],
    with_variants: bool,
    columns: &[(&str, &str)],
    damage_range: bool,
) -> String {
    let mut s = String::new();
    let mut head = String::from("| aggregate |");
    if with_variants {
        head.push_str(" variant |");
    }
    head.push_str(" strength_scale | seeds |");
    for (title, _) in columns {
        let _ = write!(head, " {title} |");
    }
    if damage_range {
        head.push_str(" damage % min to max |");
    }
    let _ = writeln!(s, "{head}");
    let cells = head.matches('|').count() - 1;
    let _ = writeln!(s, "|{}", " --- |".repeat(cells));
    for g in groups {
        let mut row = format!("| {} |", g.config);
        if with_variants {
            let _ = write!(row, " {} |", g.variant);
        }
        let seeds = if g.seeds.is_empty() {
            String::from("none")
        } else {
            g.seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let failed = if g.not_completed > 0 {
            format!(" ({} not completed)", g.not_completed)
        } else {
            String::new()
        };
        let _ = write!(row, " {} | {seeds}{failed} |", scale_name(g.strength_scale));
        for (_, key) in columns {
            let m = at(key);
            let _ = write!(row, " {} |", cell(g.stats[m].as_ref(), &METRICS[m]));
        }
        if damage_range {
            match &g.stats[at("damage_percent")] {
                Some(d) => {
                    let _ = write!(row, " {:.1} to {:.1} |", d.min, d.max);
                }
                None => row.push_str(" - |"),
            }
        }
        let _ = writeln!(s, "{row}");
    }
    s
}

/// Damage and largest bond utilisation against the strength scale: one line per config and
/// variant, bars mean +- SD.
fn write_plots(groups: &[Group], dir: &Path) -> Result<(), output::plot::PlotError> {
    let mut lines: Vec<(String, Vec<&Group>)> = Vec::new();
    for g in groups {
        let name = if g.variant == super::definition::DEFAULT_VARIANT {
            g.config.to_string()
        } else {
            format!("{} {}", g.config, g.variant)
        };
        match lines.iter_mut().find(|(n, _)| *n == name) {
            Some((_, v)) => v.push(g),
            None => lines.push((name, vec![g])),
        }
    }
    let series = |key: &str| -> Vec<(String, Vec<SpreadPoint>)> {
        let m = at(key);
        lines
            .iter()
            .map(|(name, gs)| {
                let mut points: Vec<SpreadPoint> = gs
                    .iter()
                    .filter_map(|g| {
                        let s = g.stats[m]?;
                        let sd = s.std.unwrap_or(0.0);
                        Some(SpreadPoint {
                            x: g.strength_scale,
                            y: s.mean,
                            low: s.mean - sd,
                            high: s.mean + sd,
                        })
                    })
                    .collect();
                points.sort_by(|a, b| a.x.total_cmp(&b.x));
                (name.clone(), points)
            })
            .collect()
    };
    spread_plot(
        &dir.join("damage_vs_strength.png"),
        "Broken bonds over the seeds (mean, bars +- 1 sample SD)",
        "strength_scale (-)",
        "damage (% of bonds initiated)",
        &series("damage_percent"),
    )?;
    spread_plot(
        &dir.join("utilisation_vs_strength.png"),
        "Largest bond utilisation over the seeds (mean, bars +- 1 sample SD)",
        "strength_scale (-)",
        "max |F_n| / F_n,max (-)",
        &series("max_bond_utilisation"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_are_the_sample_statistics() {
        let s = Stats::of(&[2.0, 4.0, 9.0]).unwrap();
        assert_eq!(s.mean, 5.0);
        // Sample variance: (9 + 1 + 16) / 2 = 13.
        assert!((s.std.unwrap() - 13f64.sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max, s.n), (2.0, 9.0, 3));
        let one = Stats::of(&[3.5]).unwrap();
        assert_eq!((one.mean, one.std), (3.5, None));
        assert_eq!(Stats::of(&[]), None);
    }

    #[test]
    fn counts_are_written_as_integers_and_others_round_trip() {
        assert_eq!(number(163.0, true), "163");
        assert_eq!(number(0.1, false), "0.1");
        assert_eq!(number(2.5e-5, false), "2.5e-5");
        assert_eq!(number(2.5, true), "2.5");
    }

    #[test]
    fn markdown_cells_use_the_metric_precision() {
        let s = Stats::of(&[1.0e-3, 3.0e-3]).unwrap();
        assert_eq!(cell(Some(&s), &METRICS[at("pi")]), "2.00e-3 ± 1.41e-3");
        let d = Stats::of(&[10.0, 20.0, 30.0]).unwrap();
        assert_eq!(
            cell(Some(&d), &METRICS[at("damage_percent")]),
            "20.0 ± 10.0"
        );
        let one = Stats::of(&[163.0]).unwrap();
        assert_eq!(cell(Some(&one), &METRICS[at("bonds")]), "163");
        assert_eq!(cell(None, &METRICS[at("bonds")]), "-");
    }
}
