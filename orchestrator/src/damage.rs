//! `damage.json`: what the bonded aggregate suffered over the run (model.md section 8).
//!
//! Pi = force_scale x max |F_cap| / min F_n,max compares the largest capillary force the DEM
//! applied with the weakest bond; with thesis Tab. 4.1 strengths it is ~1e-3 and no bond breaks.

use protocol::messages::{BondBreak, BreakMode, DemReportHeader, PnmReport};
use run_config::DemConfig;
use serde::Serialize;

/// `n` bonds as a share of `initiated`, %; 0 when no bond was made.
pub fn percent_of(n: u64, initiated: u64) -> f64 {
    if initiated > 0 {
        100.0 * n as f64 / initiated as f64
    } else {
        0.0
    }
}

/// Damage after one coupling step, for the plot against saturation ([`crate::history`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct DamagePoint {
    /// Broken bonds so far / bonds initiated, %.
    pub damage_percent: f64,
    /// Broken in tension so far, %.
    pub tension_percent: f64,
    /// Broken in shear so far, %.
    pub shear_percent: f64,
    /// Largest |F_n| / F_n,max over intact bonds in this step.
    pub bond_utilisation: f64,
}

/// Running totals, written as `damage.json`.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct DamageTotals {
    /// How the strengths relate to thesis Tab. 4.1 (`strength_scale` = 1 is Tab. 4.1).
    pub strengths: String,
    /// `[dem] strength_scale`.
    pub strength_scale: f64,
    /// `[dem] force_scale` (the DEM multiplies the capillary forces by it).
    pub force_scale: f64,
    /// Bonds made at the start (the DEM's handshake).
    pub bonds_initiated: u64,
    /// Bonds broken in all.
    pub bonds_broken: u64,
    /// Broken in tension (mode 1).
    pub broken_tension: u64,
    /// Broken in shear (mode 2).
    pub broken_shear: u64,
    /// Broken with the mode unknown (a DEM whose break rule does not tell the modes apart,
    /// protocol version 3).
    pub broken_mode_unknown: u64,
    /// bonds_broken / bonds_initiated, %.
    pub damage_percent: f64,
    /// broken_tension / bonds_initiated, %.
    pub damage_tension_percent: f64,
    /// broken_shear / bonds_initiated, %.
    pub damage_shear_percent: f64,
    /// Largest bond utilisation |F_n| / F_n,max seen in any step.
    pub max_bond_utilisation: f64,
    /// Saturation at that step.
    pub max_bond_utilisation_saturation: f64,
    /// Largest capillary force magnitude on a particle in any step, N (before force_scale).
    pub max_capillary_force_n: f64,
    /// Smallest tensile strength F_n,max among the bonds made, N (from the DEM).
    pub weakest_bond_strength_n: Option<f64>,
    /// Pi = force_scale x max_capillary_force_n / weakest_bond_strength_n.
    pub pi: Option<f64>,
    /// Saturation of the first broken bond.
    pub first_break_saturation: Option<f64>,
    /// Coupling steps recorded.
    pub coupling_steps: u64,
    /// Saturation at the last recorded step.
    pub final_saturation: Option<f64>,
    /// What the pore network did following the particles (two-way coupling; zeros in
    /// one-way runs).
    pub network_following: NetworkFollowing,
}

/// The totals of `pnm-proc`'s `network_updates.json` (two-way coupling, model.md section 9)
/// that `damage.json` repeats; all zero when the network did not follow the particles.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct NetworkFollowing {
    /// Coupling steps whose DEM positions changed the network.
    pub updates: u64,
    /// 2-3 and 3-2 flips of the regular triangulation.
    pub flips: u64,
    /// Triangulations built from scratch.
    pub rebuilds: u64,
    /// Pores created plus pores removed.
    pub topology_changes: u64,
    /// The liquid ledger, kg (signed): initial = remaining + evaporated + this.
    pub liquid_adjustment_kg: f64,
}

impl NetworkFollowing {
    /// The totals of a `network_updates.json` document (missing keys read as zero).
    pub fn from_json(v: &serde_json::Value) -> Self {
        let count = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
        Self {
            updates: count("updates"),
            flips: count("flips"),
            rebuilds: count("rebuilds"),
            topology_changes: count("topology_changes"),
            liquid_adjustment_kg: v
                .get("liquid_adjustment_kg")
                .and_then(serde_json::Value::as_f64)
                .unwrap_or(0.0),
        }
    }
}

impl DamageTotals {
    /// Empty totals for a run with `dem` settings.
    pub fn new(dem: &DemConfig) -> Self {
        let strengths = if dem.strength_scale == 1.0 {
            "thesis Tab. 4.1 (strength_scale = 1)".to_string()
        } else {
            format!(
                "calibration, not physics: Tab. 4.1 strengths x {} (strength_scale)",
                dem.strength_scale
            )
        };
        Self {
            strengths,
            strength_scale: dem.strength_scale,
            force_scale: dem.force_scale,
            bonds_initiated: 0,
            bonds_broken: 0,
            broken_tension: 0,
            broken_shear: 0,
            broken_mode_unknown: 0,
            damage_percent: 0.0,
            damage_tension_percent: 0.0,
            damage_shear_percent: 0.0,
            max_bond_utilisation: 0.0,
            max_bond_utilisation_saturation: 1.0,
            max_capillary_force_n: 0.0,
            weakest_bond_strength_n: None,
            pi: None,
            first_break_saturation: None,
            coupling_steps: 0,
            final_saturation: None,
            network_following: NetworkFollowing::default(),
        }
    }

    /// Adds one coupling step.
    pub fn record(&mut self, pnm: &PnmReport, dem: &DemReportHeader, broken: &[BondBreak]) {
        for b in broken {
            match b.mode() {
                Some(BreakMode::Tension) => self.broken_tension += 1,
                Some(BreakMode::Shear) => self.broken_shear += 1,
                Some(BreakMode::Unknown) | None => self.broken_mode_unknown += 1,
            }
            self.bonds_broken += 1;
        }
        if !broken.is_empty() && self.first_break_saturation.is_none() {
            self.first_break_saturation = Some(pnm.saturation);
        }
        if dem.max_bond_utilisation > self.max_bond_utilisation {
            self.max_bond_utilisation = dem.max_bond_utilisation;
            self.max_bond_utilisation_saturation = pnm.saturation;
        }
        self.max_capillary_force_n = self.max_capillary_force_n.max(pnm.force_max);
        if dem.weakest_bond_strength_n.is_finite() && dem.weakest_bond_strength_n > 0.0 {
            self.weakest_bond_strength_n = Some(dem.weakest_bond_strength_n);
        }
        self.pi = self
            .weakest_bond_strength_n
            .map(|w| self.force_scale * self.max_capillary_force_n / w);
        let percent = |n: u64| percent_of(n, self.bonds_initiated);
        self.damage_percent = percent(self.bonds_broken);
        self.damage_tension_percent = percent(self.broken_tension);
        self.damage_shear_percent = percent(self.broken_shear);
        self.coupling_steps += 1;
        self.final_saturation = Some(pnm.saturation);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn totals_by_mode_percentages_and_pi() {
        let mut d = DamageTotals::new(&DemConfig {
            strength_scale: 1e-3,
            force_scale: 2.0,
            ..DemConfig::default()
        });
        assert!(d.strengths.starts_with("calibration"));
        d.bonds_initiated = 8;
        let pnm = PnmReport {
            saturation: 0.5,
            force_max: 3e-4,
            ..PnmReport::default()
        };
        let dem = DemReportHeader {
            max_bond_utilisation: 0.7,
            weakest_bond_strength_n: 4e-4,
            ..DemReportHeader::default()
        };
        let breaks = [
            BondBreak::new(0, [0, 1], BreakMode::Tension, [0.0; 3]),
            BondBreak::new(3, [2, 5], BreakMode::Shear, [0.0; 3]),
            BondBreak::new(4, [2, 6], BreakMode::Tension, [0.0; 3]),
            BondBreak::new(5, [3, 6], BreakMode::Unknown, [0.0; 3]),
        ];
        d.record(&pnm, &dem, &breaks);
        assert_eq!(
            (
                d.broken_tension,
                d.broken_shear,
                d.broken_mode_unknown,
                d.bonds_broken
            ),
            (2, 1, 1, 4)
        );
        assert_eq!(d.damage_percent, 50.0);
        assert_eq!(d.damage_tension_percent, 25.0);
        assert_eq!(d.pi, Some(2.0 * 3e-4 / 4e-4));
        assert_eq!(d.first_break_saturation, Some(0.5));
        let later = PnmReport {
            saturation: 0.2,
            force_max: 1e-4,
            ..PnmReport::default()
        };
        d.record(&later, &DemReportHeader::default(), &[]);
        assert_eq!(d.max_capillary_force_n, 3e-4);
        assert_eq!(d.max_bond_utilisation_saturation, 0.5);
        assert_eq!(d.first_break_saturation, Some(0.5));
        assert_eq!(d.final_saturation, Some(0.2));
    }
}
