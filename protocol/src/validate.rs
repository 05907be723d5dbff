//! Checks a receiver runs on every message before using it: one function per message type as
//! received ([`start`], [`pnm_command`], [`vector_message`], [`pnm_report`], [`dem_report`];
//! the pair of hellos is checked by [`crate::handshake::check`]). Pure functions of the
//! message and what the receiver expects, so `fuzz` can run them on arbitrary bytes.

use crate::error::ProtocolError;
use crate::messages::{BondBreak, Command, Control, DemReportHeader, PnmReport};
use crate::peer::PnmCommand;
use crate::services::Channel;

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
    // A count no payload of this machine can hold is a length mismatch, not an overflow.
    let expected = usize::try_from(particles)
        .ok()
        .and_then(|n| n.checked_mul(3))
        .unwrap_or(usize::MAX);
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

/// Checks the orchestrator's Start as a peer receives it (PROTOCOL.md section 5): the command
/// is Start (Stop means the handshake was refused), its `coupling_step` is the first step the
/// peer will compute (`first_step`: 0, or the checkpointed step on `--resume`), and the particle
/// count, coupling mode and, for the DEM (`bonds` = `Some`), the bond count are the ones the
/// peer announced: the peer sizes its shared memory by them.
pub fn start(
    control: &Control,
    particles: u64,
    coupling_mode: u32,
    bonds: Option<u64>,
    first_step: u64,
) -> Result<(), ProtocolError> {
    match control.command() {
        Some(Command::Start) => {}
        Some(Command::Stop) => return Err(ProtocolError::StoppedDuringHandshake),
        _ => {
            return Err(ProtocolError::UnexpectedCommand {
                expected: "Start",
                found: control.command,
            })
        }
    }
    field(
        "control",
        0,
        "particle_count",
        control.particle_count,
        particles,
    )?;
    field(
        "control",
        0,
        "coupling_mode",
        control.coupling_mode.into(),
        coupling_mode.into(),
    )?;
    field(
        "control",
        0,
        "coupling_step (first step)",
        control.coupling_step,
        first_step,
    )?;
    match bonds {
        Some(bonds) => field("control", 0, "bond_count", control.bond_count, bonds),
        None => Ok(()),
    }
}

/// Decodes a control message the PNM receives after Start: Step of the expected coupling step
/// `next_step`, Checkpoint after `next_step` completed steps, or Stop.
pub fn pnm_command(control: &Control, next_step: u64) -> Result<PnmCommand, ProtocolError> {
    match control.command() {
        Some(Command::Step) => {
            step("control", control.coupling_step, next_step)?;
            Ok(PnmCommand::Step(control.coupling_step))
        }
        Some(Command::Checkpoint) => {
            step("control", control.coupling_step, next_step)?;
            Ok(PnmCommand::Checkpoint(control.coupling_step))
        }
        Some(Command::Stop) => Ok(PnmCommand::Stop),
        _ => Err(ProtocolError::UnexpectedCommand {
            expected: "Step, Checkpoint or Stop",
            found: control.command,
        }),
    }
}

/// Checks the PNM report of coupling step `expected_step`: its step, a finite time and
/// saturation (they go into `steps.csv` and the plots), and `finished` 0 or 1.
pub fn pnm_report(expected_step: u64, report: &PnmReport) -> Result<(), ProtocolError> {
    step(
        Channel::PnmReport.name(),
        report.coupling_step,
        expected_step,
    )?;
    let problem = if !report.time_s.is_finite() {
        Some("time_s is not finite")
    } else if !report.saturation.is_finite() {
        Some("saturation is not finite")
    } else if report.finished > 1 {
        Some("finished is neither 0 nor 1")
    } else {
        None
    };
    match problem {
        None => Ok(()),
        Some(problem) => Err(ProtocolError::InvalidReport {
            channel: Channel::PnmReport.name(),
            step: expected_step,
            problem,
        }),
    }
}

/// Checks the DEM report of coupling step `expected_step`: its step and every broken bond
/// ([`bond_break`]) of a run of `particles` particles and `bonds` bonds.
pub fn dem_report(
    expected_step: u64,
    header: &DemReportHeader,
    broken: &[BondBreak],
    particles: u64,
    bonds: u64,
) -> Result<(), ProtocolError> {
    step(
        Channel::DemReport.name(),
        header.coupling_step,
        expected_step,
    )?;
    broken
        .iter()
        .try_for_each(|b| bond_break(expected_step, b, particles, bonds))
}

/// Checks one broken bond of a DEM report of coupling `step` (PROTOCOL.md section 6): mode 1,
/// 2 or 3, particle ids < `particles`, bond id < `bonds`, a finite position.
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
        Some("mode is neither 1 (tension), 2 (shear) nor 3 (unknown)")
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{BreakMode, Command};

    /// Found by `fuzz` (target protocol_messages): a particle count whose 3N overflows made
    /// the length check panic in debug builds (and wrap in release) instead of refusing.
    #[test]
    fn a_particle_count_beyond_memory_is_a_length_mismatch() {
        for particles in [u64::MAX, u64::MAX / 3 + 1, 1 << 62] {
            let e = vectors("forces", 2, particles, &[0.0; 3]).unwrap_err();
            assert!(
                matches!(e, ProtocolError::PayloadLength { found: 3, .. }),
                "{e}"
            );
        }
    }

    /// Start must carry what the peer announced; the DEM sizes its report by the bond count.
    #[test]
    fn start_names_the_field_that_differs() {
        let ok = Control {
            command: Command::Start as u32,
            coupling_mode: 2,
            coupling_step: 0,
            particle_count: 10,
            bond_count: 7,
        };
        assert!(start(&ok, 10, 2, Some(7), 0).is_ok());
        assert!(start(&ok, 10, 2, None, 0).is_ok());
        let field_of = |c: Control, bonds| match start(&c, 10, 2, bonds, 0) {
            Err(ProtocolError::HeaderField { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let huge = Control {
            bond_count: u64::MAX,
            ..ok
        };
        assert_eq!(field_of(huge, Some(7)), "bond_count");
        let one_way = Control {
            coupling_mode: 1,
            ..ok
        };
        assert_eq!(field_of(one_way, None), "coupling_mode");
        let stop = Control {
            command: Command::Stop as u32,
            ..ok
        };
        assert!(matches!(
            start(&stop, 10, 2, None, 0),
            Err(ProtocolError::StoppedDuringHandshake)
        ));
        let junk = Control { command: 0, ..ok };
        assert!(matches!(
            start(&junk, 10, 2, None, 0),
            Err(ProtocolError::UnexpectedCommand { found: 0, .. })
        ));
    }

    #[test]
    fn reports_are_checked_field_by_field() {
        let good = PnmReport {
            coupling_step: 4,
            saturation: 0.5,
            ..PnmReport::default()
        };
        assert!(pnm_report(4, &good).is_ok());
        assert!(matches!(
            pnm_report(5, &good),
            Err(ProtocolError::StepOutOfOrder { .. })
        ));
        for bad in [
            PnmReport {
                saturation: f64::NAN,
                ..good
            },
            PnmReport {
                time_s: f64::INFINITY,
                ..good
            },
            PnmReport {
                finished: 2,
                ..good
            },
        ] {
            assert!(matches!(
                pnm_report(4, &bad),
                Err(ProtocolError::InvalidReport { step: 4, .. })
            ));
        }
        let header = DemReportHeader {
            coupling_step: 1,
            ..DemReportHeader::default()
        };
        let bond = BondBreak::new(2, [0, 1], BreakMode::Shear, [0.0; 3]);
        assert!(dem_report(1, &header, &[bond], 2, 3).is_ok());
        assert!(dem_report(1, &header, &[bond], 1, 3).is_err());
        assert!(dem_report(0, &header, &[], 2, 3).is_err());
    }
}
