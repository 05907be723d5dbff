//! The first load of a coupled run applied quasi-statically: in equal increments, each relaxed
//! to equilibrium, instead of in one jump from the unloaded packing.
//!
//! Why: the generated packing carries no capillary force; the first coupling step's forces
//! (those of the saturated aggregate) would otherwise arrive all at once, and the relaxation's
//! path to the new equilibrium (damped dynamics, or Newton iterates) passes through states in
//! which bonds carry more than at that equilibrium. Measured by `dem replay` on the first
//! force vector of the coupled runs (docs/dem.md, "The first load"): in one jump Mono 1000
//! breaks 16 bonds at strength 2e-3 and 63 at 1e-3, ramped in 300 increments 0 and 3, and the
//! ramped count no longer changes when the increments are multiplied by 3-10. Physically the
//! capillary forces build up as the menisci form, slowly against the DEM's time scale.

use super::{BondedAggregate, RelaxOutcome};
use crate::error::DemError;

impl BondedAggregate {
    /// Raises the external forces from zero to `forces` (as
    /// [`BondedAggregate::set_external_forces`]) in `increments` equal steps, k / increments
    /// x `forces`, and relaxes after each: the first load of a run (the forces set before
    /// are replaced, not ramped from).
    /// `increments = 1` is one [`BondedAggregate::set_external_forces`] plus
    /// [`BondedAggregate::relax`]. The outcome is that of the whole ramp: iterations,
    /// factorisations and broken bonds summed over the increments, converged when every
    /// increment converged, the largest utilisations and held forces seen, and the state after
    /// the last increment.
    pub fn relax_ramped(
        &mut self,
        forces: &[f64],
        increments: u32,
    ) -> Result<RelaxOutcome, DemError> {
        let increments = increments.max(1);
        // k / increments x forces; exactly `forces` at the last increment, bit for bit.
        let share = |k: u32| -> Vec<f64> {
            if k == increments {
                forces.to_vec()
            } else {
                let s = f64::from(k) / f64::from(increments);
                forces.iter().map(|f| f * s).collect()
            }
        };
        // The first increment's vector has the length and the non-finite entries of `forces`,
        // so a bad vector is refused before anything changes.
        self.set_external_forces(&share(1))?;
        let mut total = self.relax();
        for k in 2..=increments {
            self.set_external_forces(&share(k))?;
            total = merged(total, self.relax());
        }
        Ok(total)
    }
}

/// `sum` of the increments so far followed by `next`.
fn merged(mut sum: RelaxOutcome, next: RelaxOutcome) -> RelaxOutcome {
    sum.converged &= next.converged;
    sum.converged_absolute |= next.converged_absolute;
    sum.iterations += next.iterations;
    sum.factorizations += next.factorizations;
    sum.explicit_fallback |= next.explicit_fallback;
    sum.broken.extend(next.broken);
    sum.max_bond_utilisation = sum.max_bond_utilisation.max(next.max_bond_utilisation);
    sum.max_shear_utilisation = sum.max_shear_utilisation.max(next.max_shear_utilisation);
    sum.held_max_force = sum.held_max_force.max(next.held_max_force);
    // The state after the ramp: that of its last increment.
    sum.unbalanced_force_ratio = next.unbalanced_force_ratio;
    sum.intact_bonds = next.intact_bonds;
    sum.mean_unbalanced_force = next.mean_unbalanced_force;
    sum.mean_interaction_force = next.mean_interaction_force;
    sum.held_particles = next.held_particles;
    sum.held_loaded = next.held_loaded;
    sum
}
