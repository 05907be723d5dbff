//! The two DEM stages of thesis 4.1: radius growth with the walls fixed, held at the confining
//! pressure by a radius servo, then rough particles with servo-controlled walls.
//!
//! Growth is quasi-static once the packing carries load: the radius strain rate is bounded by
//! an inertial number I = eps_dot d sqrt(rho / p) at the confining pressure p (GDR MiDi 2004:
//! I << 1e-3 is the quasi-static regime), and it is proportional to the stress gap, so the same
//! law shrinks the radii when the walls are over-stressed (the servo of Yade's
//! TriaxialStressController with internal compaction). While the cloud is still a gas the
//! thesis' growth factor applies: nothing carries a force, so nothing can be out of
//! equilibrium.

use crate::engine::{Simulation, StepStats, Walls};
use crate::error::GenerationError;
use run_config::{DemConfig, PackingConfig};
use serde::Serialize;

/// Contacts of the packing at the end of a stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ContactCensus {
    /// 2 x particle pairs with centre distance <= R1 + R2, over N (walls not counted) (-).
    pub coordination_number: f64,
    /// Particle pairs with centre distance <= R1 + R2 (the bonds at detection factor 1).
    pub contacts: usize,
    /// Particles without any particle contact (they may touch a wall).
    pub rattlers: usize,
    /// `rattlers` / N (-).
    pub rattler_share: f64,
}

impl ContactCensus {
    /// Counts the touching pairs of `sim` (refreshes its neighbour list, which does not change
    /// any force: pairs that do not touch carry none).
    pub fn of(sim: &mut Simulation) -> Self {
        sim.refresh_pairs();
        let n = sim.particles.len();
        let touching = sim.touching_pairs(1.0);
        let mut per_particle = vec![0usize; n];
        for &(i, j, _) in &touching {
            per_particle[i as usize] += 1;
            per_particle[j as usize] += 1;
        }
        let rattlers = per_particle.iter().filter(|&&c| c == 0).count();
        Self {
            coordination_number: 2.0 * touching.len() as f64 / n.max(1) as f64,
            contacts: touching.len(),
            rattlers,
            rattler_share: rattlers as f64 / n.max(1) as f64,
        }
    }
}

/// Running mean and maximum of a sampled quantity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Sampled {
    /// Samples taken.
    pub samples: u64,
    /// Their mean.
    pub mean: f64,
    /// Their maximum.
    pub max: f64,
}

impl Sampled {
    fn add(&mut self, x: f64) {
        self.samples += 1;
        self.mean += (x - self.mean) / self.samples as f64;
        self.max = self.max.max(x);
    }
}

/// What stage 1 (growth at fixed walls) did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GrowthStage {
    /// DEM steps of the stage.
    pub steps: u64,
    /// Radius changes (growth or shrinkage events).
    pub events: u64,
    /// Events that shrank the radii (the servo above the target stress).
    pub shrink_events: u64,
    /// Product of all radius multipliers (-).
    pub total_growth: f64,
    /// Step at which growth became quasi-static (the interactions carrying force first reached
    /// `quasi_static_from_contacts` per particle).
    pub quasi_static_from_step: u64,
    /// Product of the radius multipliers of the quasi-static part (-).
    pub quasi_static_growth: f64,
    /// Inertial number of the imposed radius strain rate at the confining pressure,
    /// I = |d ln R / dt| 2 R_mean sqrt(rho / p), over the events of the quasi-static part (-).
    pub inertial_number: Sampled,
    /// Unbalanced force ratio xi at the events of the quasi-static part where the mean wall
    /// stress was at least half the confining pressure (-).
    pub unbalanced_force_ratio_loaded: Sampled,
    /// Mean wall stress at the end (Pa).
    pub mean_stress: f64,
    /// xi at the end (-).
    pub unbalanced_force_ratio: f64,
    /// Step at which the soft part (contacts at `growth_stiffness_scale` x E) ended in
    /// equilibrium at the target stress and the stiffening began; 0 when
    /// `growth_stiffness_scale` = 1.
    pub soft_steps: u64,
    /// Contacts at the end of the soft part (at the soft overlaps); none when
    /// `growth_stiffness_scale` = 1.
    pub soft_census: Option<ContactCensus>,
    /// Step from which the contacts had their real stiffness; 0 when
    /// `growth_stiffness_scale` = 1.
    pub stiff_from_step: u64,
    /// ln of the product of the radius multipliers of the stiffening (-): the servo taking back
    /// the soft overlap excess, about -2 p (1 / `growth_stiffness_scale` - 1) / E.
    pub stiffening_strain: f64,
    /// Contacts at the end of the stage.
    pub census: ContactCensus,
}

/// What stage 2 (final friction, servo walls) did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FinalStage {
    /// DEM steps of the stage.
    pub steps: u64,
    /// Largest displacement of a wall during the stage, over the box size on its axis (-).
    pub max_wall_strain: f64,
    /// Normal stress on each of the six walls at the end (Pa), order x-, x+, y-, y+, z-, z+.
    pub wall_stresses: Vec<f64>,
    /// xi at the end (-).
    pub unbalanced_force_ratio: f64,
    /// Contacts at the end of the stage.
    pub census: ContactCensus,
}

/// What the compaction did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CompactionOutcome {
    /// Steps of stage 1 (growth, friction `compaction_friction_deg`, walls fixed).
    pub growth_steps: u64,
    /// Steps of stage 2 (friction `final_friction_deg`, servo-controlled walls).
    pub final_steps: u64,
    /// Stage 1 in detail.
    pub growth: GrowthStage,
    /// Stage 2 in detail.
    pub final_stage: FinalStage,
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

/// Radius strain per step that gives inertial number `inertial` at pressure `p` (Pa):
/// I = (strain per step / dt) d sqrt(rho / p), d = 2 R_mean.
fn strain_per_step(sim: &Simulation, inertial: f64, p: f64) -> f64 {
    let d = 2.0 * mean(&sim.particles.radius);
    inertial * sim.dt / (d * (sim.inertia.density / p).sqrt())
}

/// Inertial number of a radius multiplier `m` applied once per `interval` steps.
fn inertial_number(sim: &Simulation, m: f64, interval: u64, p: f64) -> f64 {
    let d = 2.0 * mean(&sim.particles.radius);
    m.ln().abs() / (interval as f64 * sim.dt) * d * (sim.inertia.density / p).sqrt()
}

/// Runs both stages on `sim` (six walls, no bonds). The radii, masses and time step of `sim`
/// are updated at every growth event.
pub fn compact(
    sim: &mut Simulation,
    cfg: &PackingConfig,
    dem: &DemConfig,
) -> Result<CompactionOutcome, GenerationError> {
    let growth = grow(sim, cfg)?;
    let growth_steps = sim.steps;
    let final_stage = settle(sim, cfg, dem)?;
    Ok(CompactionOutcome {
        growth_steps,
        final_steps: sim.steps - growth_steps,
        unbalanced_force_ratio: final_stage.unbalanced_force_ratio,
        wall_stresses: final_stage.wall_stresses.clone(),
        growth,
        final_stage,
        time_step: sim.dt,
    })
}

/// Affine stiffness of the isotropic stress against radius growth, d sigma / d ln R at fixed
/// centres (Pa): growing every radius by d ln R raises each pair overlap by (R_i + R_j) d ln R
/// and each wall overlap by R d ln R, so sigma = sum f l / (3 V) grows by
/// (sum_pairs k_n (R_i + R_j) d + sum_walls k_w R^2) / (3 V) per unit d ln R. Rearrangements
/// only lower the real response, so a servo step computed with it never overshoots.
fn growth_stiffness(sim: &Simulation, volume: f64) -> f64 {
    let p = &sim.particles;
    let mut k = 0.0;
    for pair in &sim.pairs {
        let (i, j) = (pair.i as usize, pair.j as usize);
        let reach = p.radius[i] + p.radius[j];
        let d2 = (p.pos[j] - p.pos[i]).norm_squared();
        if d2 < reach * reach {
            k += pair.kn * reach * d2.sqrt();
        }
    }
    let r_mean = mean(&p.radius);
    let walls: f64 = sim.walls.list.iter().map(|w| w.stiffness).sum();
    (k + walls * r_mean * r_mean) / (3.0 * volume)
}

/// Sets the Young modulus of the contacts and walls, and with it every k_n and the time step.
fn set_young_modulus(sim: &mut Simulation, young: f64) {
    sim.material.young_modulus = young;
    sim.scale_radii(1.0);
}

/// Stage 1: friction `compaction_friction_deg`, walls fixed. Every `growth_interval` steps all
/// radii are multiplied by exp(s), s = `radius_servo_gain` (p - sigma) / K clamped to +-s_max
/// (sigma the mean wall stress, p the target, K = [`growth_stiffness`]): the servo grows the
/// radii below the target stress and shrinks them above it. s_max is ln(`growth_factor`) while
/// the cloud is a gas, and the strain of `quasi_static_inertial_number` over the interval once
/// the interactions carrying force reach `quasi_static_from_contacts` per particle. The contacts
/// have `growth_stiffness_scale` x E until sigma is within `stress_tolerance` of p and xi is
/// below `unbalanced_force_tolerance` (`equilibrium_checks` times in a row); then E grows back
/// by at most `stiffening_rate` per event while the servo holds p (the stress rise of the
/// stiffening, sigma x the factor at fixed geometry, is taken back in the same event), and the
/// stage ends when the same end condition holds at the real stiffness.
fn grow(sim: &mut Simulation, cfg: &PackingConfig) -> Result<GrowthStage, GenerationError> {
    let target = cfg.confining_pressure;
    let interval = cfg.growth_interval;
    let mut out = GrowthStage {
        total_growth: 1.0,
        quasi_static_growth: 1.0,
        ..GrowthStage::default()
    };
    let mut quasi_static = false;
    // Consecutive checks at which the stage's end condition held.
    let mut in_equilibrium = 0u64;
    let n = sim.particles.len() as f64;
    sim.material.friction_tan = cfg.compaction_friction_deg.to_radians().tan();
    // Grown soft, then stiffened back to the real E under the servo.
    let young = sim.material.young_modulus;
    let mut phase = if cfg.growth_stiffness_scale < 1.0 {
        set_young_modulus(sim, young * cfg.growth_stiffness_scale);
        Stiffness::Soft
    } else {
        Stiffness::Real
    };
    let mut stiffening_growth = 1.0;
    loop {
        if sim.steps >= cfg.max_steps {
            return Err(not_converged("growth", sim, target));
        }
        let check = sim.steps.is_multiple_of(interval);
        let Some(stats) = sim.step(check) else {
            continue;
        };
        let ((lo, hi), stresses) = box_state(sim)?;
        let sigma = mean(&stresses);
        out.unbalanced_force_ratio = stats.unbalanced_force_ratio;
        out.mean_stress = sigma;
        // Quasi-static from the moment a contact network forms or, when most particles stay
        // loose (fines of a bidisperse packing rattling in a coarse skeleton), the walls first
        // feel the confining pressure.
        if !quasi_static
            && (stats.loaded_interactions as f64 >= cfg.quasi_static_from_contacts * n
                || sigma >= target)
        {
            quasi_static = true;
            out.quasi_static_from_step = sim.steps;
        }
        if quasi_static {
            let settled = (sigma - target).abs() <= cfg.stress_tolerance * target
                && stats.unbalanced_force_ratio < cfg.unbalanced_force_tolerance;
            in_equilibrium = if settled && phase != Stiffness::Stiffening {
                in_equilibrium + 1
            } else {
                0
            };
            if in_equilibrium >= cfg.equilibrium_checks {
                if phase == Stiffness::Real {
                    break;
                }
                phase = Stiffness::Stiffening;
                out.soft_steps = sim.steps;
                out.soft_census = Some(ContactCensus::of(sim));
                in_equilibrium = 0;
            }
            if sigma >= 0.5 * target {
                out.unbalanced_force_ratio_loaded
                    .add(stats.unbalanced_force_ratio);
            }
        }
        // Stiffening: at fixed geometry every force, and sigma, grows with E.
        let mut sigma = sigma;
        if phase == Stiffness::Stiffening {
            let e = sim.material.young_modulus;
            let factor = young / e;
            if factor <= cfg.stiffening_rate {
                set_young_modulus(sim, young);
                phase = Stiffness::Real;
                out.stiff_from_step = sim.steps;
                sigma *= factor;
            } else {
                set_young_modulus(sim, e * cfg.stiffening_rate);
                sigma *= cfg.stiffening_rate;
            }
        }
        let cap = if quasi_static {
            strain_per_step(sim, cfg.quasi_static_inertial_number, target) * interval as f64
        } else {
            cfg.growth_factor.ln()
        };
        let volume: f64 = (0..3).map(|k| hi[k] - lo[k]).product();
        let stiffness = growth_stiffness(sim, volume);
        let gap = target - sigma;
        let s = if stiffness > 0.0 {
            (cfg.radius_servo_gain * gap / stiffness).clamp(-cap, cap)
        } else {
            cap.copysign(gap)
        };
        if s != 0.0 {
            let m = s.exp();
            if quasi_static {
                out.inertial_number
                    .add(inertial_number(sim, m, interval, target));
                out.quasi_static_growth *= m;
            }
            sim.scale_radii(m);
            if phase == Stiffness::Stiffening || out.stiff_from_step == sim.steps {
                stiffening_growth *= m;
            }
            out.events += 1;
            out.shrink_events += u64::from(m < 1.0);
            out.total_growth *= m;
        }
    }
    out.steps = sim.steps;
    out.stiffening_strain = stiffening_growth.ln();
    out.census = ContactCensus::of(sim);
    Ok(out)
}

/// Stiffness of the contacts in stage 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stiffness {
    /// `growth_stiffness_scale` x E, until the first equilibrium at the target stress.
    Soft,
    /// E growing back by `stiffening_rate` per event under the servo.
    Stiffening,
    /// The real E.
    Real,
}

/// Stage 2: friction `final_friction_deg`; every wall moves outward by `servo_gain` (sigma_w -
/// p) A_w / sum k per step, at most `servo_max_step` mean radii (inward at that speed if it
/// touches nothing). Ends when every wall stress is within `stress_tolerance` of p and xi is
/// below `unbalanced_force_tolerance`.
pub(super) fn settle(
    sim: &mut Simulation,
    cfg: &PackingConfig,
    dem: &DemConfig,
) -> Result<FinalStage, GenerationError> {
    let target = cfg.confining_pressure;
    sim.material.friction_tan = cfg.final_friction_deg.to_radians().tan();
    let r_mean = mean(&sim.particles.radius);
    let max_move = cfg.servo_max_step * r_mean;
    let start: Vec<f64> = sim.walls.list.iter().map(|w| w.position).collect();
    let first = sim.steps;
    let mut out = FinalStage::default();
    let mut in_equilibrium = 0u64;
    loop {
        if sim.steps >= cfg.max_steps {
            return Err(not_converged("final servo", sim, target));
        }
        let check = sim.steps.is_multiple_of(dem.check_interval);
        let stats: Option<StepStats> = sim.step(check);
        let (bounds, stresses) = box_state(sim)?;
        if let Some(stats) = stats {
            out.unbalanced_force_ratio = stats.unbalanced_force_ratio;
            let in_band = stresses
                .iter()
                .all(|s| (s - target).abs() <= cfg.stress_tolerance * target);
            let settled = in_band && stats.unbalanced_force_ratio < cfg.unbalanced_force_tolerance;
            in_equilibrium = if settled { in_equilibrium + 1 } else { 0 };
            if in_equilibrium >= cfg.equilibrium_checks {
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
    let (lo, hi) = box_state(sim)?.0;
    out.max_wall_strain = sim
        .walls
        .list
        .iter()
        .zip(&start)
        .map(|(w, &x0)| (w.position - x0).abs() / (hi[w.axis] - lo[w.axis]))
        .fold(0.0, f64::max);
    out.steps = sim.steps - first;
    out.census = ContactCensus::of(sim);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{Inertia, Material, Particles};
    use nalgebra::Vector3;

    const E: f64 = 30e9;

    /// A simple cubic lattice of n^3 spheres of radius r (1 + strain) on sites 2 r apart, in
    /// the box [0, 2 n r]^3 with its six walls: every pair overlaps by 2 r strain and every
    /// wall contact by r strain.
    fn lattice(n: usize, r: f64, strain: f64) -> Simulation {
        let mut centres = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let site = |a: usize| r * (2 * a + 1) as f64;
                    centres.push(Vector3::new(site(i), site(j), site(k)));
                }
            }
        }
        let radii = vec![r * (1.0 + strain); centres.len()];
        let side = 2.0 * n as f64 * r;
        Simulation::new(
            Particles::new(centres, radii),
            Walls::box_faces([0.0; 3], [side; 3], true),
            Material {
                young_modulus: E,
                stiffness_ratio: 0.2,
                friction_tan: 9f64.to_radians().tan(),
            },
            Inertia {
                density: 2500.0,
                time_step_safety: 0.5,
                density_scaling: false,
            },
            0.2,
            0.2 * r,
        )
    }

    fn mean_wall_stress(sim: &mut Simulation) -> f64 {
        sim.step(true);
        mean(&sim.walls.stresses().unwrap())
    }

    fn box_volume(sim: &Simulation) -> f64 {
        let (lo, hi) = sim.walls.bounds().unwrap();
        (0..3).map(|k| hi[k] - lo[k]).product()
    }

    /// On the lattice every pair force k_n 2 r strain = 2 E r^2 strain (1 + strain) equals every
    /// wall force, so the mean wall stress is E strain (1 + strain) / 2 and d sigma / d ln R =
    /// E / 2 to first order: the affine stiffness must give it, and must agree with the stress
    /// change of a real growth.
    #[test]
    fn growth_stiffness_is_the_stress_response_of_a_lattice() {
        let (n, r) = (4, 0.2e-3);
        let (s1, s2) = (1e-5, 2e-5);
        let mut a = lattice(n, r, s1);
        let mut b = lattice(n, r, s2);
        let (sigma1, sigma2) = (mean_wall_stress(&mut a), mean_wall_stress(&mut b));
        assert!(
            (sigma1 / (0.5 * E * s1 * (1.0 + s1)) - 1.0).abs() < 1e-9,
            "{sigma1}"
        );
        let measured = (sigma2 - sigma1) / ((1.0 + s2) / (1.0 + s1)).ln();
        let k = growth_stiffness(&a, box_volume(&a));
        assert!(
            (k / (0.5 * E) - 1.0).abs() < 1e-4,
            "K = {k:e}, E/2 = {:e}",
            0.5 * E
        );
        assert!((measured / k - 1.0).abs() < 1e-3, "{measured:e} vs {k:e}");
    }

    /// An over-stressed packing: the radius servo must shrink the radii until the walls feel the
    /// confining pressure, and report it.
    #[test]
    fn servo_shrinks_an_over_stressed_packing_to_the_target() {
        // At the real stiffness throughout (a soft start would unload the lattice).
        let cfg = PackingConfig {
            growth_stiffness_scale: 1.0,
            ..PackingConfig::default()
        };
        let p = cfg.confining_pressure;
        // sigma = E strain / 2 = 3 p.
        let mut sim = lattice(4, 0.2e-3, 6.0 * p / E);
        assert!(mean_wall_stress(&mut sim) > 2.9 * p);
        let out = grow(&mut sim, &cfg).unwrap();
        assert!(out.total_growth < 1.0, "{out:?}");
        assert!(
            out.shrink_events > 0 && out.shrink_events == out.events,
            "{out:?}"
        );
        assert!(
            (out.mean_stress - p).abs() <= cfg.stress_tolerance * p,
            "{out:?}"
        );
        // The lattice keeps its sites: the strain left is the target's, 2 p / E.
        let strain = sim.particles.radius[0] / 0.2e-3 - 1.0;
        assert!((strain / (2.0 * p / E) - 1.0).abs() < 0.02, "{strain:e}");
        // Every servo event stayed within the quasi-static inertial number.
        assert!(out.inertial_number.max <= cfg.quasi_static_inertial_number * (1.0 + 1e-9));
        assert_eq!(out.census.rattlers, 0);
        assert_eq!(out.census.contacts, 3 * 16 * 3);
    }

    /// Grown soft (0.01 x E), stage 1 must still end at the real stiffness: E restored, the
    /// stress within its band and xi below its tolerance there, and the lattice strain the real
    /// one (2 p / E), not the soft one (100 x larger). On a lattice every contact carries the
    /// same force, so the affine servo is exact and no contact opens.
    #[test]
    fn soft_growth_ends_in_equilibrium_at_the_real_stiffness() {
        let cfg = PackingConfig {
            growth_stiffness_scale: 0.01,
            ..PackingConfig::default()
        };
        let p = cfg.confining_pressure;
        let r = 0.2e-3;
        let mut sim = lattice(4, r, 0.5 * p / E);
        let dt_real = sim.dt;
        let out = grow(&mut sim, &cfg).unwrap();
        assert_eq!(sim.material.young_modulus, E);
        assert!(
            (sim.dt / dt_real - 1.0).abs() < 1e-3,
            "{} vs {dt_real}",
            sim.dt
        );
        assert!(
            out.soft_steps > 0
                && out.stiff_from_step > out.soft_steps
                && out.steps > out.stiff_from_step,
            "{out:?}"
        );
        // The stiffening took back the soft overlap excess, 2 p (1 / 0.01 - 1) / E of radius
        // strain, while holding the target.
        let excess = -2.0 * p * (1.0 / cfg.growth_stiffness_scale - 1.0) / E;
        assert!(
            (out.stiffening_strain / excess - 1.0).abs() < 0.05,
            "{} vs {excess}",
            out.stiffening_strain
        );
        // The end condition, checked again here at the real stiffness.
        let sigma = mean_wall_stress(&mut sim);
        assert!((sigma - p).abs() <= cfg.stress_tolerance * p, "{sigma}");
        assert!((out.mean_stress - p).abs() <= cfg.stress_tolerance * p);
        assert!(out.unbalanced_force_ratio < cfg.unbalanced_force_tolerance);
        let strain = sim.particles.radius[0] / r - 1.0;
        assert!((strain / (2.0 * p / E) - 1.0).abs() < 0.02, "{strain:e}");
        assert!(out.inertial_number.max <= cfg.quasi_static_inertial_number * (1.0 + 1e-9));
        assert_eq!(out.census.contacts, 3 * 16 * 3);
    }

    /// Spheres that never touch grow by the thesis' factor at every event.
    #[test]
    fn a_gas_grows_by_the_growth_factor() {
        let cfg = PackingConfig {
            max_steps: 95,
            ..PackingConfig::default()
        };
        let r = 0.1e-3;
        let mut sim = Simulation::new(
            Particles::new(
                vec![
                    Vector3::new(1e-3, 1e-3, 1e-3),
                    Vector3::new(3e-3, 3e-3, 3e-3),
                ],
                vec![r; 2],
            ),
            Walls::box_faces([0.0; 3], [4e-3; 3], true),
            Material::from_config(&DemConfig::default(), 0.1),
            Inertia::from_config(&DemConfig::default()),
            0.2,
            0.2 * r,
        );
        let err = grow(&mut sim, &cfg).unwrap_err();
        assert!(matches!(err, GenerationError::NotConverged { .. }), "{err}");
        // Checked steps 0, 10, ..., 90 before the budget of 95: ten events.
        let expected = r * (10.0 * cfg.growth_factor.ln()).exp();
        assert!((sim.particles.radius[0] / expected - 1.0).abs() < 1e-12);
    }

    #[test]
    fn census_counts_contacts_and_rattlers() {
        let r = 0.1e-3;
        let mut sim = Simulation::new(
            Particles::new(
                vec![
                    Vector3::new(1e-3, 1e-3, 1e-3),
                    Vector3::new(1e-3 + 1.999 * r, 1e-3, 1e-3),
                    Vector3::new(3e-3, 3e-3, 3e-3),
                ],
                vec![r; 3],
            ),
            Walls::box_faces([0.0; 3], [4e-3; 3], true),
            Material::from_config(&DemConfig::default(), 0.1),
            Inertia::from_config(&DemConfig::default()),
            0.2,
            0.2 * r,
        );
        let c = ContactCensus::of(&mut sim);
        assert_eq!((c.contacts, c.rattlers), (1, 1));
        assert!((c.coordination_number - 2.0 / 3.0).abs() < 1e-15);
        assert!((c.rattler_share - 1.0 / 3.0).abs() < 1e-15);
    }
}
