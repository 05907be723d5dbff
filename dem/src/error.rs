//! Errors of the DEM library, each with the error it comes from as its source.

use protocol::config::ConfigError;
use protocol::packing::PackingError;

/// Why a DEM operation was refused.
#[derive(Debug, thiserror::Error)]
pub enum DemError {
    /// The force vector does not have 3 N entries.
    #[error("external forces: expected {expected} values (3 per particle), got {found}")]
    ForceLength {
        /// 3 N.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A force component is NaN or infinite.
    #[error("external force of particle {particle}, component {component}: {value} is not finite")]
    ForceNotFinite {
        /// Particle id.
        particle: usize,
        /// 0 = x, 1 = y, 2 = z.
        component: usize,
        /// Offending value.
        value: f64,
    },
    /// The output buffer does not have 3 N entries.
    #[error("positions buffer: expected {expected} values (3 per particle), got {found}")]
    PositionLength {
        /// 3 N.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The `[dem]` section is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Why a packing could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum GenerationError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The loose cloud does not fit the box.
    #[error(
        "only {placed} of {total} spheres could be placed without overlap ({attempts} attempts \
         for the next one): too many particles for the box at this initial porosity"
    )]
    TooDense {
        /// Spheres placed.
        placed: usize,
        /// Spheres requested.
        total: usize,
        /// Attempts per sphere.
        attempts: u64,
    },
    /// The size parameters ask for an absurd number of spheres.
    #[error("`{key}` gives {count:e} spheres, more than can be indexed")]
    TooManyParticles {
        /// The key responsible.
        key: &'static str,
        /// The count.
        count: f64,
    },
    /// A bidisperse fraction rounds to zero spheres.
    #[error("bidisperse cloud has {coarse} coarse and {fine} fine spheres; both must be >= 1")]
    EmptyFraction {
        /// Coarse count.
        coarse: usize,
        /// Fine count.
        fine: usize,
    },
    /// A stage did not reach equilibrium within `packing.max_steps`.
    #[error(
        "{stage} stage did not converge in {steps} steps (mean wall stress {mean_stress:.4e} Pa, \
         target {target:.4e} Pa); raise packing.max_steps"
    )]
    NotConverged {
        /// Stage name.
        stage: &'static str,
        /// Steps done.
        steps: u64,
        /// Mean wall stress reached (Pa).
        mean_stress: f64,
        /// Target (Pa).
        target: f64,
    },
    /// Compaction needs a wall on every face of the box (the wall stresses need face areas).
    #[error("compaction needs a closed box of six walls, the simulation has {walls}")]
    OpenBox {
        /// Walls present.
        walls: usize,
    },
    /// The result is not a valid packing (NaN etc.).
    #[error("generated packing is invalid")]
    Packing(#[from] PackingError),
}
