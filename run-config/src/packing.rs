//! `[packing]` section: how `dem-proc generate` builds an aggregate (thesis 4.1, Tab. 4.1).
//!
//! A loose cloud at `initial_porosity` is placed in a W x D x H box. Stage 1 (friction
//! `compaction_friction_deg`, walls fixed): every `growth_interval` steps a radius servo
//! multiplies all radii so as to close the gap between the mean wall stress and
//! `confining_pressure` (growing below it, shrinking above it), by at most `growth_factor` while
//! the cloud is a gas and at most the strain of `quasi_static_inertial_number` once a contact
//! network carries load. Stage 2: friction `final_friction_deg`, radii fixed, each wall
//! servo-controlled towards the confining pressure at a bounded speed. Each stage ends when the
//! stresses are within `stress_tolerance` and xi below `unbalanced_force_tolerance` at
//! `equilibrium_checks` consecutive checks. Contact stiffness, density and damping come from
//! `[dem]`; masses are not density-scaled unless `density_scaling` is set; stage 1 grows at
//! `growth_stiffness_scale` x E and ends at the real E.
//!
//! ```toml
//! [packing]
//! distribution = "mono"
//! particles = 100
//! width = 3e-3
//! depth = 3e-3
//! height = 4.5e-3
//! ```

use protocol::config::{require_positive, ConfigError};
use serde::{Deserialize, Serialize};

/// Particle size distribution of the loose cloud.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SizeDistribution {
    /// `particles` equal spheres; their initial radius follows from thesis Eq. 4.1-4.2.
    #[default]
    Mono,
    /// Coarse and fine spheres: `coarse_radius`, `size_ratio` d_c/d_f, `fine_volume_fraction` Q_f.
    Bidisperse,
    /// Cumulative volume distribution linear between `mean_radius` (1 - w) and
    /// `mean_radius` (1 + w), w = `radius_spread`.
    Polydisperse,
}

/// `[packing]` settings. SI units.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PackingConfig {
    /// `"mono"` (default), `"bidisperse"` or `"polydisperse"`.
    pub distribution: SizeDistribution,
    /// Box width W along x (m). Default 3e-3 m.
    pub width: f64,
    /// Box depth D along y (m). Default 3e-3 m.
    pub depth: f64,
    /// Box height H along z (m). Default 4.5e-3 m.
    pub height: f64,
    /// Mono: number of particles. Default 100.
    pub particles: u64,
    /// Bidisperse: radius of the coarse spheres in the loose cloud (m); the counts follow from
    /// the solid volume WDH (1 - initial_porosity). Default 0.43e-3 m.
    pub coarse_radius: f64,
    /// Bidisperse: diameter ratio d_c / d_f (-), >= 1. Default 5.
    pub size_ratio: f64,
    /// Bidisperse: volume fraction of the fine spheres Q_f (-), in (0, 1). Default 0.2.
    pub fine_volume_fraction: f64,
    /// Polydisperse: centre r_mean of the initial volume distribution (m). Default 0.36e-3 m.
    pub mean_radius: f64,
    /// Polydisperse: half width w of the volume distribution as a fraction of r_mean (-),
    /// in [0, 1). Default 0.3.
    pub radius_spread: f64,
    /// Porosity of the loose cloud (-), thesis Eq. 4.1. Default 0.7.
    pub initial_porosity: f64,
    /// Largest radius multiplier of one growth event while the cloud is a gas (-), > 1.
    /// Default 1.001 (thesis 4.1's enlargement factor).
    pub growth_factor: f64,
    /// DEM steps between two growth events. Default 10.
    pub growth_interval: u64,
    /// Inertial number I = eps_dot d sqrt(rho / p) of the radius growth at the confining
    /// pressure p once the packing carries load (-): the growth strain per event is at most
    /// I dt growth_interval / (d sqrt(rho / p)), d the mean diameter. Default 1e-3.
    pub quasi_static_inertial_number: f64,
    /// Interactions carrying force (pairs and wall contacts) per particle from which growth is
    /// quasi-static (-); below it the cloud is a gas and grows by up to `growth_factor` per
    /// event. Default 1 (a contact network forms; a jammed packing has 2-3).
    pub quasi_static_from_contacts: f64,
    /// Radius servo gain (-): a growth event corrects this fraction of the stress gap
    /// (p - sigma) / K, K the affine stiffness d sigma / d ln R of the current contacts.
    /// Default 0.5.
    pub radius_servo_gain: f64,
    /// Density scaling while generating (see `[dem] density_scaling`). Default false: the
    /// growth rate and the inertial number refer to the real masses.
    pub density_scaling: bool,
    /// Target mean wall stress (Pa). Default 275e3 Pa (Tab. 4.1).
    pub confining_pressure: f64,
    /// Friction angle while the radii grow (degrees). Default 0 deg, a deviation from thesis
    /// 4.1's 9 deg: grown quasi-statically at 9 deg the packings jam 6 % looser than Tab. 4.5
    /// (Mono 1000: r 0.1745 mm, 2092 bonds, 6.5 % rattlers against 0.178 mm and 2537 bonds),
    /// at 0 deg they match it (0.1777 mm, 2462 bonds, 2.5 %); Yade's growth by 1.001 per step
    /// is dynamic and packs denser than its friction says. Costs 4-5 x the growth steps
    /// (docs/packing.md).
    pub compaction_friction_deg: f64,
    /// Stiffness of the contacts and walls during stage 1, as a fraction of `[dem]
    /// young_modulus` (-), in (0, 1]. A frictionless packing grown quasi-statically creeps
    /// towards jamming near the target stress for a number of steps that grows with the
    /// stiffness number E / p (about as its square root: Mono 1600, 249 000 steps at the real
    /// E / p = 1.1e5, 20 000-25 000 at 0.01 x E); the overlaps it reaches are ~ p / E of a
    /// diameter (1e-3 at 0.01 x E). After the first equilibrium at the target, E grows back by
    /// `stiffening_rate` per growth event while the radius servo holds the target, and stage 1
    /// ends in equilibrium at the real stiffness, so the packing ends with the real overlaps.
    /// Default 1.0 (the real stiffness throughout): at 0.01 Mono 1000 and Mono 1600 keep their
    /// radii, bonds and rattlers within the seed scatter at 1/10 the steps, but Mono 100 gets
    /// 7-11 % rattlers against 3-5 % (docs/packing.md, 3 seeds each).
    pub growth_stiffness_scale: f64,
    /// Largest factor on the Young modulus per growth event while stage 1 stiffens from
    /// `growth_stiffness_scale` x E back to E (-), > 1. At fixed geometry the stress grows by
    /// the same factor and the radius servo takes it back in the same event. Default 1.02
    /// (0.01 to 1 in 233 events).
    pub stiffening_rate: f64,
    /// Friction angle of the final servo-controlled stage (degrees). Default 30 deg.
    pub final_friction_deg: f64,
    /// Wall servo gain (-): a wall moves by gain * (sigma_wall - target) * area / sum of its
    /// contact stiffnesses per step. Default 0.25.
    pub servo_gain: f64,
    /// Largest wall displacement per step as a fraction of the mean radius (-). Default 1e-5.
    pub servo_max_step: f64,
    /// Relative tolerance on the wall stresses at the end of each stage (-). Default 0.01.
    pub stress_tolerance: f64,
    /// Unbalanced force ratio xi that ends each stage (-). Default 0.01.
    pub unbalanced_force_tolerance: f64,
    /// Consecutive checks (every `growth_interval` steps in stage 1, `[dem] check_interval` in
    /// stage 2) at which the end condition of a stage must hold (-). A single check can catch
    /// a wall impact of a loose cloud that happens to be at the target stress while most
    /// particles carry no force (xi ~ 0). Default 10.
    pub equilibrium_checks: u64,
    /// Upper bound on DEM steps of the whole generation. Default 2000000.
    pub max_steps: u64,
    /// Random placement attempts per particle before the cloud is declared too dense.
    /// Default 100000.
    pub placement_attempts: u64,
    /// When the cloud does not fit at `initial_porosity` (walls exclude the centres from a
    /// layer r thick, so small boxes jam early), it is placed with all radii times 0.95, 0.95^2,
    /// ... down to this factor (-), and growth starts from there; the porosity used is reported.
    /// Default 0.5.
    pub placement_min_scale: f64,
    /// Copies of the generated box along each axis (-), >= 1. Default 1 (the box itself). With
    /// n > 1 the box described by the keys above is generated as a tile, copied n x n x n times
    /// with every other copy mirrored so that each seam is a plane of symmetry (a sphere that
    /// pressed on a wall of the tile presses on its mirror image with the same force), and the
    /// whole is relaxed by the servo-wall stage (stage 2, same criteria); `packing.json` reports
    /// the tiling under `tiling`. For boxes too big to grow directly (the growth steps rise
    /// about as N^1.9, docs/dem.md "Tiled boxes").
    #[serde(skip_serializing_if = "is_one")]
    pub tiles: u32,
}

/// True for the default `tiles` (left out of `packing.json`, which stays as before tiling).
fn is_one(tiles: &u32) -> bool {
    *tiles == 1
}

impl Default for PackingConfig {
    fn default() -> Self {
        Self {
            distribution: SizeDistribution::Mono,
            width: 3e-3,
            depth: 3e-3,
            height: 4.5e-3,
            particles: 100,
            coarse_radius: 0.43e-3,
            size_ratio: 5.0,
            fine_volume_fraction: 0.2,
            mean_radius: 0.36e-3,
            radius_spread: 0.3,
            initial_porosity: 0.7,
            growth_factor: 1.001,
            growth_interval: 10,
            quasi_static_inertial_number: 1e-3,
            quasi_static_from_contacts: 1.0,
            radius_servo_gain: 0.5,
            density_scaling: false,
            confining_pressure: 275e3,
            compaction_friction_deg: 0.0,
            growth_stiffness_scale: 1.0,
            stiffening_rate: 1.02,
            final_friction_deg: 30.0,
            servo_gain: 0.25,
            servo_max_step: 1e-5,
            stress_tolerance: 0.01,
            unbalanced_force_tolerance: 0.01,
            equilibrium_checks: 10,
            max_steps: 2_000_000,
            placement_attempts: 100_000,
            placement_min_scale: 0.5,
            tiles: 1,
        }
    }
}

fn require_fraction(key: &str, value: f64, lo_inclusive: bool) -> Result<(), ConfigError> {
    let ok = value.is_finite()
        && value < 1.0
        && if lo_inclusive {
            value >= 0.0
        } else {
            value > 0.0
        };
    if ok {
        Ok(())
    } else if lo_inclusive {
        Err(ConfigError::invalid(key, value, "must be in [0, 1)"))
    } else {
        Err(ConfigError::invalid(key, value, "must be in (0, 1)"))
    }
}

fn require_angle(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && (0.0..90.0).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            value,
            "must be in [0, 90) degrees",
        ))
    }
}

impl PackingConfig {
    /// Checks ranges, including that the loose cloud's spheres can fit the box at all.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive("packing.width", self.width)?;
        require_positive("packing.depth", self.depth)?;
        require_positive("packing.height", self.height)?;
        require_fraction("packing.initial_porosity", self.initial_porosity, false)?;
        if !(self.growth_factor.is_finite() && self.growth_factor > 1.0) {
            return Err(ConfigError::invalid(
                "packing.growth_factor",
                self.growth_factor,
                "must be > 1",
            ));
        }
        if self.growth_interval == 0 {
            return Err(ConfigError::invalid(
                "packing.growth_interval",
                self.growth_interval,
                "must be >= 1",
            ));
        }
        require_positive(
            "packing.quasi_static_inertial_number",
            self.quasi_static_inertial_number,
        )?;
        require_positive(
            "packing.quasi_static_from_contacts",
            self.quasi_static_from_contacts,
        )?;
        if !(self.radius_servo_gain.is_finite()
            && self.radius_servo_gain > 0.0
            && self.radius_servo_gain <= 1.0)
        {
            return Err(ConfigError::invalid(
                "packing.radius_servo_gain",
                self.radius_servo_gain,
                "must be in (0, 1]",
            ));
        }
        require_positive("packing.confining_pressure", self.confining_pressure)?;
        require_angle(
            "packing.compaction_friction_deg",
            self.compaction_friction_deg,
        )?;
        if !(self.growth_stiffness_scale.is_finite()
            && self.growth_stiffness_scale > 0.0
            && self.growth_stiffness_scale <= 1.0)
        {
            return Err(ConfigError::invalid(
                "packing.growth_stiffness_scale",
                self.growth_stiffness_scale,
                "must be in (0, 1]",
            ));
        }
        if !(self.stiffening_rate.is_finite() && self.stiffening_rate > 1.0) {
            return Err(ConfigError::invalid(
                "packing.stiffening_rate",
                self.stiffening_rate,
                "must be > 1",
            ));
        }
        require_angle("packing.final_friction_deg", self.final_friction_deg)?;
        if !(self.servo_gain.is_finite() && self.servo_gain > 0.0 && self.servo_gain <= 1.0) {
            return Err(ConfigError::invalid(
                "packing.servo_gain",
                self.servo_gain,
                "must be in (0, 1]",
            ));
        }
        require_positive("packing.servo_max_step", self.servo_max_step)?;
        require_positive("packing.stress_tolerance", self.stress_tolerance)?;
        require_positive(
            "packing.unbalanced_force_tolerance",
            self.unbalanced_force_tolerance,
        )?;
        if self.equilibrium_checks == 0 {
            return Err(ConfigError::invalid(
                "packing.equilibrium_checks",
                self.equilibrium_checks,
                "must be >= 1",
            ));
        }
        if self.max_steps == 0 {
            return Err(ConfigError::invalid(
                "packing.max_steps",
                self.max_steps,
                "must be >= 1",
            ));
        }
        if self.placement_attempts == 0 {
            return Err(ConfigError::invalid(
                "packing.placement_attempts",
                self.placement_attempts,
                "must be >= 1",
            ));
        }
        if !(self.placement_min_scale.is_finite()
            && self.placement_min_scale > 0.0
            && self.placement_min_scale <= 1.0)
        {
            return Err(ConfigError::invalid(
                "packing.placement_min_scale",
                self.placement_min_scale,
                "must be in (0, 1]",
            ));
        }
        if self.tiles == 0 {
            return Err(ConfigError::invalid(
                "packing.tiles",
                self.tiles,
                "must be >= 1 (copies of the box per axis)",
            ));
        }
        let smallest_side = self.width.min(self.depth).min(self.height);
        let largest_radius = match self.distribution {
            SizeDistribution::Mono => {
                if self.particles == 0 {
                    return Err(ConfigError::invalid(
                        "packing.particles",
                        self.particles,
                        "must be >= 1",
                    ));
                }
                self.mono_initial_radius()
            }
            SizeDistribution::Bidisperse => {
                require_positive("packing.coarse_radius", self.coarse_radius)?;
                if !(self.size_ratio.is_finite() && self.size_ratio >= 1.0) {
                    return Err(ConfigError::invalid(
                        "packing.size_ratio",
                        self.size_ratio,
                        "must be >= 1 (d_c / d_f)",
                    ));
                }
                require_fraction(
                    "packing.fine_volume_fraction",
                    self.fine_volume_fraction,
                    false,
                )?;
                self.coarse_radius
            }
            SizeDistribution::Polydisperse => {
                require_positive("packing.mean_radius", self.mean_radius)?;
                require_fraction("packing.radius_spread", self.radius_spread, true)?;
                self.mean_radius * (1.0 + self.radius_spread)
            }
        };
        if 2.0 * largest_radius >= smallest_side {
            return Err(ConfigError::invalid(
                "packing",
                format!("largest initial radius {largest_radius:e} m"),
                "spheres of the loose cloud do not fit the box (diameter >= smallest box side); \
                 use fewer particles, smaller radii or a bigger box",
            ));
        }
        Ok(())
    }

    /// True for `distribution = "mono"`. (The enum is not re-exported by `config/mod.rs`, so
    /// other crates ask through these three methods.)
    pub fn is_mono(&self) -> bool {
        self.distribution == SizeDistribution::Mono
    }

    /// True for `distribution = "bidisperse"`.
    pub fn is_bidisperse(&self) -> bool {
        self.distribution == SizeDistribution::Bidisperse
    }

    /// True for `distribution = "polydisperse"`.
    pub fn is_polydisperse(&self) -> bool {
        self.distribution == SizeDistribution::Polydisperse
    }

    /// The distribution's name as written in the config.
    pub fn distribution_name(&self) -> &'static str {
        match self.distribution {
            SizeDistribution::Mono => "mono",
            SizeDistribution::Bidisperse => "bidisperse",
            SizeDistribution::Polydisperse => "polydisperse",
        }
    }

    /// Box volume W D H (m^3).
    pub fn box_volume(&self) -> f64 {
        self.width * self.depth * self.height
    }

    /// Solid volume of the loose cloud, thesis Eq. 4.1 (m^3).
    pub fn initial_solid_volume(&self) -> f64 {
        self.box_volume() * (1.0 - self.initial_porosity)
    }

    /// Initial radius of a mono cloud, thesis Eq. 4.2 (m).
    pub fn mono_initial_radius(&self) -> f64 {
        let n = self.particles.max(1) as f64;
        (self.initial_solid_volume() / n / (4.0 / 3.0 * std::f64::consts::PI)).cbrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        PackingConfig::default().validate().unwrap();
        for (cfg, key) in [
            (
                PackingConfig {
                    width: 0.0,
                    ..PackingConfig::default()
                },
                "packing.width",
            ),
            (
                PackingConfig {
                    height: -1e-3,
                    ..PackingConfig::default()
                },
                "packing.height",
            ),
            (
                PackingConfig {
                    particles: 0,
                    ..PackingConfig::default()
                },
                "packing.particles",
            ),
            (
                PackingConfig {
                    tiles: 0,
                    ..PackingConfig::default()
                },
                "packing.tiles",
            ),
            (
                PackingConfig {
                    distribution: SizeDistribution::Bidisperse,
                    fine_volume_fraction: 1.5,
                    ..PackingConfig::default()
                },
                "packing.fine_volume_fraction",
            ),
        ] {
            let err = cfg.validate().unwrap_err().to_string();
            assert!(err.contains(key), "{err}");
        }
    }

    #[test]
    fn mono_radius_follows_eq_4_2() {
        let cfg = PackingConfig::default();
        let r = cfg.mono_initial_radius();
        let solid = cfg.particles as f64 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((solid / cfg.box_volume() - 0.3).abs() < 1e-12);
    }

    #[test]
    fn spheres_bigger_than_the_box_are_refused() {
        // One sphere holding 30 % of a 1 x 1 x 10 mm box has a diameter of 1.8 mm.
        let cfg = PackingConfig {
            particles: 1,
            width: 1e-3,
            depth: 1e-3,
            height: 10e-3,
            ..PackingConfig::default()
        };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("do not fit"), "{err}");
    }
}
