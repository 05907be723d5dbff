//! Radii of the loose cloud: mono, bidisperse or polydisperse (thesis 4.1, model.md sec. 7).

use crate::error::GenerationError;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use run_config::PackingConfig;
use std::f64::consts::PI;

/// Radii of the loose cloud, sorted from largest to smallest (the placement order).
#[derive(Clone, Debug, PartialEq)]
pub struct InitialSizes {
    /// Radii (m), non-increasing.
    pub radii: Vec<f64>,
    /// Bidisperse: number of coarse spheres (the first `coarse` radii).
    pub coarse: Option<usize>,
}

/// Volume of a sphere of radius `r`, 4/3 pi r^3 (m^3).
pub(crate) fn sphere_volume(r: f64) -> f64 {
    4.0 / 3.0 * PI * r.powi(3)
}

fn count(volume: f64, r: f64, key: &'static str) -> Result<usize, GenerationError> {
    let n = (volume / sphere_volume(r)).round();
    if n > u32::MAX as f64 {
        return Err(GenerationError::TooManyParticles { key, count: n });
    }
    Ok(n as usize)
}

/// Radii of the cloud whose solid volume is W D H (1 - initial_porosity) (Eq. 4.1).
///
/// - mono: `particles` spheres of radius Eq. 4.2;
/// - bidisperse: coarse radius r_c and fine r_f = r_c / (d_c/d_f); the coarse and fine counts are
///   the solid volume times (1 - Q_f) and Q_f over one sphere's volume, rounded;
/// - polydisperse: radii drawn until the solid volume is reached from the number density that
///   makes the cumulative volume distribution linear on [r_mean (1 - w), r_mean (1 + w)]
///   (number density proportional to r^-3, sampled by inverting its CDF).
pub fn initial_radii(
    cfg: &PackingConfig,
    rng: &mut ChaCha8Rng,
) -> Result<InitialSizes, GenerationError> {
    let solid = cfg.initial_solid_volume();
    if cfg.is_mono() {
        let n = cfg.particles as usize;
        return Ok(InitialSizes {
            radii: vec![cfg.mono_initial_radius(); n],
            coarse: None,
        });
    }
    if cfg.is_bidisperse() {
        let rc = cfg.coarse_radius;
        let rf = rc / cfg.size_ratio;
        let nc = count(
            solid * (1.0 - cfg.fine_volume_fraction),
            rc,
            "packing.coarse_radius",
        )?;
        // The fine radius is coarse_radius / size_ratio.
        let nf = count(solid * cfg.fine_volume_fraction, rf, "packing.size_ratio")?;
        if nc == 0 || nf == 0 {
            return Err(GenerationError::EmptyFraction {
                coarse: nc,
                fine: nf,
            });
        }
        let mut radii = vec![rc; nc];
        radii.extend(std::iter::repeat_n(rf, nf));
        return Ok(InitialSizes {
            radii,
            coarse: Some(nc),
        });
    }
    let a = cfg.mean_radius * (1.0 - cfg.radius_spread);
    let b = cfg.mean_radius * (1.0 + cfg.radius_spread);
    // Guard the loop: the expected count is the solid volume over the smallest sphere.
    count(solid, a, "packing.mean_radius")?;
    let (ia2, ib2) = (a.powi(-2), b.powi(-2));
    let mut radii = Vec::new();
    let mut total = 0.0;
    while total < solid {
        let r = if b > a {
            let u: f64 = rng.random();
            (ia2 - u * (ia2 - ib2)).powf(-0.5)
        } else {
            a
        };
        total += sphere_volume(r);
        radii.push(r);
    }
    radii.sort_by(|x, y| y.total_cmp(x));
    Ok(InitialSizes {
        radii,
        coarse: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn polydisperse_volume_distribution_is_linear() {
        let cfg = PackingConfig {
            width: 20e-3,
            depth: 20e-3,
            height: 20e-3,
            mean_radius: 0.4e-3,
            radius_spread: 0.5,
            ..toml_distribution("polydisperse")
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let sizes = initial_radii(&cfg, &mut rng).unwrap();
        let (a, b) = (0.2e-3, 0.6e-3);
        let total: f64 = sizes.radii.iter().map(|&r| sphere_volume(r)).sum();
        assert!(sizes.radii.iter().all(|&r| (a..=b).contains(&r)));
        // Q3 at quarter points of the range must be 0.25, 0.5, 0.75 (sampling error ~1 %).
        for q in [0.25, 0.5, 0.75] {
            let r_q = a + q * (b - a);
            let below: f64 = sizes
                .radii
                .iter()
                .filter(|&&r| r <= r_q)
                .map(|&r| sphere_volume(r))
                .sum();
            assert!(
                (below / total - q).abs() < 0.02,
                "Q3({r_q}) = {}",
                below / total
            );
        }
        // Solid volume reached to within one sphere.
        assert!(total >= cfg.initial_solid_volume());
        assert!(total - cfg.initial_solid_volume() <= sphere_volume(b));
    }

    #[test]
    fn bidisperse_counts_follow_the_volume_fraction() {
        let cfg = PackingConfig {
            coarse_radius: 0.2e-3,
            size_ratio: 2.0,
            fine_volume_fraction: 0.4,
            ..toml_distribution("bidisperse")
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let sizes = initial_radii(&cfg, &mut rng).unwrap();
        let nc = sizes.coarse.unwrap();
        let vc = nc as f64 * sphere_volume(0.2e-3);
        let vf = (sizes.radii.len() - nc) as f64 * sphere_volume(0.1e-3);
        assert!((vf / (vc + vf) - 0.4).abs() < 0.01);
        assert!(((vc + vf) / cfg.initial_solid_volume() - 1.0).abs() < 0.01);
    }

    fn toml_distribution(name: &str) -> run_config::PackingConfig {
        let text = format!("[packing]\ndistribution = \"{name}\"\n");
        run_config::RunConfig::from_toml_str(&text).unwrap().packing
    }
}
