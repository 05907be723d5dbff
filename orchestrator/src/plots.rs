//! The coupled run's own plots (PNG in `plots/`): capillary force statistics and damage versus
//! network saturation, and the rendered views of the aggregate at S = 0.9, 0.5, 0.1
//! (`plots/aggregate.png`, thesis Fig. 6.3-6.4) drawn from the run's VTK frames and
//! `bonds.csv`. The drying plots come from pnm-proc.

use crate::history::StepPoint;
use crate::results_dir::force_cov;
use output::plot::{line_plot, PlotError, Series};
use output::render::{render_views, Ball, BreakMode, View};
use output::PolyData;
use protocol::frames::{frame_file_name, parse_frame_file_name};
use std::path::Path;

/// The saturations of the rendered views (thesis Fig. 6.3-6.4 show early, middle, late).
pub const VIEW_SATURATIONS: [f64; 3] = [0.9, 0.5, 0.1];

/// The x axis of every plot here.
const SATURATION: &str = "network saturation (-)";

/// `(saturation, value(step))` for each of `steps`.
fn against_saturation<'a>(
    steps: impl IntoIterator<Item = &'a StepPoint>,
    value: impl Fn(&StepPoint) -> f64,
) -> Series {
    steps
        .into_iter()
        .map(|h| (h.step.saturation, value(h)))
        .collect()
}

/// `plots/forces.png`, `plots/force_cov.png`, `plots/damage.png`, `plots/bond_utilisation.png`.
pub fn write_all(dir: &Path, history: &[StepPoint]) -> Result<(), PlotError> {
    let plots = dir.join("plots");
    // Steps without loaded particles carry no force statistics.
    let loaded: Vec<&StepPoint> = history
        .iter()
        .filter(|h| h.step.loaded_particles > 0)
        .collect();
    let forces = |value: fn(&StepPoint) -> f64| against_saturation(loaded.iter().copied(), value);
    line_plot(
        &plots.join("forces.png"),
        "Capillary force per loaded particle",
        SATURATION,
        "force magnitude (mN)",
        &[
            ("mean".into(), forces(|h| h.step.force_mean_n * 1e3)),
            ("max".into(), forces(|h| h.step.force_max_n * 1e3)),
            ("min".into(), forces(|h| h.step.force_min_n * 1e3)),
            ("SD".into(), forces(|h| h.step.force_sd_n * 1e3)),
        ],
    )?;
    line_plot(
        &plots.join("force_cov.png"),
        "Coefficient of variation of the capillary force",
        SATURATION,
        "COV = SD / mean (-)",
        &[(
            "COV".into(),
            forces(|h| force_cov(h.step.force_mean_n, h.step.force_sd_n)),
        )],
    )?;
    let damage = |value: fn(&StepPoint) -> f64| against_saturation(history, value);
    line_plot(
        &plots.join("damage.png"),
        "Broken bonds",
        SATURATION,
        "damage (% of bonds initiated)",
        &[
            ("all".into(), damage(|h| h.damage.damage_percent)),
            ("tension".into(), damage(|h| h.damage.tension_percent)),
            ("shear".into(), damage(|h| h.damage.shear_percent)),
        ],
    )?;
    line_plot(
        &plots.join("bond_utilisation.png"),
        "Largest bond utilisation per coupling step",
        SATURATION,
        "max |F_n| / F_n,max (-)",
        &[("utilisation".into(), damage(|h| h.damage.bond_utilisation))],
    )
}

/// Why the rendered views could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum ViewsError {
    /// A frame or `bonds.csv` could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A frame lacks an array the views need.
    #[error("{path}: no array {name:?}")]
    MissingArray {
        /// The file.
        path: String,
        /// The array.
        name: &'static str,
    },
    /// Drawing failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// `plots/aggregate.png`: for each of [`VIEW_SATURATIONS`] the first VTK frame at or below it
/// (frames are written at every multiple of `[output] frame_saturation_interval`, so at the
/// default 0.1 exactly there): spheres coloured by capillary force, liquid-filled main pores,
/// the bonds broken up to that step by mode. Returns the coupling steps drawn; nothing is
/// written when no frame reaches 0.9 (a run stopped early, or frames switched off).
pub fn write_aggregate_views(dir: &Path, history: &[StepPoint]) -> Result<Vec<u64>, ViewsError> {
    let read_err = |path: &Path, e: Box<dyn std::error::Error + Send + Sync>| ViewsError::Read {
        path: path.display().to_string(),
        source: e,
    };
    // Coupling steps that have both a particles and a pores frame.
    let mut steps: Vec<u64> = match std::fs::read_dir(dir.join("vtk")) {
        Ok(entries) => entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                match parse_frame_file_name(&name) {
                    Some(("particles", k)) => Some(k),
                    _ => None,
                }
            })
            .filter(|&k| dir.join(frame_file_name("pores", k)).exists())
            .collect(),
        Err(_) => return Ok(Vec::new()),
    };
    steps.sort_unstable();
    let saturation_of = |k: u64| {
        history
            .iter()
            .find(|h| h.step.coupling_step == k)
            .map(|h| h.step.saturation)
    };
    let chosen: Vec<(f64, u64)> = VIEW_SATURATIONS
        .iter()
        .filter_map(|&target| {
            steps
                .iter()
                .find(|&&k| saturation_of(k).is_some_and(|s| s <= target + 1e-9))
                .map(|&k| (target, k))
        })
        .collect();
    if chosen.is_empty() {
        return Ok(Vec::new());
    }
    let bonds_path = dir.join("bonds.csv");
    let mut broken: Vec<(u64, [f64; 3], BreakMode)> = Vec::new();
    let mut reader =
        csv::Reader::from_path(&bonds_path).map_err(|e| read_err(&bonds_path, e.into()))?;
    let headers = reader
        .headers()
        .map_err(|e| read_err(&bonds_path, e.into()))?
        .clone();
    let column = |name: &str| headers.iter().position(|h| h == name);
    let (Some(step_col), Some(mode_col), Some(x_col)) =
        (column("coupling_step"), column("mode"), column("x"))
    else {
        return Err(read_err(&bonds_path, "missing columns".into()));
    };
    for row in reader.records() {
        let row = row.map_err(|e| read_err(&bonds_path, e.into()))?;
        let number = |i: usize| -> Result<f64, ViewsError> {
            row.get(i)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| read_err(&bonds_path, format!("row {row:?}").into()))
        };
        let mode = match row.get(mode_col) {
            Some("tension") => BreakMode::Tension,
            Some("shear") => BreakMode::Shear,
            _ => continue,
        };
        broken.push((
            number(step_col)? as u64,
            [number(x_col)?, number(x_col + 1)?, number(x_col + 2)?],
            mode,
        ));
    }
    let mut views = Vec::new();
    let mut largest_force = 0.0f64;
    for &(target, k) in &chosen {
        let read = |kind: &str| -> Result<(PolyData, std::path::PathBuf), ViewsError> {
            let path = dir.join(frame_file_name(kind, k));
            let text = std::fs::read_to_string(&path).map_err(|e| read_err(&path, e.into()))?;
            let data = PolyData::from_xml(&text).map_err(|e| read_err(&path, e.into()))?;
            Ok((data, path))
        };
        let array = |data: &PolyData, path: &Path, name: &'static str| {
            data.array(name)
                .map(|a| a.values.clone())
                .ok_or_else(|| ViewsError::MissingArray {
                    path: path.display().to_string(),
                    name,
                })
        };
        let (particles, path) = read("particles")?;
        let radius = array(&particles, &path, "radius")?;
        let force = array(&particles, &path, "force_magnitude")?;
        let balls: Vec<Ball> = particles
            .points
            .iter()
            .zip(radius.iter().zip(&force))
            .map(|(&centre, (&radius, &value))| Ball {
                centre,
                radius,
                value,
            })
            .collect();
        largest_force = force.iter().copied().fold(largest_force, f64::max);
        let (pores, path) = read("pores")?;
        let saturation = array(&pores, &path, "saturation")?;
        let boundary = array(&pores, &path, "boundary_layer")?;
        let liquid = pores
            .points
            .iter()
            .zip(saturation.iter().zip(&boundary))
            .filter(|(_, (&s, &bl))| s > 0.0 && bl == 0.0)
            .map(|(&p, _)| p)
            .collect();
        let breaks = broken
            .iter()
            .filter(|b| b.0 <= k)
            .map(|b| (b.1, b.2))
            .collect();
        let s = saturation_of(k).unwrap_or(target);
        views.push(View {
            title: format!("S = {s:.2} (step {k})"),
            balls,
            liquid,
            breaks,
        });
    }
    render_views(
        &dir.join("plots/aggregate.png"),
        &views,
        "capillary force |F| (N)",
        largest_force,
    )?;
    Ok(chosen.into_iter().map(|(_, k)| k).collect())
}
