//! Checks a receiver runs on every vector payload before using it.

use crate::error::ProtocolError;
use crate::messages::BondBreak;

/// Checks that `values` holds exactly 3 x `particles` finite numbers.
///
/// ```
/// use protocol::validate::vectors;
/// assert!(vectors("forces", 0, 2, &[0.0; 6]).is_ok());
/// assert!(vectors("forces", 0, 2, &[0.0; 5]).is_err());
/// assert!(vectors("forces", 0, 1, &[0.0, f64::NAN, 0.0]).is_err());
/// ```
pub fn vectors(
    channel: &'static str,
    step: u64,
    particles: u64,
    values: &[f64],
) -> Result<(), ProtocolError> {
    let expected = particles as usize * 3;
    if values.len() != expected {
        return Err(ProtocolError::PayloadLength {
            channel,
            step,
            expected,
            found: values.len(),
            particles,
        });
    }
    // One branch-free pass first (the common case), the exact location only on failure.
    if values.iter().all(|v| v.is_finite()) {
        return Ok(());
    }
    let (index, value) = values
        .iter()
        .copied()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .unwrap_or((0, f64::NAN));
    Err(ProtocolError::NonFinite {
        channel,
        step,
        particle: index / 3,
        component: index % 3,
        value,
    })
}

/// Checks a vector message (forces or positions) that should belong to coupling step
/// `expected_step`: the step and the particle count its header carries, then its values
/// ([`vectors`]).
pub fn vector_message(
    channel: &'static str,
    expected_step: u64,
    particles: u64,
    (header_step, header_particles): (u64, u64),
    values: &[f64],
) -> Result<(), ProtocolError> {
    step(channel, header_step, expected_step)?;
    field(
        channel,
        expected_step,
        "particle_count",
        header_particles,
        particles,
    )?;
    vectors(channel, expected_step, particles, values)
}

/// Checks a header field against its expected value.
pub fn field(
    channel: &'static str,
    step: u64,
    field: &'static str,
    found: u64,
    expected: u64,
) -> Result<(), ProtocolError> {
    if found == expected {
        Ok(())
    } else {
        Err(ProtocolError::HeaderField {
            channel,
            step,
            field,
            found,
            expected,
        })
    }
}

/// Checks that a message belongs to the expected coupling step.
pub fn step(channel: &'static str, found: u64, expected: u64) -> Result<(), ProtocolError> {
    if found == expected {
        Ok(())
    } else {
        Err(ProtocolError::StepOutOfOrder {
            channel,
            expected,
            found,
        })
    }
}

/// Checks one broken bond of a DEM report of coupling `step` (PROTOCOL.md section 6): mode 1
/// or 2, particle ids < `particles`, bond id < `bonds`, a finite position.
///
/// ```
/// use protocol::messages::{BondBreak, BreakMode};
/// use protocol::validate::bond_break;
/// let ok = BondBreak::new(3, [0, 1], BreakMode::Tension, [0.0; 3]);
/// assert!(bond_break(0, &ok, 2, 4).is_ok());
/// assert!(bond_break(0, &ok, 2, 3).is_err()); // bond id 3 of 3 bonds
/// ```
pub fn bond_break(
    step: u64,
    bond: &BondBreak,
    particles: u64,
    bonds: u64,
) -> Result<(), ProtocolError> {
    let problem = if bond.mode().is_none() {
        Some("mode is neither 1 (tension) nor 2 (shear)")
    } else if bond.particles.iter().any(|&p| p >= particles) {
        Some("particle id beyond the particle count")
    } else if bond.bond_id >= bonds {
        Some("bond id beyond the bond count")
    } else if bond.position.iter().any(|v| !v.is_finite()) {
        Some("position not finite")
    } else {
        None
    };
    match problem {
        None => Ok(()),
        Some(problem) => Err(ProtocolError::InvalidBondBreak {
            step,
            bond_id: bond.bond_id,
            problem,
        }),
    }
}
