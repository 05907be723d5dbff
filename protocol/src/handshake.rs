//! Checking the two peers' [`Hello`] messages against each other and against the run.
//!
//! Pure logic, no I/O: the orchestrator calls [`check`] once both hellos are in.
//!
//! ```
//! use protocol::handshake::{check, Accepted};
//! use protocol::messages::{Hello, Role, PROTOCOL_VERSION, UNITS_SI};
//! let hello = |role: Role, bonds| Hello {
//!     protocol_version: PROTOCOL_VERSION, role: role as u32, process_id: 1, coupling_mode: 1,
//!     particle_count: 100, packing_digest: 42, bond_count: bonds, units: UNITS_SI, capabilities: 0,
//! };
//! let ok = check(&hello(Role::Pnm, 0), &hello(Role::Dem, 250), 1, 42).unwrap();
//! assert_eq!(ok, Accepted { particle_count: 100, bond_count: 250, coupling_mode: 1, capabilities: [0, 0] });
//! assert!(!ok.checkpoints());
//! ```

use crate::error::ProtocolError;
use crate::messages::{Hello, Role, CAPABILITY_CHECKPOINT, PROTOCOL_VERSION, UNITS_SI};

/// What the run proceeds with after a successful handshake.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Accepted {
    /// Particle count N of both peers.
    pub particle_count: u64,
    /// Bond count announced by the DEM.
    pub bond_count: u64,
    /// Coupling mode on the wire (1 one-way, 2 two-way).
    pub coupling_mode: u32,
    /// [`Hello::capabilities`] of the PNM and of the DEM.
    pub capabilities: [u32; 2],
}

impl Accepted {
    /// Both peers announced [`CAPABILITY_CHECKPOINT`]: the run can be checkpointed and
    /// resumed.
    pub fn checkpoints(&self) -> bool {
        self.capabilities
            .iter()
            .all(|c| c & CAPABILITY_CHECKPOINT != 0)
    }

    /// The first peer (by role) without the checkpoint capability.
    pub fn without_checkpoints(&self) -> Option<Role> {
        [Role::Pnm, Role::Dem]
            .into_iter()
            .zip(self.capabilities)
            .find(|(_, c)| c & CAPABILITY_CHECKPOINT == 0)
            .map(|(r, _)| r)
    }
}

fn check_one(hello: &Hello, role: Role, coupling_mode: u32) -> Result<(), ProtocolError> {
    let process = role.process_name().to_string();
    if hello.protocol_version != PROTOCOL_VERSION {
        return Err(ProtocolError::VersionMismatch {
            process,
            theirs: hello.protocol_version,
            ours: PROTOCOL_VERSION,
        });
    }
    let fields: [(&'static str, u64, u64); 3] = [
        ("role", hello.role.into(), (role as u32).into()),
        ("units", hello.units.into(), UNITS_SI.into()),
        (
            "coupling_mode",
            hello.coupling_mode.into(),
            coupling_mode.into(),
        ),
    ];
    for (field, theirs, ours) in fields {
        if theirs != ours {
            return Err(ProtocolError::HandshakeField {
                process,
                field,
                theirs,
                ours,
            });
        }
    }
    if hello.particle_count == 0 {
        return Err(ProtocolError::HandshakeField {
            process,
            field: "particle_count",
            theirs: 0,
            ours: 1,
        });
    }
    Ok(())
}

/// Accepts the pair of hellos for a run in `coupling_mode` (on the wire) whose packing file has
/// `packing_digest`, or names the first disagreement: protocol version, role, units, coupling
/// mode, particle count, packing digest of the peers, then against the file (in that order,
/// PROTOCOL.md section 6).
pub fn check(
    pnm: &Hello,
    dem: &Hello,
    coupling_mode: u32,
    packing_digest: u64,
) -> Result<Accepted, ProtocolError> {
    check_one(pnm, Role::Pnm, coupling_mode)?;
    check_one(dem, Role::Dem, coupling_mode)?;
    if pnm.particle_count != dem.particle_count {
        return Err(ProtocolError::ParticleCountMismatch {
            pnm: pnm.particle_count,
            dem: dem.particle_count,
        });
    }
    if pnm.packing_digest != dem.packing_digest {
        return Err(ProtocolError::DigestMismatch {
            pnm: pnm.packing_digest,
            dem: dem.packing_digest,
        });
    }
    if pnm.packing_digest != packing_digest {
        return Err(ProtocolError::PackingFileMismatch {
            peers: pnm.packing_digest,
            file: packing_digest,
        });
    }
    Ok(Accepted {
        particle_count: pnm.particle_count,
        bond_count: dem.bond_count,
        coupling_mode,
        capabilities: [pnm.capabilities, dem.capabilities],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hello(role: Role) -> Hello {
        Hello {
            protocol_version: PROTOCOL_VERSION,
            role: role as u32,
            process_id: 7,
            coupling_mode: 2,
            particle_count: 10,
            packing_digest: 99,
            bond_count: 0,
            units: UNITS_SI,
            capabilities: 0,
        }
    }

    #[test]
    fn each_mismatch_is_named() {
        let (p, d) = (hello(Role::Pnm), hello(Role::Dem));
        assert!(check(&p, &d, 2, 99).is_ok());
        let old = Hello {
            protocol_version: 0,
            ..d
        };
        assert!(matches!(
            check(&p, &old, 2, 99),
            Err(ProtocolError::VersionMismatch { theirs: 0, .. })
        ));
        let fewer = Hello {
            particle_count: 9,
            ..d
        };
        assert!(matches!(
            check(&p, &fewer, 2, 99),
            Err(ProtocolError::ParticleCountMismatch { pnm: 10, dem: 9 })
        ));
        let other = Hello {
            packing_digest: 1,
            ..d
        };
        assert!(matches!(
            check(&p, &other, 2, 99),
            Err(ProtocolError::DigestMismatch { .. })
        ));
        assert!(matches!(
            check(&p, &d, 1, 99),
            Err(ProtocolError::HandshakeField {
                field: "coupling_mode",
                ..
            })
        ));
        let swapped = check(&d, &p, 2, 99);
        assert!(matches!(
            swapped,
            Err(ProtocolError::HandshakeField { field: "role", .. })
        ));
        assert!(matches!(
            check(&p, &d, 2, 98),
            Err(ProtocolError::PackingFileMismatch {
                peers: 99,
                file: 98
            })
        ));
        let able = Hello {
            capabilities: CAPABILITY_CHECKPOINT,
            ..d
        };
        let half = check(&p, &able, 2, 99).unwrap();
        assert_eq!(
            (half.checkpoints(), half.without_checkpoints()),
            (false, Some(Role::Pnm))
        );
        let both = check(&Hello { role: 1, ..able }, &able, 2, 99).unwrap();
        assert_eq!(
            (both.checkpoints(), both.without_checkpoints()),
            (true, None)
        );
        let imperial = Hello { units: 0, ..d };
        assert!(matches!(
            check(&p, &imperial, 2, 99),
            Err(ProtocolError::HandshakeField { field: "units", .. })
        ));
    }
}
