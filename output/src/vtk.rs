//! A minimal writer of VTK XML PolyData (`.vtp`, ASCII) and of the `.pvd` series that lists
//! frames by time, the two formats ParaView opens directly, and the reader of the `.vtp` files
//! this writer produced (post-processing of a finished run: the rendered views of
//! `output::render`; not a general VTK reader).

use std::fmt::Write as _;
use std::path::Path;

/// One named data array: `components` values per point or per cell.
#[derive(Clone, Debug, PartialEq)]
pub struct DataArray {
    /// Name shown in ParaView.
    pub name: String,
    /// Values per tuple (1 scalar, 3 vector).
    pub components: usize,
    /// `components` x tuples values.
    pub values: Vec<f64>,
}

impl DataArray {
    /// A scalar array.
    pub fn scalars(name: &str, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            components: 1,
            values,
        }
    }

    /// A vector array from `[x, y, z]` tuples.
    pub fn vectors(name: &str, values: &[[f64; 3]]) -> Self {
        Self {
            name: name.into(),
            components: 3,
            values: values.iter().flatten().copied().collect(),
        }
    }
}

/// Points, optionally drawn as vertices, and lines between them, with point and cell data.
/// Cells are the vertices (if any) followed by the lines, as VTK orders them.
///
/// ```
/// use output::{DataArray, PolyData};
/// let mut bonds = PolyData::new(vec![[0.0; 3], [1.0, 0.0, 0.0]]);
/// bonds.lines.push([0, 1]);
/// bonds.cell_data.push(DataArray::scalars("intact", vec![1.0]));
/// let xml = bonds.to_xml();
/// assert!(xml.contains("NumberOfLines=\"1\""));
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolyData {
    /// Point coordinates (m).
    pub points: Vec<[f64; 3]>,
    /// Draw every point as a vertex cell.
    pub vertices: bool,
    /// Line cells between two points.
    pub lines: Vec<[u64; 2]>,
    /// Arrays with one tuple per point.
    pub point_data: Vec<DataArray>,
    /// Arrays with one tuple per cell (vertices first, then lines).
    pub cell_data: Vec<DataArray>,
}

fn write_array(out: &mut String, array: &DataArray) {
    let _ = write!(
        out,
        "<DataArray type=\"Float64\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"ascii\">",
        array.name, array.components
    );
    for v in &array.values {
        let _ = write!(out, "{v:e} ");
    }
    out.push_str("</DataArray>\n");
}

fn write_ints(out: &mut String, name: &str, values: impl Iterator<Item = u64>) {
    let _ = write!(
        out,
        "<DataArray type=\"Int64\" Name=\"{name}\" format=\"ascii\">"
    );
    for v in values {
        let _ = write!(out, "{v} ");
    }
    out.push_str("</DataArray>\n");
}

impl PolyData {
    /// Points without cells.
    pub fn new(points: Vec<[f64; 3]>) -> Self {
        Self {
            points,
            ..Self::default()
        }
    }

    fn cell_count(&self) -> usize {
        self.lines.len() + if self.vertices { self.points.len() } else { 0 }
    }

    /// The document text.
    pub fn to_xml(&self) -> String {
        let n = self.points.len();
        let verts = if self.vertices { n } else { 0 };
        let mut out = String::with_capacity(64 * n + 64 * self.lines.len());
        out.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\">\n<PolyData>\n");
        let _ = writeln!(
            out,
            "<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{verts}\" NumberOfLines=\"{}\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">",
            self.lines.len()
        );
        out.push_str("<PointData>\n");
        for a in &self.point_data {
            write_array(&mut out, a);
        }
        out.push_str("</PointData>\n<CellData>\n");
        for a in &self.cell_data {
            write_array(&mut out, a);
        }
        out.push_str("</CellData>\n<Points>\n");
        write_array(&mut out, &DataArray::vectors("points", &self.points));
        out.push_str("</Points>\n");
        if verts > 0 {
            out.push_str("<Verts>\n");
            write_ints(&mut out, "connectivity", 0..n as u64);
            write_ints(&mut out, "offsets", 1..=n as u64);
            out.push_str("</Verts>\n");
        }
        if !self.lines.is_empty() {
            out.push_str("<Lines>\n");
            write_ints(
                &mut out,
                "connectivity",
                self.lines.iter().flatten().copied(),
            );
            write_ints(
                &mut out,
                "offsets",
                (1..=self.lines.len() as u64).map(|k| 2 * k),
            );
            out.push_str("</Lines>\n");
        }
        out.push_str("</Piece>\n</PolyData>\n</VTKFile>\n");
        out
    }

    /// Checks that every array has one tuple per point or cell and every line names points
    /// that exist; names the first array that does not.
    pub fn check(&self) -> Result<(), String> {
        let n = self.points.len();
        for (arrays, count, what) in [
            (&self.point_data, n, "point"),
            (&self.cell_data, self.cell_count(), "cell"),
        ] {
            for a in arrays {
                // Checked: a frame read back may claim any component count.
                if a.components == 0 || a.components.checked_mul(count) != Some(a.values.len()) {
                    return Err(format!(
                        "{what} array {:?} has {} values for {count} {what}s x {} components",
                        a.name,
                        a.values.len(),
                        a.components
                    ));
                }
            }
        }
        if let Some(l) = self.lines.iter().find(|l| l.iter().any(|&p| p >= n as u64)) {
            return Err(format!("line {l:?} names a point beyond {n}"));
        }
        Ok(())
    }

    /// Writes the file (via a temporary file and a rename, so a reader never sees half a
    /// frame), creating the directory if needed.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        self.check().map_err(std::io::Error::other)?;
        super::write_atomic(path, self.to_xml().as_bytes())
    }
}

/// Why a `.vtp` text is not one this module wrote.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// A tag or attribute the writer always emits is missing or malformed.
    #[error("not a drysim VTK PolyData file: {0}")]
    Structure(String),
    /// A value of a data array does not parse as a number.
    #[error("data array {name:?}: {value:?} is not a number")]
    Value {
        /// The array.
        name: String,
        /// The text.
        value: String,
    },
    /// The arrays do not match the points and cells ([`PolyData::check`]).
    #[error("{0}")]
    Inconsistent(String),
}

/// The text between `open` (inclusive of its end `>`) and `close` within `text`, and the rest.
fn section<'a>(text: &'a str, open: &str, close: &str) -> Result<(&'a str, &'a str), ReadError> {
    let start = text
        .find(open)
        .ok_or_else(|| ReadError::Structure(format!("no {open}")))?;
    let body = &text[start + open.len()..];
    let end = body
        .find(close)
        .ok_or_else(|| ReadError::Structure(format!("no {close}")))?;
    Ok((&body[..end], &body[end + close.len()..]))
}

/// The value of attribute `name` in the tag text `tag` (`<Element key="value" ...`, without the
/// closing `>`): the attributes are read in order, so a value that contains another key's
/// name is still that attribute's value.
fn attribute<'a>(tag: &'a str, name: &str) -> Result<&'a str, ReadError> {
    let malformed = || ReadError::Structure(format!("malformed attributes in {tag:?}"));
    // Skip the element name.
    let mut rest = tag
        .trim_start_matches('<')
        .trim_start_matches(|c: char| !c.is_ascii_whitespace());
    loop {
        rest = rest.trim_start();
        if rest.is_empty() {
            return Err(ReadError::Structure(format!("no {name} in {tag:?}")));
        }
        let (key, after) = rest.split_once("=\"").ok_or_else(malformed)?;
        let (value, after) = after.split_once('"').ok_or_else(malformed)?;
        if key.contains(|c: char| c.is_ascii_whitespace() || c == '"') {
            return Err(malformed());
        }
        if key == name {
            return Ok(value);
        }
        rest = after;
    }
}

/// Every `<DataArray ...>values</DataArray>` of `text`, in order.
fn arrays(mut text: &str) -> Result<Vec<DataArray>, ReadError> {
    let mut out = Vec::new();
    while let Some(start) = text.find("<DataArray") {
        let rest = &text[start..];
        let tag_end = rest
            .find('>')
            .ok_or_else(|| ReadError::Structure("unterminated <DataArray".into()))?;
        let tag = &rest[..tag_end];
        let name = attribute(tag, "Name")?.to_string();
        let components = match attribute(tag, "NumberOfComponents") {
            Ok(c) => c
                .parse()
                .map_err(|_| ReadError::Structure(format!("NumberOfComponents of {name:?}")))?,
            Err(_) => 1,
        };
        let (body, after) = section(rest, ">", "</DataArray>")?;
        let values = body
            .split_ascii_whitespace()
            .map(|v| {
                v.parse::<f64>().map_err(|_| ReadError::Value {
                    name: name.clone(),
                    value: v.to_string(),
                })
            })
            .collect::<Result<Vec<f64>, _>>()?;
        out.push(DataArray {
            name,
            components,
            values,
        });
        text = after;
    }
    Ok(out)
}

impl PolyData {
    /// Reads a `.vtp` text written by [`PolyData::to_xml`] (round trip: the same points, cells
    /// and arrays, every value bit for bit, since `{:e}` prints the shortest text that reads
    /// back to the same number).
    pub fn from_xml(text: &str) -> Result<Self, ReadError> {
        let (piece_tag, _) = section(text, "<Piece", ">")?;
        let verts: usize = attribute(piece_tag, "NumberOfVerts")?
            .parse()
            .map_err(|_| ReadError::Structure("NumberOfVerts".into()))?;
        let (point_data, _) = section(text, "<PointData>", "</PointData>")?;
        let (cell_data, _) = section(text, "<CellData>", "</CellData>")?;
        let (points, _) = section(text, "<Points>", "</Points>")?;
        let points = arrays(points)?
            .pop()
            .ok_or_else(|| ReadError::Structure("no point coordinates".into()))?;
        if points.components != 3 || points.values.len() % 3 != 0 {
            return Err(ReadError::Structure(
                "point coordinates are not triples".into(),
            ));
        }
        let mut data = Self {
            points: points
                .values
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
            vertices: verts > 0,
            lines: Vec::new(),
            point_data: arrays(point_data)?,
            cell_data: arrays(cell_data)?,
        };
        if let Ok((lines, _)) = section(text, "<Lines>", "</Lines>") {
            let connectivity = arrays(lines)?
                .into_iter()
                .find(|a| a.name == "connectivity")
                .ok_or_else(|| ReadError::Structure("lines without connectivity".into()))?;
            if connectivity.values.len() % 2 != 0 {
                return Err(ReadError::Structure("a line without two points".into()));
            }
            data.lines = connectivity
                .values
                .chunks_exact(2)
                .map(|c| [c[0] as u64, c[1] as u64])
                .collect();
        }
        data.check().map_err(ReadError::Inconsistent)?;
        Ok(data)
    }

    /// The point or cell array `name`, if there is one.
    pub fn array(&self, name: &str) -> Option<&DataArray> {
        self.point_data
            .iter()
            .chain(&self.cell_data)
            .find(|a| a.name == name)
    }
}

/// Writes a `.pvd` collection: one `(time, file relative to the .pvd)` per frame.
///
/// ```
/// let xml = output::PolyData::pvd(&[(0.0, "a.vtp".into()), (1.5, "b.vtp".into())]);
/// assert!(xml.contains("timestep=\"1.5\""));
/// ```
impl PolyData {
    /// The `.pvd` text for frames `(time in s, file)`.
    pub fn pvd(frames: &[(f64, String)]) -> String {
        let mut out = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n");
        for (t, file) in frames {
            let _ = writeln!(
                out,
                "<DataSet timestep=\"{t:?}\" part=\"0\" file=\"{file}\"/>"
            );
        }
        out.push_str("</Collection>\n</VTKFile>\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_must_match_the_points_and_cells() {
        let mut p = PolyData::new(vec![[0.0; 3]; 3]);
        p.vertices = true;
        p.lines.push([0, 2]);
        p.point_data.push(DataArray::scalars("r", vec![1.0; 3]));
        p.cell_data.push(DataArray::scalars("c", vec![0.0; 4]));
        assert!(p.check().is_ok());
        p.cell_data.push(DataArray::scalars("bad", vec![0.0; 3]));
        assert!(p.check().unwrap_err().contains("\"bad\""));
        p.cell_data.pop();
        p.lines.push([1, 3]);
        assert!(p.check().is_err());
    }

    /// What the writer writes the reader reads back, bit for bit; a cut or damaged text is
    /// refused with the problem named.
    #[test]
    fn a_written_frame_reads_back_the_same() {
        let mut p = PolyData::new(vec![[1.5e-4, -2.0, 3.0], [4.0, 5.0, 6.0 + 1e-12], [0.0; 3]]);
        p.vertices = true;
        p.lines = vec![[0, 1], [1, 2]];
        p.point_data = vec![
            DataArray::scalars("radius", vec![0.1, 0.2, 1.0 / 3.0]),
            DataArray::vectors("force", &[[1.0, 2.0, 3.0], [0.0; 3], [-1e-300, 5.0, 6.0]]),
        ];
        p.cell_data = vec![DataArray::scalars("broken", vec![0.0, 1.0, 0.0, 1.0, 0.0])];
        let xml = p.to_xml();
        assert_eq!(PolyData::from_xml(&xml).unwrap(), p);
        assert_eq!(p.array("broken").unwrap().values.len(), 5);
        let cut = &xml[..xml.len() / 2];
        assert!(PolyData::from_xml(cut).is_err());
        let bad = xml.replace("1.5e-4", "1.5q-4");
        assert!(matches!(
            PolyData::from_xml(&bad),
            Err(ReadError::Value { .. })
        ));
        // A name holding another attribute's key reads back as that name (fuzzing found the
        // reader taking the key inside the name for the attribute).
        let mut odd = p.clone();
        odd.cell_data[0].name = "broken NumberOfComponents=".into();
        assert_eq!(PolyData::from_xml(&odd.to_xml()).unwrap(), odd);
        // A component count whose product with the points overflows is refused, not a panic
        // (fuzzing).
        let huge = xml.replace(
            "Name=\"radius\" NumberOfComponents=\"1\"",
            "Name=\"radius\" NumberOfComponents=\"9223372036854775807\"",
        );
        assert!(matches!(
            PolyData::from_xml(&huge),
            Err(ReadError::Inconsistent(_))
        ));
    }

    #[test]
    fn xml_lists_every_value_and_offsets() {
        let mut p = PolyData::new(vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        p.lines.push([0, 1]);
        let xml = p.to_xml();
        assert!(xml.contains("1e0 2e0 3e0 4e0 5e0 6e0"));
        assert!(xml.contains("Name=\"offsets\" format=\"ascii\">2 </DataArray>"));
        assert!(!xml.contains("<Verts>"));
    }
}
