//! The two DEM stages of thesis 4.1: growth with fixed walls, then servo-controlled walls.

use crate::engine::{Simulation, Walls};
use crate::error::GenerationError;
use run_config::{DemConfig, PackingConfig};

/// What the compaction did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CompactionOutcome {
    /// Steps of stage 1 (growth, friction `compaction_friction_deg`, walls fixed).
    pub growth_steps: u64,
    /// Growth events (radius multiplications) in stage 1.
    pub growth_events: u64,
    /// Product of all radius multipliers (-).
    pub total_growth: f64,
    /// Steps of stage 2 (friction `final_friction_deg`, servo-controlled walls).
    pub final_steps: u64,
    /// xi at the end (-).
    pub unbalanced_force_ratio: f64,
    /// Normal stress on each of the six walls at the end (Pa), order x-, x+, y-, y+, z-, z+.
    pub wall_stresses: Vec<f64>,
    /// Time step at the end (s).
    pub time_step: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Corners and wall stresses of the closed box `sim` is compacted in.
type BoxState = (([f64; 3], [f64; 3]), Vec<f64>);

fn box_state(sim: &Simulation) -> Result<BoxState, GenerationError> {
    let open = || GenerationError::OpenBox {
        walls: sim.walls.list.len(),
    };
    let bounds = sim.walls.bounds().ok_or_else(open)?;
    let stresses = sim.walls.stresses().ok_or_else(open)?;
    Ok((bounds, stresses))
}

/// Runs both stages on `sim` (six walls, no bonds). The radii, masses and time step of `sim`
/// are updated at every growth event.
pub fn compact(
    sim: &mut Simulation,
    cfg: &PackingConfig,
    dem: &DemConfig,
) -> Result<CompactionOutcome, GenerationError> {
    let target = cfg.confining_pressure;
    let mut out = CompactionOutcome {
        total_growth: 1.0,
        ..CompactionOutcome::default()
    };
    let budget = cfg.max_steps;
    // Stage 1: grow while the mean wall stress is below the target, by a multiplier that
    // shrinks in proportion to the remaining stress gap; stop once the stress is reached and
    // the packing is in equilibrium.
    sim.material.friction_tan = cfg.compaction_friction_deg.to_radians().tan();
    loop {
        if sim.steps >= budget {
            return Err(not_converged("growth", sim, target));
        }
        let check = sim.steps.is_multiple_of(cfg.growth_interval);
        let stats = sim.step(check);
        if let Some(stats) = stats {
            let sigma = mean(&box_state(sim)?.1);
            out.unbalanced_force_ratio = stats.unbalanced_force_ratio;
            if sigma >= target * (1.0 - cfg.stress_tolerance)
                && stats.unbalanced_force_ratio < cfg.unbalanced_force_tolerance
            {
                break;
            }
            if sigma < target {
                let m = 1.0 + (cfg.growth_factor - 1.0) * (target - sigma) / target;
                sim.scale_radii(m);
                out.growth_events += 1;
                out.total_growth *= m;
            }
        }
    }
    out.growth_steps = sim.steps;
    // Stage 2: rough particles, each wall servo-controlled towards the target stress.
    sim.material.friction_tan = cfg.final_friction_deg.to_radians().tan();
    let r_mean = mean(&sim.particles.radius);
    let max_move = cfg.servo_max_step * r_mean;
    loop {
        if sim.steps >= budget {
            return Err(not_converged("final servo", sim, target));
        }
        let check = sim.steps.is_multiple_of(dem.check_interval);
        let stats = sim.step(check);
        let (bounds, stresses) = box_state(sim)?;
        if let Some(stats) = stats {
            out.unbalanced_force_ratio = stats.unbalanced_force_ratio;
            let in_band = stresses
                .iter()
                .all(|s| (s - target).abs() <= cfg.stress_tolerance * target);
            if in_band && stats.unbalanced_force_ratio < cfg.unbalanced_force_tolerance {
                out.wall_stresses = stresses;
                break;
            }
        }
        for (w, sigma) in sim.walls.list.iter_mut().zip(&stresses) {
            let area = Walls::face_area(w, bounds);
            // Outward when over-stressed; a wall touching nothing moves inward at full speed.
            let outward = if w.stiffness > 0.0 {
                (cfg.servo_gain * (sigma - target) * area / w.stiffness).clamp(-max_move, max_move)
            } else {
                -max_move
            };
            w.position += if w.upper { outward } else { -outward };
        }
    }
    out.final_steps = sim.steps - out.growth_steps;
    out.time_step = sim.dt;
    Ok(out)
}

fn not_converged(stage: &'static str, sim: &Simulation, target: f64) -> GenerationError {
    match box_state(sim) {
        Ok((_, stresses)) => GenerationError::NotConverged {
            stage,
            steps: sim.steps,
            mean_stress: mean(&stresses),
            target,
        },
        Err(open) => open,
    }
}
