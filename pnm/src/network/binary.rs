//! The binary network file: an 8-byte magic, a little-endian u32 format version, then the
//! [`PoreNetwork`] encoded by bincode 2 (standard configuration). Only this module knows the
//! encoding, so it can be swapped without touching callers.

use super::{NetworkError, PoreNetwork};
use std::io::{Read, Write};
use std::path::Path;

/// First bytes of every network file.
pub const MAGIC: &[u8; 8] = b"DRYSNET\0";
/// Format version; bump when [`PoreNetwork`] changes.
pub const FORMAT_VERSION: u32 = 1;

fn io_err(path: &Path, e: impl std::fmt::Display) -> NetworkError {
    NetworkError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Encodes the network into bytes (magic, version, payload).
pub fn to_bytes(net: &PoreNetwork) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(16 + net.pores.len() * 120 + net.throats.len() * 180);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bincode::serde::encode_into_std_write(net, &mut out, bincode::config::standard())
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes bytes written by [`to_bytes`].
pub fn from_bytes(bytes: &[u8]) -> Result<PoreNetwork, String> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err("missing magic".to_string());
    }
    let mut v = [0u8; 4];
    v.copy_from_slice(&bytes[8..12]);
    let version = u32::from_le_bytes(v);
    if version != FORMAT_VERSION {
        return Err(format!("format version {version}"));
    }
    let (net, used) = bincode::serde::decode_from_slice(&bytes[12..], bincode::config::standard())
        .map_err(|e| e.to_string())?;
    if used != bytes.len() - 12 {
        return Err(format!("{} trailing bytes", bytes.len() - 12 - used));
    }
    Ok(net)
}

/// Writes the network file.
pub fn write(net: &PoreNetwork, path: &Path) -> Result<(), NetworkError> {
    let bytes = to_bytes(net).map_err(|e| io_err(path, e))?;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| io_err(path, e))?);
    f.write_all(&bytes).map_err(|e| io_err(path, e))?;
    f.flush().map_err(|e| io_err(path, e))
}

/// Reads a network file, refusing other formats and versions.
pub fn read(path: &Path) -> Result<PoreNetwork, NetworkError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| io_err(path, e))?;
    from_bytes(&bytes).map_err(|reason| NetworkError::Format {
        path: path.display().to_string(),
        expected: format!("{:?} v{FORMAT_VERSION}", String::from_utf8_lossy(MAGIC)),
        reason,
    })
}
