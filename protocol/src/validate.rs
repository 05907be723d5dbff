//! Checks a receiver runs on every vector payload before using it.

use crate::error::ProtocolError;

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
