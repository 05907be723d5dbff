//! The "DEM" of this example: every particle is tied to its starting position by a linear
//! spring of stiffness k and moves overdamped under the external (capillary) force F:
//!
//! ```text
//! gamma dx/dt = F - k (x - x0)     equilibrium: x = x0 + F / k
//! ```
//!
//! No contacts, no bonds, no walls: replace this module with your DEM. It is solved by
//! explicit Euler steps of size dt = alpha gamma / k (`step_fraction` alpha, stable for
//! 0 < alpha < 2) on the displacements u = x - x0 (not on x: near x0 an update of x smaller
//! than its last bit would be lost), starting from the previous step's, until the unbalanced
//! force ratio
//!
//! ```text
//! xi = sum |F_i - k (x_i - x0_i)|  /  sum (|F_i| + k |x_i - x0_i|) at the start
//! ```
//!
//! is below the tolerance: the unbalanced force relative to the forces that acted when the
//! relaxation began (so a load that vanishes is relaxed as well as one that appears; 0 when
//! nothing acted at all). Pure numbers, no I/O.

/// Parameters of the relaxation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpringParameters {
    /// Spring stiffness k (N/m).
    pub stiffness: f64,
    /// dt k / gamma of one Euler step (-), in (0, 2).
    pub step_fraction: f64,
    /// Converged when xi falls below this (-).
    pub tolerance: f64,
    /// At most this many Euler steps per relaxation.
    pub max_iterations: u64,
}

/// What one relaxation did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relaxation {
    /// Euler steps taken.
    pub iterations: u64,
    /// xi at the end.
    pub unbalanced_force_ratio: f64,
    /// xi < tolerance.
    pub converged: bool,
}

/// Particles on springs: rest positions, displacements, current positions and the external
/// forces, all `[x0, y0, z0, x1, ...]` (m, N).
#[derive(Clone, Debug)]
pub struct Springs {
    params: SpringParameters,
    rest: Vec<f64>,
    displacements: Vec<f64>,
    positions: Vec<f64>,
    forces: Vec<f64>,
}

impl Springs {
    /// Particles at rest at `rest` (3 values per particle), no force.
    pub fn new(rest: Vec<f64>, params: SpringParameters) -> Self {
        Self {
            params,
            displacements: vec![0.0; rest.len()],
            positions: rest.clone(),
            forces: vec![0.0; rest.len()],
            rest,
        }
    }

    /// Sets (does not accumulate) the external forces; `forces` has 3 values per particle.
    pub fn set_forces(&mut self, forces: &[f64]) {
        self.forces.copy_from_slice(forces);
    }

    /// The current positions, 3 values per particle.
    pub fn positions(&self) -> &[f64] {
        &self.positions
    }

    /// Relaxes under the current forces.
    pub fn relax(&mut self) -> Relaxation {
        let SpringParameters {
            stiffness: k,
            step_fraction: alpha,
            tolerance,
            max_iterations,
        } = self.params;
        let (_, acting) = self.balance();
        let ratio = |unbalanced: f64| {
            if acting > 0.0 {
                unbalanced / acting
            } else {
                0.0
            }
        };
        let mut iterations = 0;
        loop {
            let xi = ratio(self.balance().0);
            if xi < tolerance || iterations == max_iterations {
                for ((x, &x0), &u) in self
                    .positions
                    .iter_mut()
                    .zip(&self.rest)
                    .zip(&self.displacements)
                {
                    *x = x0 + u;
                }
                return Relaxation {
                    iterations,
                    unbalanced_force_ratio: xi,
                    converged: xi < tolerance,
                };
            }
            for (u, &f) in self.displacements.iter_mut().zip(&self.forces) {
                // du = dt / gamma (F - k u) with dt = alpha gamma / k.
                *u += alpha * (f / k - *u);
            }
            iterations += 1;
        }
    }

    /// (sum of |F - k u|, sum of |F| + |k u|) over the particles (N).
    fn balance(&self) -> (f64, f64) {
        let k = self.params.stiffness;
        let (mut unbalanced, mut acting) = (0.0, 0.0);
        for (u, f) in self
            .displacements
            .chunks_exact(3)
            .zip(self.forces.chunks_exact(3))
        {
            let spring = [0, 1, 2].map(|c| k * u[c]);
            unbalanced += norm([0, 1, 2].map(|c| f[c] - spring[c]));
            acting += norm([f[0], f[1], f[2]]) + norm(spring);
        }
        (unbalanced, acting)
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> SpringParameters {
        SpringParameters {
            stiffness: 1e3,
            step_fraction: 0.5,
            tolerance: 1e-10,
            max_iterations: 1_000,
        }
    }

    #[test]
    fn relaxes_to_rest_plus_force_over_stiffness() {
        let rest = vec![1e-3, 2e-3, 3e-3, -1e-3, 0.0, 5e-4];
        let mut s = Springs::new(rest.clone(), params());
        let forces = [2e-4, -1e-4, 0.0, 0.0, 3e-4, -5e-5];
        s.set_forces(&forces);
        let r = s.relax();
        assert!(r.converged && r.iterations > 0, "{r:?}");
        for ((x, x0), f) in s.positions().iter().zip(&rest).zip(&forces) {
            // Every component approaches x0 + F/k by the same factor per step, so each is
            // within the tolerance of its own displacement (plus rounding).
            let expected = x0 + f / 1e3;
            let bound = 1e-10 * f.abs() / 1e3 + 1e-18;
            assert!((x - expected).abs() <= bound, "{x} vs {expected}");
        }
    }

    #[test]
    fn halving_the_distance_each_step_takes_the_expected_iterations() {
        // alpha = 1/2: the distance to equilibrium halves per step, so xi = 2^-n after n
        // steps and 1e-10 needs n = 34 (2^-33 = 1.2e-10).
        let mut s = Springs::new(vec![0.0; 3], params());
        s.set_forces(&[1e-4, 0.0, 0.0]);
        assert_eq!(s.relax().iterations, 34);
        // In equilibrium already: nothing to do.
        assert_eq!(s.relax().iterations, 0);
        // Load removed: it springs back to rest, as fast.
        s.set_forces(&[0.0; 3]);
        let back = s.relax();
        assert_eq!((back.iterations, back.converged), (34, true));
        assert!(s.positions()[0].abs() <= 1e-7 * 1e-10);
    }

    #[test]
    fn a_tiny_load_far_from_the_origin_relaxes_both_ways() {
        // u = 1e-12 m at x0 = 3 mm is a few hundred ulps of x0: iterating on x would stall
        // once an update drops below the last bit (found by the coupled run's last step).
        let mut s = Springs::new(vec![3e-3, 3e-3, 3e-3], params());
        s.set_forces(&[1e-9, 0.0, 0.0]);
        assert_eq!(s.relax().iterations, 34);
        s.set_forces(&[0.0; 3]);
        let back = s.relax();
        assert_eq!((back.iterations, back.converged), (34, true));
        assert_eq!(s.positions(), &[3e-3, 3e-3, 3e-3]);
    }

    #[test]
    fn no_force_at_rest_is_converged_and_a_capped_run_says_it_did_not_converge() {
        let mut s = Springs::new(vec![0.0; 6], params());
        assert_eq!(
            s.relax(),
            Relaxation {
                iterations: 0,
                unbalanced_force_ratio: 0.0,
                converged: true
            }
        );
        let mut capped = Springs::new(
            vec![0.0; 3],
            SpringParameters {
                max_iterations: 3,
                ..params()
            },
        );
        capped.set_forces(&[1.0, 1.0, 1.0]);
        let r = capped.relax();
        assert_eq!((r.iterations, r.converged), (3, false));
        assert!((r.unbalanced_force_ratio - 0.125).abs() < 1e-12, "{r:?}");
    }
}
