//! `[drying]` section: process conditions of the drying run (thesis Tab. 4.6), liquid properties,
//! and the options of the TPNM drying algorithm.
//!
//! Units are SI except where the key name says otherwise: the temperature is stored in degrees
//! Celsius (`temperature_c`, converted to kelvin with [`DryingConfig::temperature_k`]) and the
//! molar mass and gas constant use kmol as the thesis does (their ratio is what enters).
//!
//! ```
//! use run_config::{DryingConfig, MassExchangeArea};
//! let d = DryingConfig::default();
//! assert_eq!(d.temperature_c, 26.0);
//! assert_eq!(d.mass_exchange_area, MassExchangeArea::Facet);
//! assert!((d.temperature_k() - 299.15).abs() < 1e-12);
//! ```

use protocol::config::{require_positive, ConfigError};
use serde::{Deserialize, Serialize};

/// Offset between the Celsius and kelvin scales (unit conversion, not a model parameter).
pub const CELSIUS_TO_KELVIN: f64 = 273.15;

/// Which throat area carries the vapour between two pores (model.md section 4).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MassExchangeArea {
    /// The whole facet area |S| (default; matches the thesis' Tab. 4.9 and Yade).
    #[default]
    Facet,
    /// The void (fluid) area A_f of the facet: |S| minus the sphere cross-sections.
    Void,
}

/// How the vapour diffusion system is solved at each step (both exact up to rounding).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LinearSolver {
    /// Default. Keeps the sparse Cholesky factor of an earlier matrix and borders it with the
    /// rows of the pores emptied since (Schur complement, one triangular solve per step); the
    /// factor is refreshed when its cost model says so or `border_size` pores have accumulated.
    #[default]
    Bordered,
    /// Sparse Cholesky refactorisation (symbolic part reused) and a direct solve every step: the
    /// reference the tests compare `bordered` against, 50-100 times slower.
    Direct,
}

/// Exact or approximate drying (docs/drying.md, "Approximate mode").
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DryingMode {
    /// Default: every cluster gets its exact new evaporation rate after every emptied pore
    /// (solved by `linear_solver`). The reference.
    #[default]
    Exact,
    /// Opt-in, for large networks: the vapour field is relaxed locally around each emptied pore,
    /// a cluster keeps its rate until it would change by more than `tolerance`, and an exact
    /// refresh of the whole field bounds the drift. The result agrees with `exact` to within
    /// what `tolerance` allows; up to 1e5 pores it is slower than `exact` at the default
    /// tolerance (docs/drying.md).
    Approximate,
}

impl DryingMode {
    fn is_exact(&self) -> bool {
        *self == DryingMode::Exact
    }
}

/// Default of [`DryingConfig::tolerance`] (chosen from the error table of docs/drying.md).
pub const DEFAULT_TOLERANCE: f64 = 3e-3;

/// Most saturation-profile slices: far more than a network has pores across its height (a
/// slice without pores is dropped), and the slicing costs slices x pores, so a larger value is
/// a typo that would hang the run rather than a finer profile.
pub const MAX_PROFILE_SLICES: usize = 10_000;

fn is_default_tolerance(t: &f64) -> bool {
    *t == DEFAULT_TOLERANCE
}

/// `[drying]` settings. Defaults are thesis Tab. 4.6 (water at 26 C, 1 bar, dry air).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DryingConfig {
    /// Temperature T of gas and liquid, in degrees Celsius. Default 26.
    pub temperature_c: f64,
    /// Total gas pressure p, Pa. Default 1e5 (1 bar).
    pub pressure_pa: f64,
    /// Equilibrium (saturation) vapour pressure p_v* at the menisci, Pa. Default 3365.
    pub saturation_vapour_pressure_pa: f64,
    /// Vapour pressure p_v,inf of the ambient gas at the top of the boundary layer, Pa. Default 0.
    pub ambient_vapour_pressure_pa: f64,
    /// Molar mass of the vapour M_v, kg/kmol. Default 18.02.
    pub vapour_molar_mass_kg_per_kmol: f64,
    /// Binary diffusion coefficient delta_v of vapour in air, m2/s. Default 2.5685e-5.
    pub vapour_diffusivity_m2_s: f64,
    /// Universal gas constant R, J/(kmol K). Default 8314.5.
    pub gas_constant_j_per_kmol_k: f64,
    /// Surface tension sigma of the liquid, N/m. Default 0.072 (water).
    pub surface_tension_n_m: f64,
    /// Liquid density rho_l, kg/m3. Default 997 (water).
    pub liquid_density_kg_m3: f64,
    /// Throat area used for vapour exchange: `facet` (|S|, default) or `void` (A_f).
    pub mass_exchange_area: MassExchangeArea,
    /// Floor applied to throat lengths L_ij (m) before computing conductances: power centres of
    /// cospherical cells coincide, so L = 0 occurs. Default 1e-9 m (about 1e-5 of a particle
    /// radius, so it only touches degenerate throats).
    pub min_throat_length_m: f64,
    /// Number of saturation-profile slices (thesis Ch. 4 uses six), 1 ..=
    /// [`MAX_PROFILE_SLICES`]. Default 6.
    pub profile_slices: usize,
    /// Solver of the vapour diffusion system: `bordered` (default) or `direct`.
    pub linear_solver: LinearSolver,
    /// `bordered`: most emptied pores bordered onto a factor before it is refreshed. The
    /// solver also refreshes earlier when its cost model says a new factor is cheaper than
    /// the growing border (border work above a multiple of the factor size) or the border
    /// would pass 128 MiB, so this is only a cap. Default 1 000 000 (the cost model decides:
    /// Mono 1600 dries in 5.6 s CPU instead of 7.4 s with a cap of 64).
    pub border_size: usize,
    /// `exact` (default) or `approximate` (docs/drying.md, "Approximate mode").
    #[serde(skip_serializing_if = "DryingMode::is_exact")]
    pub mode: DryingMode,
    /// `approximate` mode: relative tolerance, in [0, 1). A cluster keeps its rate until it
    /// would change by more than this fraction; after the local correction around an emptied
    /// pore, an exact refresh of the whole field runs when the residual flux left behind
    /// exceeds this fraction of the total rate. 0 refreshes after every pore: the exact
    /// result, slowly. Default 3e-3 (drying time within 0.13 % and S(t) within 0.001 of
    /// `exact` on the four networks of docs/drying.md). Ignored in `exact` mode.
    #[serde(skip_serializing_if = "is_default_tolerance")]
    pub tolerance: f64,
}

impl Default for DryingConfig {
    fn default() -> Self {
        Self {
            temperature_c: 26.0,
            pressure_pa: 1.0e5,
            saturation_vapour_pressure_pa: 3365.0,
            ambient_vapour_pressure_pa: 0.0,
            vapour_molar_mass_kg_per_kmol: 18.02,
            vapour_diffusivity_m2_s: 2.5685e-5,
            gas_constant_j_per_kmol_k: 8314.5,
            surface_tension_n_m: 0.072,
            liquid_density_kg_m3: 997.0,
            mass_exchange_area: MassExchangeArea::Facet,
            min_throat_length_m: 1.0e-9,
            profile_slices: 6,
            linear_solver: LinearSolver::Bordered,
            border_size: 1_000_000,
            mode: DryingMode::Exact,
            tolerance: DEFAULT_TOLERANCE,
        }
    }
}

impl DryingConfig {
    /// Absolute temperature T in kelvin.
    pub fn temperature_k(&self) -> f64 {
        self.temperature_c + CELSIUS_TO_KELVIN
    }

    /// Checks ranges: positive physical constants, 0 <= p_v,inf < p_v* < p, T above 0 K.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !self.temperature_c.is_finite() || self.temperature_k() <= 0.0 {
            return Err(ConfigError::invalid(
                "drying.temperature_c",
                self.temperature_c,
                "must be finite and above absolute zero (-273.15)",
            ));
        }
        require_positive("drying.pressure_pa", self.pressure_pa)?;
        require_positive(
            "drying.saturation_vapour_pressure_pa",
            self.saturation_vapour_pressure_pa,
        )?;
        if self.saturation_vapour_pressure_pa >= self.pressure_pa {
            return Err(ConfigError::invalid(
                "drying.saturation_vapour_pressure_pa",
                self.saturation_vapour_pressure_pa,
                "must be below drying.pressure_pa",
            ));
        }
        let pv_inf = self.ambient_vapour_pressure_pa;
        if !pv_inf.is_finite() || pv_inf < 0.0 || pv_inf >= self.saturation_vapour_pressure_pa {
            return Err(ConfigError::invalid(
                "drying.ambient_vapour_pressure_pa",
                pv_inf,
                "must be >= 0 and below drying.saturation_vapour_pressure_pa (else nothing dries)",
            ));
        }
        require_positive(
            "drying.vapour_molar_mass_kg_per_kmol",
            self.vapour_molar_mass_kg_per_kmol,
        )?;
        require_positive(
            "drying.vapour_diffusivity_m2_s",
            self.vapour_diffusivity_m2_s,
        )?;
        require_positive(
            "drying.gas_constant_j_per_kmol_k",
            self.gas_constant_j_per_kmol_k,
        )?;
        require_positive("drying.surface_tension_n_m", self.surface_tension_n_m)?;
        require_positive("drying.liquid_density_kg_m3", self.liquid_density_kg_m3)?;
        require_positive("drying.min_throat_length_m", self.min_throat_length_m)?;
        if !(1..=MAX_PROFILE_SLICES).contains(&self.profile_slices) {
            return Err(ConfigError::invalid(
                "drying.profile_slices",
                self.profile_slices,
                &format!("must be 1 ..= {MAX_PROFILE_SLICES}"),
            ));
        }
        if self.border_size == 0 {
            return Err(ConfigError::invalid(
                "drying.border_size",
                self.border_size,
                "must be at least 1",
            ));
        }
        if !(0.0..1.0).contains(&self.tolerance) {
            return Err(ConfigError::invalid(
                "drying.tolerance",
                self.tolerance,
                "must be >= 0 and below 1",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RunConfig;

    #[test]
    fn drying_defaults_are_tab_4_6_and_valid() {
        let d = DryingConfig::default();
        d.validate().unwrap();
        assert_eq!(d.pressure_pa, 1.0e5);
        assert_eq!(d.saturation_vapour_pressure_pa, 3365.0);
        assert_eq!(d.vapour_diffusivity_m2_s, 2.5685e-5);
    }

    #[test]
    fn drying_mode_defaults_to_exact_and_tolerance_is_checked() {
        let cfg = RunConfig::from_toml_str("[drying]\n").unwrap();
        assert_eq!(cfg.drying.mode, DryingMode::Exact);
        assert_eq!(cfg.drying.tolerance, DEFAULT_TOLERANCE);
        let cfg = RunConfig::from_toml_str("[drying]\nmode = \"approximate\"\ntolerance = 1e-4\n")
            .unwrap();
        assert_eq!(cfg.drying.mode, DryingMode::Approximate);
        assert_eq!(cfg.drying.tolerance, 1e-4);
        for bad in ["-1e-3", "1.0"] {
            let err = RunConfig::from_toml_str(&format!("[drying]\ntolerance = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("drying.tolerance"), "{err}");
        }
        let err = RunConfig::from_toml_str("[drying]\nmode = \"fast\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("mode"), "{err}");
    }

    #[test]
    fn drying_keys_parse_and_bad_values_are_named() {
        let cfg = RunConfig::from_toml_str(
            "[drying]\nmass_exchange_area = \"void\"\nlinear_solver = \"direct\"\n",
        )
        .unwrap();
        assert_eq!(cfg.drying.mass_exchange_area, MassExchangeArea::Void);
        assert_eq!(cfg.drying.linear_solver, LinearSolver::Direct);
        let err = RunConfig::from_toml_str("[drying]\nsaturation_vapour_pressure_pa = 2e5\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("drying.saturation_vapour_pressure_pa"),
            "{err}"
        );
        let err = RunConfig::from_toml_str("[drying]\nambient_vapour_pressure_pa = 4000.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("drying.ambient_vapour_pressure_pa"), "{err}");
    }
}
