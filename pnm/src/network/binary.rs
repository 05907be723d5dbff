//! The binary network file: an 8-byte magic, a little-endian u32 format version, then the
//! [`PoreNetwork`] encoded by bincode 2 (standard configuration). Only this module knows the
//! encoding, so it can be swapped without touching callers.

use super::consistency::{self, Inconsistency};
use super::{NetworkError, PoreNetwork};
use std::io::{Read, Write};
use std::path::Path;

/// First bytes of every network file.
pub const MAGIC: &[u8; 8] = b"DRYSNET\0";
/// Format version; bump when [`PoreNetwork`] changes.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes before the payload: the magic and the version.
const HEADER_LEN: usize = MAGIC.len() + 4;

/// Why bytes are not a network of this format.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The file does not start with [`MAGIC`].
    #[error("missing magic")]
    MissingMagic,
    /// Another format version.
    #[error("format version {found}")]
    Version {
        /// The version in the file.
        found: u32,
    },
    /// The payload does not decode as a network (truncated, or not written by this format).
    #[error("undecodable payload (truncated or corrupted)")]
    Decode(#[source] bincode::error::DecodeError),
    /// Bytes after the network.
    #[error("{0} trailing bytes")]
    TrailingBytes(usize),
    /// The payload decodes, but its ids or numbers cannot be those of a network.
    #[error("inconsistent network")]
    Inconsistent(#[source] Inconsistency),
}

/// Encodes the network into bytes (magic, version, payload).
pub fn to_bytes(net: &PoreNetwork) -> Result<Vec<u8>, bincode::error::EncodeError> {
    let mut out = Vec::with_capacity(16 + net.pores.len() * 120 + net.throats.len() * 180);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bincode::serde::encode_into_std_write(net, &mut out, bincode::config::standard())?;
    Ok(out)
}

/// Decodes bytes written by [`to_bytes`], refusing a network whose structure is broken
/// ([`consistency::check`]).
pub fn from_bytes(bytes: &[u8]) -> Result<PoreNetwork, FormatError> {
    let Some((header, payload)) = bytes.split_at_checked(HEADER_LEN) else {
        return Err(FormatError::MissingMagic);
    };
    let (magic, version) = header.split_at(MAGIC.len());
    if magic != MAGIC {
        return Err(FormatError::MissingMagic);
    }
    let mut v = [0u8; 4];
    v.copy_from_slice(version);
    let found = u32::from_le_bytes(v);
    if found != FORMAT_VERSION {
        return Err(FormatError::Version { found });
    }
    let (net, used) = bincode::serde::decode_from_slice(payload, bincode::config::standard())
        .map_err(FormatError::Decode)?;
    if used != payload.len() {
        return Err(FormatError::TrailingBytes(payload.len() - used));
    }
    consistency::check(&net).map_err(FormatError::Inconsistent)?;
    Ok(net)
}

/// Writes the network file, encoding straight into the buffered file (the bytes of
/// [`to_bytes`] without holding a second copy of the network in memory: 2.3 GB at 1e6 spheres).
pub fn write(net: &PoreNetwork, path: &Path) -> Result<(), NetworkError> {
    let io = |source| NetworkError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    f.write_all(MAGIC).map_err(io)?;
    f.write_all(&FORMAT_VERSION.to_le_bytes()).map_err(io)?;
    bincode::serde::encode_into_std_write(net, &mut f, bincode::config::standard())
        .map_err(NetworkError::Encode)?;
    f.flush().map_err(io)
}

/// Reads a network file, refusing other formats and versions.
pub fn read(path: &Path) -> Result<PoreNetwork, NetworkError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| NetworkError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    from_bytes(&bytes).map_err(|source| NetworkError::Format {
        path: path.to_path_buf(),
        source,
    })
}
