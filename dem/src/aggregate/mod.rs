//! The bonded aggregate the coupled run relaxes under capillary forces (thesis 6.1).

pub mod agreement;
mod bonded_aggregate;
mod implicit;
mod load_ramp;

pub use bonded_aggregate::{
    BondDamage, BondStatus, BondedAggregate, RelaxOutcome, RelaxationSummary,
};
