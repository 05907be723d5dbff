//! Checkpoint state files (PROTOCOL.md section 12): one self-describing container per process,
//! written atomically, read back with every field checked.
//!
//! Layout (little-endian):
//!
//! | offset | bytes | field |
//! |---:|---:|---|
//! | 0 | 8 | magic `DRYSIMCK` |
//! | 8 | 4 | [`FORMAT_VERSION`] |
//! | 12 | 4 | role: 0 orchestrator, 1 PNM, 2 DEM |
//! | 16 | 8 | coupling steps completed |
//! | 24 | 8 | [`digest`] of the run's `config.toml` bytes |
//! | 32 | 8 | packing digest (PROTOCOL.md section 7) |
//! | 40 | 4 | protocol version |
//! | 44 | 8 | build id of the writer ([`own_build_id`]) |
//! | 52 | 4 | length L of the program version text |
//! | 56 | L | program version, UTF-8 (`drysim 0.1.0`) |
//! | 56 + L | 8 | payload length P |
//! | 64 + L | P | payload (the process' own encoding, [`encode_payload`]) |
//! | 64 + L + P | 8 | [`digest`] of every byte before it |
//!
//! The trailing digest is FNV-1a 64 (the packing's hash, section 7): any change of a single
//! byte changes it (each step of FNV-1a is a bijection of the running hash), and a cut file
//! fails its length fields first.
//!
//! The build id tells two builds of one program version apart: it is the digest of the
//! executable that wrote the file, and each process resumes only from a file its own
//! executable wrote ([`StateHeader::check_build`]). A digest of the binary rather than of the
//! sources at build time: it needs no build script (which would have to watch the whole
//! workspace and rebuild every crate on any edit), and it covers what a source digest misses
//! (compiler, dependencies, build flags). It refuses a resume by a debug build of a release
//! run; that is on the safe side.
//!
//! ```
//! use protocol::checkpoint::{decode, encode, StateHeader};
//! let header = StateHeader::new(2, 10, 0xc0ffee, 0xbeef);
//! let bytes = encode(&header, b"state");
//! let (back, payload) = decode(&bytes).unwrap();
//! assert_eq!((back, payload), (header, b"state".to_vec()));
//! assert!(decode(&bytes[..bytes.len() - 1]).is_err());
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

/// The first bytes of every checkpoint state file.
pub const MAGIC: [u8; 8] = *b"DRYSIMCK";

/// Version of the container layout above (2: the build id).
pub const FORMAT_VERSION: u32 = 2;

/// The version of the programs that write and read checkpoints: the workspace version. A
/// checkpoint of another version is refused (the state encodings are not promised to agree).
pub const PROGRAM_VERSION: &str = concat!("drysim ", env!("CARGO_PKG_VERSION"));

/// Longest program version text accepted (a corrupted length must not allocate gigabytes).
const MAX_VERSION_LEN: usize = 256;

/// Bytes a payload decoder may claim per byte of payload ([`decode_payload`]): bincode's
/// smallest encodings (a one-byte integer decoded into a `u64`, a one-byte `None` into an
/// `Option<u64>`) take 8 bytes of memory per byte read.
const CLAIM_PER_PAYLOAD_BYTE: usize = 8;

/// The build id of this process: FNV-1a 64 ([`digest`]) of its executable, computed once.
/// 0 when the executable cannot be read (then only files with build id 0 match).
pub fn own_build_id() -> u64 {
    static ID: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *ID.get_or_init(|| executable_digest().unwrap_or(0))
}

/// [`digest`] of the running executable, read in pieces (it may be tens of MB). On Linux
/// `/proc/self/exe` is the file the process runs even after it was replaced or deleted.
fn executable_digest() -> std::io::Result<u64> {
    use std::io::Read;
    let path = if Path::new("/proc/self/exe").exists() {
        PathBuf::from("/proc/self/exe")
    } else {
        std::env::current_exe()?
    };
    let mut file = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 1 << 20];
    let mut h = FNV_OFFSET;
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(h);
        }
        h = fnv_continue(h, &buf[..n]);
    }
}

/// What a state file says about itself.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateHeader {
    /// 0 orchestrator, 1 PNM, 2 DEM ([`crate::messages::Role`] on the wire).
    pub role: u32,
    /// Coupling steps completed when the state was taken.
    pub coupling_step: u64,
    /// [`digest`] of the run's `config.toml`.
    pub config_digest: u64,
    /// Digest of the run's packing.
    pub packing_digest: u64,
    /// Protocol version of the writer.
    pub protocol_version: u32,
    /// Program version of the writer ([`PROGRAM_VERSION`] for drysim's processes).
    pub program_version: String,
    /// Build id of the writer ([`own_build_id`]).
    pub build_id: u64,
}

impl StateHeader {
    /// A header of this program's versions.
    pub fn new(role: u32, coupling_step: u64, config_digest: u64, packing_digest: u64) -> Self {
        Self {
            role,
            coupling_step,
            config_digest,
            packing_digest,
            protocol_version: crate::messages::PROTOCOL_VERSION,
            program_version: PROGRAM_VERSION.to_string(),
            build_id: own_build_id(),
        }
    }

    /// Checks that the file was written by this very build ([`own_build_id`]): for the file a
    /// process wrote itself and resumes from (the orchestrator cannot check the peers' files,
    /// whose executables it does not know; each peer checks its own).
    pub fn check_build(&self) -> Result<(), CheckpointError> {
        let ours = own_build_id();
        if self.build_id != ours {
            return Err(CheckpointError::OtherBuild {
                theirs: self.build_id,
                ours,
            });
        }
        Ok(())
    }

    /// Checks that the file was written by this program version for this run (config and
    /// packing digests) after `coupling_step` steps, in this order.
    pub fn check(
        &self,
        role: u32,
        coupling_step: u64,
        config_digest: u64,
        packing_digest: u64,
    ) -> Result<(), CheckpointError> {
        if self.program_version != PROGRAM_VERSION
            || self.protocol_version != crate::messages::PROTOCOL_VERSION
        {
            return Err(CheckpointError::OtherVersion {
                theirs: format!(
                    "{} (protocol {})",
                    self.program_version, self.protocol_version
                ),
                ours: format!(
                    "{PROGRAM_VERSION} (protocol {})",
                    crate::messages::PROTOCOL_VERSION
                ),
            });
        }
        let fields = [
            ("role", u64::from(self.role), u64::from(role)),
            ("coupling step", self.coupling_step, coupling_step),
            ("config digest", self.config_digest, config_digest),
            ("packing digest", self.packing_digest, packing_digest),
        ];
        for (field, theirs, ours) in fields {
            if theirs != ours {
                return Err(CheckpointError::Field {
                    field,
                    theirs,
                    ours,
                });
            }
        }
        Ok(())
    }
}

/// Why a state file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with [`MAGIC`].
    #[error("not a drysim checkpoint (no DRYSIMCK magic)")]
    NotACheckpoint,
    /// The container layout is of another version.
    #[error("checkpoint format version {found}, this program reads {supported}")]
    FormatVersion {
        /// The file's.
        found: u32,
        /// Ours.
        supported: u32,
    },
    /// The file ends before its length fields say.
    #[error("checkpoint truncated: {found} bytes, its fields need {needed}")]
    Truncated {
        /// Bytes present.
        found: usize,
        /// Bytes the fields announce (at least).
        needed: usize,
    },
    /// Bytes after the trailing digest.
    #[error("checkpoint has {extra} bytes after its end")]
    TrailingBytes {
        /// Bytes too many.
        extra: usize,
    },
    /// The trailing digest does not match the content.
    #[error("checkpoint corrupted: digest {stored:#018x} stored, {computed:#018x} computed")]
    Corrupted {
        /// Digest in the file.
        stored: u64,
        /// Digest of the content.
        computed: u64,
    },
    /// The program version text is not UTF-8 or too long.
    #[error("checkpoint program version field is malformed")]
    BadVersionText,
    /// Written by another program or protocol version.
    #[error("checkpoint written by {theirs}, this is {ours}")]
    OtherVersion {
        /// The writer's versions.
        theirs: String,
        /// Ours.
        ours: String,
    },
    /// Written by another build of this program version (another executable).
    #[error("checkpoint written by another build of {PROGRAM_VERSION}: build id {theirs:#018x}, this executable is {ours:#018x}")]
    OtherBuild {
        /// The writer's build id.
        theirs: u64,
        /// Ours.
        ours: u64,
    },
    /// A payload longer than this program decodes ([`decode_payload`]).
    #[error("checkpoint payload of {bytes} bytes is beyond the decoding limit")]
    PayloadTooLarge {
        /// Its length.
        bytes: usize,
    },
    /// A header field disagrees with the run.
    #[error("checkpoint {field} is {theirs:#x}, the run has {ours:#x}")]
    Field {
        /// Which field.
        field: &'static str,
        /// The file's value.
        theirs: u64,
        /// The run's.
        ours: u64,
    },
    /// The payload cannot be decoded by the process that reads it.
    #[error("checkpoint payload: {0}")]
    Payload(String),
}

impl CheckpointError {
    /// The error with the file it concerns.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// FNV-1a 64 offset basis.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a 64 of `bytes` (the hash of PROTOCOL.md section 7).
pub fn digest(bytes: &[u8]) -> u64 {
    fnv_continue(FNV_OFFSET, bytes)
}

/// FNV-1a 64 from the running hash `h` on over `bytes`.
fn fnv_continue(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A process' state as a payload: bincode (standard configuration) of its serde type.
pub fn encode_payload<T: serde::Serialize>(state: &T) -> Result<Vec<u8>, CheckpointError> {
    bincode::serde::encode_to_vec(state, bincode::config::standard())
        .map_err(|e| CheckpointError::Payload(e.to_string()))
}

/// Decodes a payload of [`encode_payload`], all of it (trailing bytes are refused), with the
/// memory the decoder may claim bounded by 8 bytes per payload byte (`CLAIM_PER_PAYLOAD_BYTE`),
/// rounded up to a power of four: a crafted length inside the payload (of a string, a vector)
/// is refused before anything is allocated for it, whatever the digest says.
pub fn decode_payload<T: serde::de::DeserializeOwned>(
    payload: &[u8],
) -> Result<T, CheckpointError> {
    let claim = payload.len().saturating_mul(CLAIM_PER_PAYLOAD_BYTE);
    // bincode's limit is a constant of the configuration's type: one per rung.
    macro_rules! rungs {
        ($($bits:literal)*) => {
            $(
                if claim <= 1usize << $bits {
                    let config = bincode::config::standard().with_limit::<{ 1usize << $bits }>();
                    return finish(bincode::serde::decode_from_slice(payload, config), payload.len());
                }
            )*
        };
    }
    rungs!(16 18 20 22 24 26 28 30 32 34 36 38 40);
    Err(CheckpointError::PayloadTooLarge {
        bytes: payload.len(),
    })
}

/// The decoded state, if the decoder read all `len` bytes.
fn finish<T>(
    decoded: Result<(T, usize), bincode::error::DecodeError>,
    len: usize,
) -> Result<T, CheckpointError> {
    match decoded {
        Ok((state, used)) if used == len => Ok(state),
        Ok((_, used)) => Err(CheckpointError::Payload(format!(
            "{} bytes after the state",
            len - used
        ))),
        Err(e) => Err(CheckpointError::Payload(e.to_string())),
    }
}

/// The state file's bytes: header, payload, digest.
pub fn encode(header: &StateHeader, payload: &[u8]) -> Vec<u8> {
    let version = header.program_version.as_bytes();
    let mut out = Vec::with_capacity(64 + version.len() + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&header.role.to_le_bytes());
    out.extend_from_slice(&header.coupling_step.to_le_bytes());
    out.extend_from_slice(&header.config_digest.to_le_bytes());
    out.extend_from_slice(&header.packing_digest.to_le_bytes());
    out.extend_from_slice(&header.protocol_version.to_le_bytes());
    out.extend_from_slice(&header.build_id.to_le_bytes());
    out.extend_from_slice(&(version.len() as u32).to_le_bytes());
    out.extend_from_slice(version);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let d = digest(&out);
    out.extend_from_slice(&d.to_le_bytes());
    out
}

/// Reads little-endian fields off the front of a byte slice, naming a cut file.
struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self.at.saturating_add(n);
        let field = self
            .bytes
            .get(self.at..end)
            .ok_or(CheckpointError::Truncated {
                found: self.bytes.len(),
                needed: end,
            })?;
        self.at = end;
        Ok(field)
    }

    fn u32(&mut self) -> Result<u32, CheckpointError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Result<u64, CheckpointError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
}

/// Checks and splits a state file: its header and its payload. Refuses, in this order, a
/// missing magic, another format version, a cut file, trailing bytes, a digest mismatch.
pub fn decode(bytes: &[u8]) -> Result<(StateHeader, Vec<u8>), CheckpointError> {
    let mut f = Fields { bytes, at: 0 };
    if bytes.len() < MAGIC.len() || f.take(MAGIC.len())? != MAGIC {
        return Err(CheckpointError::NotACheckpoint);
    }
    let format = f.u32()?;
    if format != FORMAT_VERSION {
        return Err(CheckpointError::FormatVersion {
            found: format,
            supported: FORMAT_VERSION,
        });
    }
    let role = f.u32()?;
    let coupling_step = f.u64()?;
    let config_digest = f.u64()?;
    let packing_digest = f.u64()?;
    let protocol_version = f.u32()?;
    let build_id = f.u64()?;
    let version_len = f.u32()? as usize;
    if version_len > MAX_VERSION_LEN {
        return Err(CheckpointError::BadVersionText);
    }
    let version = f.take(version_len)?;
    let payload_len = usize::try_from(f.u64()?).unwrap_or(usize::MAX);
    let payload = f.take(payload_len)?;
    let content_end = f.at;
    let stored = f.u64()?;
    if f.at != bytes.len() {
        return Err(CheckpointError::TrailingBytes {
            extra: bytes.len() - f.at,
        });
    }
    let computed = digest(&bytes[..content_end]);
    if stored != computed {
        return Err(CheckpointError::Corrupted { stored, computed });
    }
    let program_version = std::str::from_utf8(version)
        .map_err(|_| CheckpointError::BadVersionText)?
        .to_string();
    Ok((
        StateHeader {
            role,
            coupling_step,
            config_digest,
            packing_digest,
            protocol_version,
            program_version,
            build_id,
        },
        payload.to_vec(),
    ))
}

/// Writes a state file so that it is either absent or complete and on disk: a temporary file
/// beside `path`, fsync, rename, fsync of the directory.
pub fn write(path: &Path, header: &StateHeader, payload: &[u8]) -> Result<(), CheckpointError> {
    write_durable(path, &encode(header, payload)).map_err(CheckpointError::io(path))
}

/// Reads and checks a state file ([`decode`]).
pub fn read(path: &Path) -> Result<(StateHeader, Vec<u8>), CheckpointError> {
    let bytes = std::fs::read(path).map_err(CheckpointError::io(path))?;
    decode(&bytes)
}

/// `bytes` to `path` through `<path>.tmp`, synced before and after the rename.
pub fn write_durable(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// fsync of a directory, so that a rename in it survives a crash of the machine.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    std::fs::File::open(dir)?.sync_all()
}

/// The name of the state file a peer writes into its work directory for a checkpoint after
/// `coupling_step` completed steps: `checkpoint_<step:09>.state`.
pub fn peer_file_name(coupling_step: u64) -> String {
    format!("checkpoint_{coupling_step:09}.state")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_single_byte_change_and_every_cut_is_refused() {
        let header = StateHeader::new(1, 7, 11, 13);
        let bytes = encode(&header, &[1, 2, 3, 4, 5]);
        for i in 0..bytes.len() {
            let mut bad = bytes.clone();
            bad[i] ^= 0x40;
            assert!(decode(&bad).is_err(), "flip at {i} accepted");
            assert!(decode(&bytes[..i]).is_err(), "cut at {i} accepted");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            decode(&longer),
            Err(CheckpointError::TrailingBytes { extra: 1 })
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 3]),
            Err(CheckpointError::Truncated { .. })
        ));
        // A byte of the payload (the 5 bytes before the 8 of the digest).
        let mut flipped = bytes.clone();
        let inside = bytes.len() - 10;
        flipped[inside] ^= 1;
        assert!(matches!(
            decode(&flipped),
            Err(CheckpointError::Corrupted { .. })
        ));
    }

    #[test]
    fn header_checks_name_the_field() {
        let h = StateHeader::new(2, 5, 1, 2);
        assert!(h.check(2, 5, 1, 2).is_ok());
        let err = h.check(2, 5, 9, 2).unwrap_err();
        assert!(matches!(
            err,
            CheckpointError::Field {
                field: "config digest",
                ..
            }
        ));
        let old = StateHeader {
            program_version: "drysim 0.0.9".into(),
            ..h.clone()
        };
        assert!(matches!(
            old.check(2, 5, 1, 2),
            Err(CheckpointError::OtherVersion { .. })
        ));
        // Another executable of this version: the build id differs.
        assert!(h.check_build().is_ok());
        assert_ne!(own_build_id(), 0, "the test binary is readable");
        let other = StateHeader {
            build_id: h.build_id ^ 1,
            ..h
        };
        assert!(matches!(
            other.check_build(),
            Err(CheckpointError::OtherBuild { .. })
        ));
    }

    #[test]
    fn payloads_round_trip_and_crafted_lengths_allocate_nothing() {
        let state = (
            String::from("drysim"),
            vec![1.5f64, -0.0, f64::NAN],
            vec![Some(7u64), None],
        );
        let bytes = encode_payload(&state).unwrap();
        let back: (String, Vec<f64>, Vec<Option<u64>>) = decode_payload(&bytes).unwrap();
        assert_eq!(encode_payload(&back).unwrap(), bytes, "bit for bit");
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode_payload::<(String, Vec<f64>, Vec<Option<u64>>)>(&longer).is_err());
        // A string of 2^60 bytes announced in 10 bytes: refused by the limit, not allocated
        // (bincode's varint: 0xfd, then a u64).
        let mut crafted = vec![0xfd];
        crafted.extend_from_slice(&(1u64 << 60).to_le_bytes());
        crafted.push(b'x');
        assert!(matches!(
            decode_payload::<String>(&crafted),
            Err(CheckpointError::Payload(_))
        ));
    }
}
