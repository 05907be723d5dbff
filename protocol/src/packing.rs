//! The packing file: the spheres every process starts from.
//!
//! `packing.csv` is written by `dem-proc generate` and read by `pnm-proc`, `dem-proc` and any
//! replacement DEM. Format (SI metres, one sphere per row, ids `0..N` in order):
//!
//! ```text
//! id,x,y,z,radius
//! 0,0.00123,0.00045,0.0002,0.000364
//! ```
//!
//! Both peers hash the spheres they loaded with [`Packing::digest`] and announce it in the
//! handshake, so the orchestrator can prove they started from the same particles.
//!
//! ```
//! use protocol::packing::{Packing, Sphere};
//! let packing = Packing::new(vec![Sphere { centre: [0.0, 0.0, 0.0], radius: 1e-3 }]).unwrap();
//! let text = packing.to_csv();
//! let back = Packing::from_csv(&text).unwrap();
//! assert_eq!(back.digest(), packing.digest());
//! ```

use std::fmt::Write as _;
use std::path::Path;

/// The header line every packing file starts with.
pub const PACKING_CSV_HEADER: &str = "id,x,y,z,radius";

/// One sphere of the packing (SI metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre position.
    pub centre: [f64; 3],
    /// Radius, strictly positive.
    pub radius: f64,
}

/// Why a packing could not be read or built. Row numbers are 1-based file lines.
#[derive(Debug, thiserror::Error)]
pub enum PackingError {
    /// The file could not be read.
    #[error("cannot read packing file {path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file has no rows at all.
    #[error("packing file is empty (expected header `{PACKING_CSV_HEADER}`)")]
    Empty,
    /// The first line is not the expected header.
    #[error("packing header is `{found}`, expected `{PACKING_CSV_HEADER}`")]
    WrongHeader {
        /// The header that was found.
        found: String,
    },
    /// A row does not have five comma separated fields.
    #[error("packing row {row}: expected 5 fields `{PACKING_CSV_HEADER}`, found {found}")]
    WrongFieldCount {
        /// 1-based line number.
        row: usize,
        /// Number of fields found.
        found: usize,
    },
    /// A field is not a number.
    #[error("packing row {row}: field `{field}` = `{text}` is not a number")]
    NotANumber {
        /// 1-based line number.
        row: usize,
        /// Column name.
        field: &'static str,
        /// Offending text.
        text: String,
    },
    /// Ids must run 0, 1, 2, ... in file order (they index the force and position payloads).
    #[error("packing row {row}: id {found} out of order, expected {expected}")]
    IdOutOfOrder {
        /// 1-based line number.
        row: usize,
        /// Id that was expected.
        expected: usize,
        /// Id found.
        found: String,
    },
    /// A coordinate or radius is NaN or infinite.
    #[error("particle {id}: {field} is not finite ({value})")]
    NotFinite {
        /// Particle id.
        id: usize,
        /// Column name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// Radius zero or negative.
    #[error("particle {id}: radius {radius} must be > 0")]
    NonPositiveRadius {
        /// Particle id.
        id: usize,
        /// Offending radius.
        radius: f64,
    },
    /// No sphere after the header.
    #[error("packing has no spheres")]
    NoSpheres,
}

/// An ordered set of spheres; the index of a sphere is its particle id.
#[derive(Clone, Debug, PartialEq)]
pub struct Packing {
    spheres: Vec<Sphere>,
}

impl Packing {
    /// Builds a packing after checking every sphere is finite with a positive radius.
    pub fn new(spheres: Vec<Sphere>) -> Result<Self, PackingError> {
        if spheres.is_empty() {
            return Err(PackingError::NoSpheres);
        }
        for (id, s) in spheres.iter().enumerate() {
            for (field, value) in ["x", "y", "z"].into_iter().zip(s.centre) {
                if !value.is_finite() {
                    return Err(PackingError::NotFinite { id, field, value });
                }
            }
            if !s.radius.is_finite() {
                return Err(PackingError::NotFinite {
                    id,
                    field: "radius",
                    value: s.radius,
                });
            }
            if s.radius <= 0.0 {
                return Err(PackingError::NonPositiveRadius {
                    id,
                    radius: s.radius,
                });
            }
        }
        Ok(Self { spheres })
    }

    /// The spheres, indexed by particle id.
    pub fn spheres(&self) -> &[Sphere] {
        &self.spheres
    }

    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.spheres.len()
    }

    /// Always false: a packing has at least one sphere.
    pub fn is_empty(&self) -> bool {
        self.spheres.is_empty()
    }

    /// Axis-aligned extents of the spheres: (min(x - r), max(x + r)) per axis.
    pub fn extents(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for s in &self.spheres {
            for k in 0..3 {
                lo[k] = lo[k].min(s.centre[k] - s.radius);
                hi[k] = hi[k].max(s.centre[k] + s.radius);
            }
        }
        (lo, hi)
    }

    /// FNV-1a 64-bit hash over, for each sphere in id order, the little-endian IEEE-754 bytes of
    /// x, y, z, radius. Trivial to reproduce in any language (see PROTOCOL.md).
    pub fn digest(&self) -> u64 {
        let mut hash = FNV_OFFSET;
        for s in &self.spheres {
            for v in [s.centre[0], s.centre[1], s.centre[2], s.radius] {
                for byte in v.to_le_bytes() {
                    hash ^= u64::from(byte);
                    hash = hash.wrapping_mul(FNV_PRIME);
                }
            }
        }
        hash
    }

    /// Parses the CSV text of a packing file.
    pub fn from_csv(text: &str) -> Result<Self, PackingError> {
        let mut lines = text.lines().enumerate();
        let header = loop {
            match lines.next() {
                None => return Err(PackingError::Empty),
                Some((_, l)) if l.trim().is_empty() => continue,
                Some((_, l)) => break l.trim(),
            }
        };
        if header != PACKING_CSV_HEADER {
            return Err(PackingError::WrongHeader {
                found: header.to_string(),
            });
        }
        const FIELDS: [&str; 5] = ["id", "x", "y", "z", "radius"];
        let mut spheres = Vec::new();
        for (index, line) in lines {
            let row = index + 1;
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != FIELDS.len() {
                return Err(PackingError::WrongFieldCount {
                    row,
                    found: fields.len(),
                });
            }
            let expected = spheres.len();
            if fields[0].parse::<usize>().ok() != Some(expected) {
                return Err(PackingError::IdOutOfOrder {
                    row,
                    expected,
                    found: fields[0].to_string(),
                });
            }
            let mut values = [0.0; 4];
            for (k, value) in values.iter_mut().enumerate() {
                *value = fields[k + 1]
                    .parse::<f64>()
                    .map_err(|_| PackingError::NotANumber {
                        row,
                        field: FIELDS[k + 1],
                        text: fields[k + 1].to_string(),
                    })?;
            }
            spheres.push(Sphere {
                centre: [values[0], values[1], values[2]],
                radius: values[3],
            });
        }
        Self::new(spheres)
    }

    /// Reads and validates a packing file.
    pub fn read(path: &Path) -> Result<Self, PackingError> {
        let text = std::fs::read_to_string(path).map_err(|source| PackingError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_csv(&text)
    }

    /// The CSV text; floats use Rust's shortest round-trip form, so reading it back is exact
    /// and the same packing always gives the same bytes.
    pub fn to_csv(&self) -> String {
        let mut out = String::with_capacity(self.spheres.len() * 64 + 16);
        out.push_str(PACKING_CSV_HEADER);
        out.push('\n');
        for (id, s) in self.spheres.iter().enumerate() {
            // Writing to a String cannot fail.
            let _ = writeln!(
                out,
                "{id},{:?},{:?},{:?},{:?}",
                s.centre[0], s.centre[1], s.centre[2], s.radius
            );
        }
        out
    }

    /// Writes the CSV file.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, self.to_csv())
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn one(r: f64) -> Sphere {
        Sphere {
            centre: [1e-3, 2e-3, 3e-3],
            radius: r,
        }
    }

    #[test]
    fn rejects_bad_rows_by_number() {
        assert!(matches!(Packing::from_csv(""), Err(PackingError::Empty)));
        assert!(matches!(
            Packing::from_csv("a,b\n"),
            Err(PackingError::WrongHeader { .. })
        ));
        let err = Packing::from_csv("id,x,y,z,radius\n0,0,0,0,1\n1,0,0,NaN,1\n");
        assert!(matches!(err, Err(PackingError::NotFinite { id: 1, .. })));
        let err = Packing::from_csv("id,x,y,z,radius\n0,0,0,0,1\n1,0,0,0,-1\n");
        assert!(matches!(
            err,
            Err(PackingError::NonPositiveRadius { id: 1, .. })
        ));
        let err = Packing::from_csv("id,x,y,z,radius\n0,0,0,0,1\n1,0,x,0,1\n");
        assert!(matches!(
            err,
            Err(PackingError::NotANumber {
                row: 3,
                field: "y",
                ..
            })
        ));
        let err = Packing::from_csv("id,x,y,z,radius\n1,0,0,0,1\n");
        assert!(matches!(
            err,
            Err(PackingError::IdOutOfOrder { row: 2, .. })
        ));
        assert!(matches!(
            Packing::from_csv("id,x,y,z,radius\n"),
            Err(PackingError::NoSpheres)
        ));
    }

    #[test]
    fn digest_sees_every_bit() {
        let a = Packing::new(vec![one(1e-3)]).unwrap();
        let b = Packing::new(vec![one(f64::from_bits(1e-3f64.to_bits() + 1))]).unwrap();
        assert_ne!(a.digest(), b.digest());
    }

    proptest! {
        #[test]
        fn csv_round_trip_is_exact(
            raw in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, 1e-6f64..1.0), 1..50)
        ) {
            let spheres: Vec<Sphere> = raw.iter()
                .map(|&(x, y, z, r)| Sphere { centre: [x, y, z], radius: r })
                .collect();
            let p = Packing::new(spheres).unwrap();
            let back = Packing::from_csv(&p.to_csv()).unwrap();
            prop_assert_eq!(&back, &p);
            prop_assert_eq!(back.digest(), p.digest());
        }
    }
}
