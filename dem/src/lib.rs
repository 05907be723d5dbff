//! # dem
//!
//! Bonded discrete element model of a particle aggregate (thesis 4.1 and 6.1, model.md sec. 7
//! and 8):
//!
//! - [`contact`]: the pair law (k_n = 2 E R1 R2 / (R1 + R2), k_s = psi k_n, Coulomb friction,
//!   bonds breaking in tension or Mohr-Coulomb shear);
//! - [`engine`]: particles, frictionless walls, the cell-grid Verlet list and the explicit
//!   time loop with Cundall local damping and the unbalanced force ratio xi (Eq. 6.10);
//! - [`aggregate`]: [`BondedAggregate`], relaxed under capillary forces by the coupled run;
//! - [`generation`]: packing generation (mono-, bi-, polydisperse) by growth and servo walls.
//!
//! ```
//! use dem::BondedAggregate;
//! use run_config::DemConfig;
//! use protocol::packing::{Packing, Sphere};
//! // Two slightly overlapping spheres stacked on the bottom wall: one bond.
//! let r = 0.2e-3;
//! let packing = Packing::new(vec![
//!     Sphere { centre: [0.0, 0.0, r], radius: r },
//!     Sphere { centre: [0.0, 0.0, 2.999 * r], radius: r },
//! ]).unwrap();
//! let mut agg = BondedAggregate::new(&packing, &DemConfig::default()).unwrap();
//! assert_eq!(agg.bond_count(), 1);
//! agg.set_external_forces(&[0.0, 0.0, 0.0, 0.0, 0.0, -1e-3]).unwrap();
//! let out = agg.relax();
//! assert!(out.converged && out.broken.is_empty());
//! ```

#![deny(missing_docs)]

pub mod aggregate;
pub mod contact;
pub mod engine;
pub mod error;
pub mod generation;

/// The vector type of the public API (positions, forces), so callers name the same version.
pub use nalgebra;

pub use aggregate::{BondDamage, BondStatus, BondedAggregate, RelaxOutcome, RelaxationSummary};
pub use engine::BrokenBond;
pub use error::{DemError, GenerationError};
pub use generation::{generate, generate_with, Generated, GenerationStage, PackingReport};
