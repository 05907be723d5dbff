//! Packing generation (thesis 4.1): loose cloud, growth with fixed walls, servo-controlled
//! final compaction.

mod compaction;
mod placement;
mod report;
mod sizes;

pub use compaction::{compact, CompactionOutcome, ContactCensus, FinalStage, GrowthStage, Sampled};
pub use placement::place_randomly;
pub use report::{generate, Generated, PackingReport, Porosity};
pub(crate) use sizes::sphere_volume;
pub use sizes::{initial_radii, InitialSizes};
