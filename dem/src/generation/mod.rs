//! Packing generation (thesis 4.1): loose cloud, growth with fixed walls, servo-controlled
//! final compaction; big boxes as mirrored copies of a generated tile ([`tiling`]).

mod compaction;
mod placement;
mod report;
mod sizes;
pub mod tiling;

pub use compaction::{compact, CompactionOutcome, ContactCensus, FinalStage, GrowthStage, Sampled};
pub use placement::place_randomly;
pub use report::{generate, generate_with, Generated, GenerationStage, PackingReport, Porosity};
pub(crate) use sizes::sphere_volume;
pub use sizes::{initial_radii, InitialSizes};
pub use tiling::{SeamContacts, TilingReport};
