//! `[dem]` section: the bonded DEM (thesis 6.1, Tab. 4.1; model.md sec. 7 and 8).
//!
//! The same contact stiffnesses, density and damping are used by `dem-proc generate` (thesis 4.1);
//! the bond strengths, friction and tolerances apply to the relaxation under capillary forces.

use protocol::config::{require_positive, ConfigError};
use serde::{Deserialize, Serialize};

/// How `BondedAggregate::relax` reaches each quasi-static equilibrium (docs/dem.md,
/// "Relaxation").
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Relaxation {
    /// Up to `implicit_iterations` Newton iterations on the static equilibrium with
    /// the tangent stiffness of the bonded network (bonds, contacts, walls; sparse Cholesky,
    /// kept from call to call while it still reduces the residual), steps limited to
    /// `implicit_step_limit`, bonds breaking only at equilibrium states; a Newton step that
    /// does not reduce the unbalanced force is undone, and explicit steps (as `explicit`)
    /// finish the relaxation from there. Same criterion as `explicit`. Not the default: its
    /// equilibria and broken bonds do not yet agree with `explicit` (docs/dem.md,
    /// "Relaxation").
    Implicit,
    /// Default. Explicit time steps with Cundall local damping (thesis 6.1, Yade), until xi
    /// is met.
    #[default]
    Explicit,
}

/// Where the normal force of a pair without bond is zero once the pair has opened: what the
/// "frictional contact without cohesion" a broken bond becomes (model.md sec. 7) does when it
/// is pulled apart and pushed back (docs/dem.md, "Bonds").
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ContactAfterBreak {
    /// A broken bond's contact keeps the overlap at bonding as its zero-force point for good:
    /// after a tensile break the pair pushes back only once it is as close again as when it
    /// was bonded (the default until the damage study of docs/results.md 2.4).
    BondingOverlap,
    /// Default. As Yade's JCFpm (the thesis' DEM) with its default `neverErase = false`: a
    /// pair without bond that opens below its zero-force overlap has it re-formed at the
    /// overlap of that moment, never below touching (reference = max(overlap, 0)); a tensile
    /// break thus leaves a contact that pushes back as soon as the pair closes again from the
    /// overlap of the break. Pairs never bonded have zero there already and are unchanged.
    #[default]
    Reformed,
}

/// `[dem]` settings. SI units; defaults are thesis Tab. 4.1 and model.md sec. 8.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DemConfig {
    /// Elastic modulus E (Pa) in k_n = 2 E R1 R2 / (R1 + R2). Default 30e9 Pa (Tab. 4.1).
    pub young_modulus: f64,
    /// Stiffness ratio psi = k_s / k_n (-). Default 0.2 (Tab. 4.1).
    pub stiffness_ratio: f64,
    /// Bond tensile strength sigma_t (Pa); F_n,max = sigma_t pi min(R1, R2)^2.
    /// Default 4e6 Pa (Tab. 4.1).
    pub tensile_strength: f64,
    /// Bond cohesion c (Pa); F_s,max = c pi min(R1, R2)^2 + F_n tan(phi). Default 40e6 Pa.
    pub cohesion: f64,
    /// Interparticle friction angle phi (degrees) of the coupled run. Default 30 deg (thesis 6.1).
    pub friction_angle_deg: f64,
    /// Cundall local damping coefficient (-), 0 <= lambda < 1. Default 0.2 (Yade default).
    pub local_damping: f64,
    /// Equilibrium when the unbalanced force ratio xi (Eq. 6.10) drops below this (-).
    /// Default 0.01 (model.md sec. 8).
    pub unbalanced_force_tolerance: f64,
    /// Upper bound on iterations of one relaxation. Default 200000.
    pub max_iterations: u64,
    /// Iterations between two evaluations of xi during a relaxation. Default 10.
    pub check_interval: u64,
    /// Whether a relaxation in which a bond broke must end by xi < tol (or at
    /// `max_iterations`) only. Every relaxation can also end by the absolute criterion (mean
    /// unbalanced force below tol times the mean interaction force of the last equilibrium,
    /// there for loads that vanish); with `true` it is refused once a bond broke in the
    /// relaxation, so that the load the break sheds is followed until the aggregate carries
    /// it (a cascade is not cut off). Default true: with it and the re-formed contact the
    /// damage at the calibration strengths moves by less than 5 points when the tolerance,
    /// the check interval or the coupling interval is halved (docs/results.md 2.4).
    pub follow_cascades: bool,
    /// Zero-force overlap of a broken bond's contact once the pair opens (`"bonding-overlap"`
    /// or `"reformed"`, [`ContactAfterBreak`]). Default `"reformed"` (JCFpm's).
    pub contact_after_break: ContactAfterBreak,
    /// Pairs with centre distance <= factor * (R1 + R2) are bonded (-). Default 1.0 (touching).
    pub bond_detection_factor: f64,
    /// Multiplies sigma_t and c (-). Default 1 (Tab. 4.1 as published); model.md sec. 8 explains
    /// the calibration preset 1e-3.
    pub strength_scale: f64,
    /// Multiplies every external (capillary) force before it is applied (-). Default 1.
    pub force_scale: f64,
    /// The first coupling step's forces are applied from zero in this many equal increments,
    /// each relaxed to equilibrium (>= 1; 1 = in one jump). Default 300: the generated packing
    /// carries no capillary force, and a jump to the first load breaks bonds on the way to an
    /// equilibrium at which they would hold (Mono 1000 at strength 1e-3: 63 in one jump, 3
    /// ramped; more increments change nothing; docs/dem.md, "The first load").
    pub first_load_increments: u32,
    /// Particle material density (kg/m^3). Default 2500 kg/m^3 (soda-lime glass). Without gravity
    /// it sets only the time scale, not the quasi-static equilibrium.
    pub density: f64,
    /// Density scaling for quasi-static runs: each particle's inertial mass is raised so that its
    /// critical time step equals the largest particle's. Changes the path to equilibrium, not the
    /// equilibrium itself. No effect on monodisperse packings. Default true.
    pub density_scaling: bool,
    /// Time step = safety * min_i sqrt(m_i / (2 E R_i)) (-), 2 E R_i being the stiffest contact
    /// particle i can have. Default 0.5.
    pub time_step_safety: f64,
    /// Verlet skin of the neighbour list as a fraction of the mean radius (-). Default 0.2.
    pub neighbour_skin: f64,
    /// How each equilibrium is reached: `explicit` (default) or `implicit`.
    pub relaxation: Relaxation,
    /// `implicit`: largest displacement of a particle in one Newton iteration, as a fraction
    /// of the mean radius (-). Keeps the linearised steps of a sphere rolling about its
    /// neighbours short enough that the distance error of a straight step, ~ step^2 / (2 d),
    /// stays far below a bond's breaking stretch. Default 1e-3.
    pub implicit_step_limit: f64,
    /// `implicit`: Newton iterations per relaxation; when they have not met the criterion,
    /// explicit steps finish from their state (-). Default 8.
    pub implicit_iterations: u64,
    /// `implicit`: the stiffness factor is refreshed when one iteration leaves more than this
    /// fraction of the mean unbalanced force (-). Default 0.95: a kept factor that still
    /// reduces the residual is cheaper than a new one (Mono 1000 replay: 0.1 gives 314
    /// factorisations in 1000 steps, 0.95 gives 43, at 2/3 of the CPU time).
    pub implicit_refresh_ratio: f64,
    /// Threads of the contact loop and the integration (>= 1). Results are bit-identical for
    /// any count. Default 1 (a coupled run already has two processes on a 2-core machine).
    pub threads: usize,
    /// The threads are used only for aggregates of at least this many particles; below, the
    /// cost of handing out the work exceeds the gain. Default 4000 (docs/dem.md, "Threads").
    pub parallel_min_particles: usize,
}

impl Default for DemConfig {
    fn default() -> Self {
        Self {
            young_modulus: 30e9,
            stiffness_ratio: 0.2,
            tensile_strength: 4e6,
            cohesion: 40e6,
            friction_angle_deg: 30.0,
            local_damping: 0.2,
            unbalanced_force_tolerance: 0.01,
            max_iterations: 200_000,
            check_interval: 10,
            follow_cascades: true,
            contact_after_break: ContactAfterBreak::default(),
            bond_detection_factor: 1.0,
            strength_scale: 1.0,
            force_scale: 1.0,
            first_load_increments: 300,
            density: 2500.0,
            density_scaling: true,
            time_step_safety: 0.5,
            neighbour_skin: 0.2,
            relaxation: Relaxation::Explicit,
            implicit_step_limit: 1e-3,
            implicit_iterations: 8,
            implicit_refresh_ratio: 0.95,
            threads: 1,
            parallel_min_particles: 4000,
        }
    }
}

impl DemConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive("dem.young_modulus", self.young_modulus)?;
        require_positive("dem.stiffness_ratio", self.stiffness_ratio)?;
        require_positive("dem.tensile_strength", self.tensile_strength)?;
        require_positive("dem.cohesion", self.cohesion)?;
        if !(self.friction_angle_deg.is_finite() && (0.0..90.0).contains(&self.friction_angle_deg))
        {
            return Err(ConfigError::invalid(
                "dem.friction_angle_deg",
                self.friction_angle_deg,
                "must be in [0, 90) degrees",
            ));
        }
        if !(self.local_damping.is_finite() && (0.0..1.0).contains(&self.local_damping)) {
            return Err(ConfigError::invalid(
                "dem.local_damping",
                self.local_damping,
                "must be in [0, 1)",
            ));
        }
        require_positive(
            "dem.unbalanced_force_tolerance",
            self.unbalanced_force_tolerance,
        )?;
        if self.max_iterations == 0 {
            return Err(ConfigError::invalid(
                "dem.max_iterations",
                self.max_iterations,
                "must be >= 1",
            ));
        }
        if self.check_interval == 0 {
            return Err(ConfigError::invalid(
                "dem.check_interval",
                self.check_interval,
                "must be >= 1",
            ));
        }
        require_positive("dem.bond_detection_factor", self.bond_detection_factor)?;
        require_positive("dem.strength_scale", self.strength_scale)?;
        require_positive("dem.force_scale", self.force_scale)?;
        if self.first_load_increments == 0 {
            return Err(ConfigError::invalid(
                "dem.first_load_increments",
                self.first_load_increments,
                "must be >= 1",
            ));
        }
        require_positive("dem.density", self.density)?;
        if !(self.time_step_safety.is_finite()
            && self.time_step_safety > 0.0
            && self.time_step_safety <= 1.0)
        {
            return Err(ConfigError::invalid(
                "dem.time_step_safety",
                self.time_step_safety,
                "must be in (0, 1]",
            ));
        }
        require_positive("dem.neighbour_skin", self.neighbour_skin)?;
        require_positive("dem.implicit_step_limit", self.implicit_step_limit)?;
        if !(self.implicit_refresh_ratio > 0.0 && self.implicit_refresh_ratio < 1.0) {
            return Err(ConfigError::invalid(
                "dem.implicit_refresh_ratio",
                self.implicit_refresh_ratio,
                "must be in (0, 1)",
            ));
        }
        if self.threads == 0 {
            return Err(ConfigError::invalid(
                "dem.threads",
                self.threads,
                "must be >= 1",
            ));
        }
        Ok(())
    }

    /// tan(phi) of the friction angle.
    pub fn friction_tan(&self) -> f64 {
        self.friction_angle_deg.to_radians().tan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        DemConfig::default().validate().unwrap();
        let bad = DemConfig {
            young_modulus: -1.0,
            ..DemConfig::default()
        };
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("dem.young_modulus"), "{err}");
        let bad = DemConfig {
            local_damping: 1.0,
            ..DemConfig::default()
        };
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("dem.local_damping"), "{err}");
    }
}
