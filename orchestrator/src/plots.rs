//! The coupled run's own plots (PNG in `plots/`): capillary force statistics and damage versus
//! network saturation. The drying plots come from pnm-proc.

use crate::results_dir::{force_cov, StepPoint};
use output::plot::{line_plot, PlotError, Series};
use std::path::Path;

/// The x axis of every plot here.
const SATURATION: &str = "network saturation (-)";

/// `(saturation, value(step))` for each of `steps`.
fn against_saturation<'a>(
    steps: impl IntoIterator<Item = &'a StepPoint>,
    value: impl Fn(&StepPoint) -> f64,
) -> Series {
    steps
        .into_iter()
        .map(|h| (h.pnm.saturation, value(h)))
        .collect()
}

/// `plots/forces.png`, `plots/force_cov.png`, `plots/damage.png`, `plots/bond_utilisation.png`.
pub fn write_all(dir: &Path, history: &[StepPoint]) -> Result<(), PlotError> {
    let plots = dir.join("plots");
    // Steps without loaded particles carry no force statistics.
    let loaded: Vec<&StepPoint> = history
        .iter()
        .filter(|h| h.pnm.loaded_particles > 0)
        .collect();
    let forces = |value: fn(&StepPoint) -> f64| against_saturation(loaded.iter().copied(), value);
    line_plot(
        &plots.join("forces.png"),
        "Capillary force per loaded particle",
        SATURATION,
        "force magnitude (mN)",
        &[
            ("mean".into(), forces(|h| h.pnm.force_mean * 1e3)),
            ("max".into(), forces(|h| h.pnm.force_max * 1e3)),
            ("min".into(), forces(|h| h.pnm.force_min * 1e3)),
            ("SD".into(), forces(|h| h.pnm.force_sd * 1e3)),
        ],
    )?;
    line_plot(
        &plots.join("force_cov.png"),
        "Coefficient of variation of the capillary force",
        SATURATION,
        "COV = SD / mean (-)",
        &[("COV".into(), forces(|h| force_cov(&h.pnm)))],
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
