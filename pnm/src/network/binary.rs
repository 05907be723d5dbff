//! The binary network file: an 8-byte magic, a little-endian u32 format version, then the
//! [`PoreNetwork`] encoded by bincode 2 (standard configuration). Only this module knows the
//! encoding, so it can be swapped without touching callers.
//!
//! `PartWriter` writes the same bytes part by part (the pores, the throats, then the other
//! fields), for a build that never holds the whole network (`network::stream`); a test checks
//! that its file equals [`to_bytes`] of the network.

use super::consistency::{self, Inconsistency};
use super::{EntryRadiusCounts, NetworkError, NetworkSphere, PoreNetwork};
use serde::Serialize;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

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

/// The items encoded one after another: the body of a bincode sequence of them (its length is
/// written by [`PartWriter::length`]).
pub(crate) fn encode_items<T: Serialize>(
    items: &[T],
) -> Result<Vec<u8>, bincode::error::EncodeError> {
    let mut out = Vec::with_capacity(std::mem::size_of_val(items));
    for item in items {
        bincode::serde::encode_into_std_write(item, &mut out, bincode::config::standard())?;
    }
    Ok(out)
}

/// The fields of [`PoreNetwork`] after `pores` and `throats`, in its order (bincode encodes a
/// struct as its fields one after another, a slice as a `Vec`).
#[derive(Serialize)]
pub(crate) struct Tail<'a> {
    pub spheres: &'a [NetworkSphere],
    pub main_sphere_count: u32,
    pub box_min: [f64; 3],
    pub box_max: [f64; 3],
    pub aggregate_bottom: f64,
    pub aggregate_height: f64,
    pub boundary_layer_thickness: f64,
    pub hidden_spheres: &'a [u32],
    pub min_throat_length: f64,
    pub floored_lengths: u64,
    pub degenerate_cells: u64,
    pub entry_radius_counts: EntryRadiusCounts,
}

/// Bytes of [`PartWriter`]'s buffer: what one `write` system call takes. Small, near the 8 KiB
/// of `std::io::BufWriter`'s default: at 1e6 spheres, handing each round's encoded chunk (8 MB)
/// to one `write` put 40 % of the command's perf samples into the kernel's copy into the page
/// cache (2.4 % with small writes) and 12.0 s of system time against 8.1 s with these sizes.
const WRITE_BUFFER: usize = 64 << 10;
/// Largest piece handed to the buffer at once (smaller than it, so every piece is buffered).
const WRITE_PIECE: usize = 16 << 10;

/// A network file written part by part: [`PartWriter::create`] (magic and version), the pores'
/// [`PartWriter::length`] and encoded items, the throats' likewise, then [`PartWriter::finish`]
/// with the [`Tail`]. The bytes go to `<path>.part`, renamed to `path` at the end, so a build
/// that fails leaves an earlier file in place.
pub(crate) struct PartWriter {
    file: std::io::BufWriter<std::fs::File>,
    part: PathBuf,
    path: PathBuf,
}

impl PartWriter {
    /// Starts the file: magic and version.
    pub(crate) fn create(path: &Path) -> Result<Self, NetworkError> {
        let mut part = path.as_os_str().to_owned();
        part.push(".part");
        let part = PathBuf::from(part);
        let file = std::fs::File::create(&part).map_err(|source| NetworkError::Io {
            path: part.clone(),
            source,
        })?;
        let mut w = PartWriter {
            file: std::io::BufWriter::with_capacity(WRITE_BUFFER, file),
            part,
            path: path.to_path_buf(),
        };
        w.bytes(MAGIC)?;
        w.bytes(&FORMAT_VERSION.to_le_bytes())?;
        Ok(w)
    }

    /// The length of the sequence whose items follow.
    pub(crate) fn length(&mut self, n: usize) -> Result<(), NetworkError> {
        let mut bytes = Vec::with_capacity(9);
        bincode::serde::encode_into_std_write(n as u64, &mut bytes, bincode::config::standard())
            .map_err(NetworkError::Encode)?;
        self.bytes(&bytes)
    }

    /// Bytes already encoded (by [`encode_items`]), through the buffer in pieces of at most
    /// [`WRITE_PIECE`] bytes.
    pub(crate) fn bytes(&mut self, bytes: &[u8]) -> Result<(), NetworkError> {
        for piece in bytes.chunks(WRITE_PIECE) {
            self.file
                .write_all(piece)
                .map_err(|source| NetworkError::Io {
                    path: self.part.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Writes the remaining fields and puts the file in place.
    pub(crate) fn finish(mut self, tail: &Tail) -> Result<(), NetworkError> {
        bincode::serde::encode_into_std_write(tail, &mut self.file, bincode::config::standard())
            .map_err(NetworkError::Encode)?;
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| NetworkError::Io { path, source }
        };
        self.file.flush().map_err(io(&self.part))?;
        drop(self.file);
        std::fs::rename(&self.part, &self.path).map_err(io(&self.path))
    }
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
