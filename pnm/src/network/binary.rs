//! The binary network file: an 8-byte magic, a little-endian u32 format version, then the
//! [`PoreNetwork`] encoded by bincode 2 (standard configuration). Only this module knows the
//! encoding, so it can be swapped without touching callers.
//!
//! `PartWriter` writes the same bytes part by part (the pores, the throats, then the other
//! fields), for a build that never holds the whole network (`network::stream`); a test checks
//! that its file equals [`to_bytes`] of the network.

use super::consistency::{self, Inconsistency};
use super::direct_file::SequentialFile;
use super::{EntryRadiusCounts, NetworkError, NetworkSphere, Pore, PoreNetwork, Region, Throat};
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

/// An item of the network's sequences with a hand-written encoder: the bytes bincode's serde
/// encoding gives it (standard configuration: integers as varints, `u8` and `bool` as one byte,
/// `f64` as 8 little-endian bytes, a unit enum variant as the varint of its index; tested
/// against bincode), without serde's per-field calls, which took ~10 % of the streamed build's
/// CPU at 1e6 spheres.
pub(crate) trait Item {
    /// Bytes the encoding of one item takes at most.
    const MAX_BYTES: usize;
    /// Appends the encoding to `out`.
    fn encode(&self, out: &mut Put<'_>);
}

/// Bytes of [`Put`]'s buffer: the largest [`Item::MAX_BYTES`].
const ITEM_BUFFER: usize = 136;

/// Writes the standard configuration's primitives into one item's window of the output (a
/// fixed-size window and a cursor: cheaper than a vector push per field, and than a stack
/// buffer copied out per item, whose small copies took ~0.5 s of CPU at 1e6 spheres).
pub(crate) struct Put<'a> {
    buf: &'a mut [u8; ITEM_BUFFER],
    at: usize,
}

impl Put<'_> {
    #[inline(always)]
    fn byte(&mut self, b: u8) {
        self.buf[self.at] = b;
        self.at += 1;
    }
    #[inline(always)]
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    /// bincode's varint: one byte up to 250, else a marker (251: u16, 252: u32) and the
    /// little-endian value.
    #[inline(always)]
    fn u32(&mut self, v: u32) {
        if v <= 250 {
            self.byte(v as u8);
        } else if v <= u32::from(u16::MAX) {
            self.byte(251);
            self.bytes(&(v as u16).to_le_bytes());
        } else {
            self.byte(252);
            self.bytes(&v.to_le_bytes());
        }
    }
    #[inline(always)]
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_le_bytes());
    }
    #[inline(always)]
    fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
}

impl Item for Pore {
    // 5 f64, 3 single bytes (walls, region, ambient), 8 varints of at most 5 bytes.
    const MAX_BYTES: usize = 5 * 8 + 3 + 8 * 5;
    #[inline]
    fn encode(&self, p: &mut Put<'_>) {
        p.f64s(&self.position);
        p.f64(self.cell_volume);
        p.f64(self.void_volume);
        p.byte(self.walls);
        // Region is a unit enum: the varint of its variant index (0 or 1: one byte).
        p.byte(match self.region {
            Region::Main => 0,
            Region::BoundaryLayer => 1,
        });
        p.byte(u8::from(self.ambient));
        for v in self.vertices {
            p.u32(v.raw());
        }
        for t in self.throats {
            p.u32(t.map_or(u32::MAX, |t| t.index() as u32));
        }
    }
}

impl Item for Throat {
    // 13 f64, walls, 5 varints of at most 5 bytes.
    const MAX_BYTES: usize = 13 * 8 + 1 + 5 * 5;
    #[inline]
    fn encode(&self, p: &mut Put<'_>) {
        p.u32(self.pores[0]);
        p.u32(self.pores[1]);
        p.byte(self.walls);
        p.f64(self.entry_radius);
        p.f64(self.facet_area);
        p.f64(self.void_area);
        p.f64(self.length);
        p.f64s(&self.normal);
        for v in self.spheres {
            p.u32(v.raw());
        }
        p.f64s(&self.cross_sections);
        p.f64s(&self.contact_lines);
    }
}

/// Appends the items encoded one after another to `out`: the body of a bincode sequence of
/// them (its length is written by [`PartWriter::length`]).
pub(crate) fn encode_items<T: Item>(items: &[T], out: &mut Vec<u8>) {
    const { assert!(T::MAX_BYTES <= ITEM_BUFFER) };
    let start = out.len();
    // Room for every item at its longest, and for the whole window of the last one.
    out.resize(start + items.len() * T::MAX_BYTES + ITEM_BUFFER, 0);
    let mut end = start;
    for item in items {
        let Some((buf, _)) = out[end..].split_first_chunk_mut::<ITEM_BUFFER>() else {
            unreachable!("the room resized above holds every window");
        };
        let mut put = Put { buf, at: 0 };
        item.encode(&mut put);
        end += put.at;
    }
    out.truncate(end);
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

/// A network file written part by part: [`PartWriter::create`] (magic and version), the pores'
/// [`PartWriter::length`] and encoded items, the throats' likewise, then [`PartWriter::finish`]
/// with the [`Tail`]. The bytes go to `<path>.part`, renamed to `path` at the end, so a build
/// that fails leaves an earlier file in place; they go past the page cache where the file
/// system allows it (`direct_file`: the kernel's copy into the page cache was the largest
/// and least steady cost of the streamed build at 1e6 spheres).
pub(crate) struct PartWriter {
    file: SequentialFile,
    part: PathBuf,
    path: PathBuf,
}

impl PartWriter {
    /// Starts the file: magic and version.
    pub(crate) fn create(path: &Path) -> Result<Self, NetworkError> {
        let mut part = path.as_os_str().to_owned();
        part.push(".part");
        let part = PathBuf::from(part);
        let file = SequentialFile::create(&part, true).map_err(|source| NetworkError::Io {
            path: part.clone(),
            source,
        })?;
        let mut w = PartWriter {
            file,
            part,
            path: path.to_path_buf(),
        };
        w.bytes(MAGIC)?;
        w.bytes(&FORMAT_VERSION.to_le_bytes())?;
        Ok(w)
    }

    /// The length of the sequence whose items follow.
    pub(crate) fn length(&mut self, n: usize) -> Result<(), NetworkError> {
        let bytes = bincode::serde::encode_to_vec(n as u64, bincode::config::standard())
            .map_err(NetworkError::Encode)?;
        self.bytes(&bytes)
    }

    /// Bytes already encoded (by [`encode_items`]).
    pub(crate) fn bytes(&mut self, bytes: &[u8]) -> Result<(), NetworkError> {
        self.file.write(bytes).map_err(|source| NetworkError::Io {
            path: self.part.clone(),
            source,
        })
    }

    /// Writes the remaining fields and puts the file in place.
    pub(crate) fn finish(mut self, tail: &Tail) -> Result<(), NetworkError> {
        let bytes = bincode::serde::encode_to_vec(tail, bincode::config::standard())
            .map_err(NetworkError::Encode)?;
        self.bytes(&bytes)?;
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| NetworkError::Io { path, source }
        };
        self.file.finish().map_err(io(&self.part))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::{ThroatId, VertexId, Wall};
    use proptest::prelude::*;

    fn bincode_serde<T: Serialize>(x: &T) -> Vec<u8> {
        bincode::serde::encode_to_vec(x, bincode::config::standard()).unwrap()
    }

    /// Ids around every varint boundary (250/251, u16::MAX, u32) and anywhere.
    fn id() -> impl Strategy<Value = u32> {
        prop_oneof![
            0u32..300,
            65_000u32..66_000,
            prop::sample::select(vec![250, 251, 65_535, 65_536, u32::MAX - 7]),
            any::<u32>(),
        ]
    }

    fn vertex() -> impl Strategy<Value = VertexId> {
        prop_oneof![
            id().prop_map(|i| VertexId::sphere(i.min(VertexId::FIRST_WALL - 1))),
            (0usize..6).prop_map(|w| VertexId::wall(Wall::ALL[w])),
        ]
    }

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![any::<f64>(), -1.0f64..1.0, Just(0.0), Just(-0.0)]
    }

    fn pore() -> impl Strategy<Value = Pore> {
        (
            prop::array::uniform5(number()),
            any::<u8>(),
            any::<bool>(),
            any::<bool>(),
            prop::array::uniform4(vertex()),
            prop::array::uniform4(prop_oneof![id(), Just(u32::MAX)]),
        )
            .prop_map(|(x, walls, bl, ambient, vertices, throats)| Pore {
                position: [x[0], x[1], x[2]],
                cell_volume: x[3],
                void_volume: x[4],
                walls,
                region: if bl {
                    Region::BoundaryLayer
                } else {
                    Region::Main
                },
                ambient,
                vertices,
                throats: throats.map(ThroatId::new),
            })
    }

    fn throat() -> impl Strategy<Value = Throat> {
        (
            prop::array::uniform2(id()),
            any::<u8>(),
            prop::array::uniform13(number()),
            prop::array::uniform3(vertex()),
        )
            .prop_map(|(pores, walls, x, spheres)| Throat {
                pores,
                walls,
                entry_radius: x[0],
                facet_area: x[1],
                void_area: x[2],
                length: x[3],
                normal: [x[4], x[5], x[6]],
                spheres,
                cross_sections: [x[7], x[8], x[9]],
                contact_lines: [x[10], x[11], x[12]],
            })
    }

    proptest! {
        /// The hand-written encoders give bincode's serde bytes, item by item and as a run
        /// appended to earlier bytes (the file `to_bytes` writes is also checked whole, in
        /// `stream`'s tests).
        #[test]
        fn item_encoding_is_bincode_serde(
            pores in prop::collection::vec(pore(), 0..8),
            throats in prop::collection::vec(throat(), 0..8),
        ) {
            let mut expected = vec![7u8];
            let mut out = vec![7u8];
            for p in &pores {
                expected.extend(bincode_serde(p));
            }
            encode_items(&pores, &mut out);
            for t in &throats {
                expected.extend(bincode_serde(t));
            }
            encode_items(&throats, &mut out);
            prop_assert_eq!(out, expected);
        }
    }
}
