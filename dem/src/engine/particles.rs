//! Particle state, stored as one array per quantity (ids are indices).

use crate::contact::wall_stiffness;
use nalgebra::Vector3;
use run_config::DemConfig;

/// How masses and the stable time step follow from the radii ([`Particles::set_masses`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Inertia {
    /// Solid density rho (kg/m^3).
    pub density: f64,
    /// Fraction of the critical time step used (-).
    pub time_step_safety: f64,
    /// Raise the inertial masses so that every particle has the same critical step.
    pub density_scaling: bool,
}

impl Inertia {
    /// The `[dem]` values.
    pub fn from_config(dem: &DemConfig) -> Self {
        Self {
            density: dem.density,
            time_step_safety: dem.time_step_safety,
            density_scaling: dem.density_scaling,
        }
    }
}

/// Spheres with translational and rotational state. Inertial masses may be density-scaled.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Particles {
    /// Centres (m).
    pub pos: Vec<Vector3<f64>>,
    /// Velocities (m/s).
    pub vel: Vec<Vector3<f64>>,
    /// Angular velocities (rad/s).
    pub ang_vel: Vec<Vector3<f64>>,
    /// Force accumulator of the current step (N).
    pub force: Vec<Vector3<f64>>,
    /// Torque accumulator of the current step (N m).
    pub torque: Vec<Vector3<f64>>,
    /// External force set by the caller, applied every step (N).
    pub external: Vec<Vector3<f64>>,
    /// Radii (m).
    pub radius: Vec<f64>,
    /// 1 / inertial mass (1/kg).
    pub inv_mass: Vec<f64>,
    /// 1 / inertial moment of inertia (1/(kg m^2)).
    pub inv_inertia: Vec<f64>,
    /// Held particles stay where they are: no external force, not integrated (see
    /// [`crate::engine::Simulation::hold_unbonded`]). Their contacts still act on neighbours.
    pub held: Vec<bool>,
}

impl Particles {
    /// Particles at rest at `centres` with `radii`, masses not set yet ([`Simulation::new`]
    /// sets them).
    ///
    /// [`Simulation::new`]: crate::engine::Simulation::new
    pub fn new(centres: Vec<Vector3<f64>>, radii: Vec<f64>) -> Self {
        let n = centres.len();
        Self {
            pos: centres,
            vel: vec![Vector3::zeros(); n],
            ang_vel: vec![Vector3::zeros(); n],
            force: vec![Vector3::zeros(); n],
            torque: vec![Vector3::zeros(); n],
            external: vec![Vector3::zeros(); n],
            radius: radii,
            inv_mass: vec![0.0; n],
            inv_inertia: vec![0.0; n],
            held: vec![false; n],
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// True when there is no particle.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Sets masses m = rho 4/3 pi R^3 and inertia 2/5 m R^2 and returns the stable time step
    /// `time_step_safety * min_i sqrt(m_i / (2 E R_i))` for elastic modulus `young` (Pa);
    /// 2 E R_i bounds the stiffness of any contact of i.
    ///
    /// With `density_scaling`, the time step is instead taken from the particle with the
    /// largest sqrt(m_i / (2 E R_i)) and every other particle's inertial mass (and inertia) is
    /// raised so that its own critical step equals it. Statics are unchanged (no gravity).
    pub fn set_masses(&mut self, inertia: &Inertia, young: f64) -> f64 {
        let Inertia {
            density,
            time_step_safety: safety,
            density_scaling,
        } = *inertia;
        let mass: Vec<f64> = self
            .radius
            .iter()
            .map(|r| density * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
            .collect();
        let critical = |i: usize| (mass[i] / wall_stiffness(young, self.radius[i])).sqrt();
        let indices = 0..self.len();
        let t_crit = if density_scaling {
            indices.map(critical).fold(0.0, f64::max)
        } else {
            indices.map(critical).fold(f64::INFINITY, f64::min)
        };
        for (i, &m0) in mass.iter().enumerate() {
            let r = self.radius[i];
            let m = if density_scaling {
                m0.max(t_crit * t_crit * wall_stiffness(young, r))
            } else {
                m0
            };
            self.inv_mass[i] = 1.0 / m;
            self.inv_inertia[i] = 1.0 / (0.4 * m * r * r);
        }
        safety * t_crit
    }
}
