//! The run's per-step history, read back from `steps.csv` and `bonds.csv` when the run ends.
//!
//! The plots and the `.pvd` series need every coupling step's saturation, drying time, force
//! statistics and damage so far. Kept in memory they grew the orchestrator by ~120 bytes a
//! step, and every checkpoint with them (issue 15's soak). The tables already hold all of it,
//! flushed per step, with numbers written as the shortest text that parses back to the same
//! `f64`; so nothing per step stays in memory while the run goes, and the history is read
//! back from the tables once, at the end (a resumed run's tables hold the steps before the
//! checkpoint too).

use crate::damage::{percent_of, DamagePoint};
use crate::results_dir::StepRow;
use std::path::{Path, PathBuf};

/// One coupling step as the plots and the `.pvd` series need it.
#[derive(Clone, Debug, PartialEq)]
pub struct StepPoint {
    /// The step's row of `steps.csv`.
    pub step: StepRow,
    /// Damage after the step.
    pub damage: DamagePoint,
}

/// Why the history could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    /// A table could not be opened or a row parsed.
    #[error("{}: {source}", path.display())]
    Table {
        /// The table.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: csv::Error,
    },
    /// `bonds.csv` lists a bond broken in a step that `steps.csv` does not have, or steps
    /// out of order.
    #[error(
        "{}: a bond broken in coupling step {step}, which steps.csv does not list in order",
        path.display()
    )]
    BondOutsideSteps {
        /// `bonds.csv`.
        path: PathBuf,
        /// The coupling step of the bond.
        step: u64,
    },
    /// The bonds of a step in `bonds.csv` are not as many as `steps.csv` says broke in it.
    #[error(
        "coupling step {step}: steps.csv says {in_steps} bonds broke, bonds.csv lists {in_bonds}"
    )]
    BrokenCountMismatch {
        /// The coupling step.
        step: u64,
        /// `bonds_broken` of `steps.csv`.
        in_steps: usize,
        /// Rows of `bonds.csv` with that step.
        in_bonds: usize,
    },
}

/// The columns of `bonds.csv` the damage by mode needs.
#[derive(serde::Deserialize)]
struct BondMode {
    coupling_step: u64,
    mode: String,
}

/// Bonds broken in one coupling step, by mode.
#[derive(Default)]
struct Broken {
    all: usize,
    tension: u64,
    shear: u64,
}

/// Every completed step of the run in `dir`, in order, with the damage after it as
/// [`crate::damage::DamageTotals::record`] computed it (`bonds_initiated` from the handshake).
pub fn read(dir: &Path, bonds_initiated: u64) -> Result<Vec<StepPoint>, HistoryError> {
    let table = |name: &str| {
        let path = dir.join(name);
        csv::Reader::from_path(&path)
            .map_err(|source| HistoryError::Table {
                path: path.clone(),
                source,
            })
            .map(|r| (r, path))
    };
    let (mut steps, steps_path) = table("steps.csv")?;
    let (mut bonds, bonds_path) = table("bonds.csv")?;
    let mut bond_rows = bonds.deserialize::<BondMode>();
    let mut next_bond = || {
        bond_rows
            .next()
            .transpose()
            .map_err(|source| HistoryError::Table {
                path: bonds_path.clone(),
                source,
            })
    };
    let outside = |step: u64| HistoryError::BondOutsideSteps {
        path: dir.join("bonds.csv"),
        step,
    };
    let mut pending = next_bond()?;
    let (mut tension, mut shear, mut all) = (0u64, 0u64, 0u64);
    let mut points = Vec::new();
    for row in steps.deserialize::<StepRow>() {
        let step: StepRow = row.map_err(|source| HistoryError::Table {
            path: steps_path.clone(),
            source,
        })?;
        let mut broken = Broken::default();
        while let Some(bond) = pending.take_if(|b| b.coupling_step <= step.coupling_step) {
            if bond.coupling_step < step.coupling_step {
                return Err(outside(bond.coupling_step));
            }
            match bond.mode.as_str() {
                "tension" => broken.tension += 1,
                "shear" => broken.shear += 1,
                _ => {}
            }
            broken.all += 1;
            pending = next_bond()?;
        }
        if broken.all != step.bonds_broken {
            return Err(HistoryError::BrokenCountMismatch {
                step: step.coupling_step,
                in_steps: step.bonds_broken,
                in_bonds: broken.all,
            });
        }
        all += broken.all as u64;
        tension += broken.tension;
        shear += broken.shear;
        let damage = DamagePoint {
            damage_percent: percent_of(all, bonds_initiated),
            tension_percent: percent_of(tension, bonds_initiated),
            shear_percent: percent_of(shear, bonds_initiated),
            bond_utilisation: step.max_bond_utilisation,
        };
        points.push(StepPoint { step, damage });
    }
    if let Some(b) = pending {
        return Err(outside(b.coupling_step));
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::damage::DamageTotals;
    use crate::exchange::StepReports;
    use crate::results_dir::Results;
    use protocol::messages::{BondBreak, BreakMode, DemReportHeader, PnmReport};
    use run_config::DemConfig;

    /// Coupling step `k` of a made-up run: awkward numbers (no short decimal form), a few
    /// bonds broken in some steps, of every mode.
    fn step(k: u64) -> StepReports {
        let x = (k as f64 + 1.0).sqrt() / 3.0;
        let broken = (0..k % 4)
            .map(|i| {
                let mode = [BreakMode::Tension, BreakMode::Shear, BreakMode::Unknown][i as usize];
                BondBreak::new(10 * k + i, [k, k + i + 1], mode, [x, -x, 1e-7 * x])
            })
            .collect();
        StepReports {
            pnm: PnmReport {
                coupling_step: k,
                drying_step: 3 * k,
                time_s: 1e-3 * x * k as f64,
                saturation: 1.0 - x / 10.0,
                evaporation_rate: 1e-11 / x,
                loaded_particles: k % 3,
                force_mean: 1e-5 * x,
                force_sd: 1e-6 / x,
                force_max: 3e-5 * x,
                force_min: 1e-7 * x,
                ..PnmReport::default()
            },
            dem: DemReportHeader {
                coupling_step: k,
                iterations: 17 * k,
                converged: 1,
                max_bond_utilisation: x / 7.0,
                intact_bonds: 100 - k,
                weakest_bond_strength_n: 1e-4,
                ..DemReportHeader::default()
            },
            broken,
        }
    }

    #[test]
    fn the_history_read_back_is_what_the_run_recorded_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("history-{}", std::process::id()));
        let mut totals = DamageTotals::new(&DemConfig::default());
        totals.bonds_initiated = 37;
        let mut results = Results::create(&dir, totals).expect("create");
        let mut expected = Vec::new();
        for k in 0..40 {
            let reports = step(k);
            results.record_step(&reports).expect("record");
            let d = &results.damage;
            expected.push(StepPoint {
                step: StepRow::of(&reports),
                damage: DamagePoint {
                    damage_percent: d.damage_percent,
                    tension_percent: d.damage_tension_percent,
                    shear_percent: d.damage_shear_percent,
                    bond_utilisation: reports.dem.max_bond_utilisation,
                },
            });
        }
        let back = read(&dir, 37).expect("read back");
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(back.len(), expected.len());
        for (b, e) in back.iter().zip(&expected) {
            assert_eq!(b, e, "step {}", e.step.coupling_step);
        }
        assert!(back.last().is_some_and(|p| p.damage.damage_percent > 0.0));
    }

    #[test]
    fn a_bond_of_a_step_the_steps_table_lacks_is_refused() {
        let dir = std::env::temp_dir().join(format!("history-bad-{}", std::process::id()));
        let mut results =
            Results::create(&dir, DamageTotals::new(&DemConfig::default())).expect("create");
        results.record_step(&step(2)).expect("record");
        drop(results);
        let steps = dir.join("steps.csv");
        let text = std::fs::read_to_string(&steps).expect("steps.csv");
        let header = text.lines().next().expect("header");
        std::fs::write(&steps, format!("{header}\n")).expect("write");
        let err = read(&dir, 1).expect_err("a bond without its step");
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            matches!(err, HistoryError::BondOutsideSteps { step: 2, .. }),
            "{err}"
        );
    }
}
