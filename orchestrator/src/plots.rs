//! The coupled run's own plots (PNG in `plots/`): capillary force statistics and damage versus
//! network saturation. The drying plots come from pnm-proc.

use crate::results_dir::{force_cov, StepPoint};
use results::plot::{line_plot, PlotError, Series};
use std::path::Path;

/// `plots/forces.png`, `plots/force_cov.png`, `plots/damage.png`, `plots/bond_utilisation.png`.
pub fn write_all(dir: &Path, history: &[StepPoint]) -> Result<(), PlotError> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| PlotError {
        path: plots.display().to_string(),
        message: e.to_string(),
    })?;
    // Steps without loaded particles carry no force statistics.
    let loaded: Vec<&StepPoint> = history
        .iter()
        .filter(|h| h.pnm.loaded_particles > 0)
        .collect();
    let series = |f: &dyn Fn(&StepPoint) -> f64| -> Series {
        loaded.iter().map(|h| (h.pnm.saturation, f(h))).collect()
    };
    line_plot(
        &plots.join("forces.png"),
        "Capillary force per loaded particle",
        "network saturation (-)",
        "force magnitude (mN)",
        &[
            ("mean".into(), series(&|h| h.pnm.force_mean * 1e3)),
            ("max".into(), series(&|h| h.pnm.force_max * 1e3)),
            ("min".into(), series(&|h| h.pnm.force_min * 1e3)),
            ("SD".into(), series(&|h| h.pnm.force_sd * 1e3)),
        ],
    )?;
    line_plot(
        &plots.join("force_cov.png"),
        "Coefficient of variation of the capillary force",
        "network saturation (-)",
        "COV = SD / mean (-)",
        &[("COV".into(), series(&|h| force_cov(&h.pnm)))],
    )?;
    let all = |f: &dyn Fn(&StepPoint) -> f64| -> Series {
        history.iter().map(|h| (h.pnm.saturation, f(h))).collect()
    };
    line_plot(
        &plots.join("damage.png"),
        "Broken bonds",
        "network saturation (-)",
        "damage (% of bonds initiated)",
        &[
            ("all".into(), all(&|h| h.damage.damage_percent)),
            ("tension".into(), all(&|h| h.damage.tension_percent)),
            ("shear".into(), all(&|h| h.damage.shear_percent)),
        ],
    )?;
    line_plot(
        &plots.join("bond_utilisation.png"),
        "Largest bond utilisation per coupling step",
        "network saturation (-)",
        "max |F_n| / F_n,max (-)",
        &[("utilisation".into(), all(&|h| h.damage.bond_utilisation))],
    )
}
