//! CSV tables whose header and rows come from one row type.
//!
//! A row is a plain struct deriving [`serde::Serialize`]; its field names are the column names
//! and its field order the column order, so a header can never drift from the rows written
//! under it. Numbers are written as Rust's `{:?}` writes them: the shortest text that parses
//! back to the same `f64` (`0.1`, `2.5e-5`, `1.0`), so a file read back gives bit-identical
//! values. A table made by [`CsvTable::create`] flushes every row as it is written: a run that
//! stops keeps every completed row. An export written in one go ([`CsvTable::create_export`],
//! e.g. the million rows of `throats.csv`) is buffered and flushed by [`CsvTable::finish`]:
//! same bytes, without a write call per row. Fields are formatted straight into one reused
//! line, with no allocation per field.
//!
//! ```
//! #[derive(serde::Serialize, Default)]
//! struct Step { step: u64, time_s: f64, pore: Option<u32> }
//! let dir = std::env::temp_dir().join(format!("table-doc-{}", std::process::id()));
//! let path = dir.join("steps.csv");
//! let mut table = output::table::CsvTable::<Step>::create(&path).unwrap();
//! table.push(&Step { step: 1, time_s: 2.5e-5, pore: None }).unwrap();
//! table.push(&Step { step: 2, time_s: 0.1, pore: Some(7) }).unwrap();
//! let text = std::fs::read_to_string(&path).unwrap();
//! assert_eq!(text, "step,time_s,pore\n1,2.5e-5,\n2,0.1,7\n");
//! # std::fs::remove_dir_all(dir).unwrap();
//! ```

use serde::ser::{self, Impossible, Serialize};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::marker::PhantomData;
use std::path::Path;

/// Why a row could not be turned into CSV fields.
#[derive(Debug, thiserror::Error)]
pub enum RowError {
    /// The row type has a field CSV cannot hold (a nested struct, a sequence, a map).
    #[error("a CSV row holds numbers, text, booleans and options only, not {0}")]
    Unsupported(&'static str),
    /// A custom serialisation failed.
    #[error("{0}")]
    Custom(String),
}

impl ser::Error for RowError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self::Custom(msg.to_string())
    }
}

/// Why a table could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The table's file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The row type cannot be written as CSV (a programming error, caught by the tests).
    #[error("{path}: {source}")]
    Row {
        /// The table's file.
        path: String,
        /// What the row holds that CSV cannot.
        #[source]
        source: RowError,
    },
}

/// A CSV file with the header of `R`, written one row at a time (flushed per row, or buffered
/// for an export: module docs).
pub struct CsvTable<R> {
    path: String,
    out: BufWriter<File>,
    /// The line being written, reused from row to row.
    line: String,
    /// Flush after every row (`create`) or only at `finish` (`create_export`).
    flush_each_row: bool,
    /// Bytes written to the file so far, header included.
    written: u64,
    _row: PhantomData<fn(&R)>,
}

/// Buffer of an export table: large writes, few system calls.
const EXPORT_BUFFER_BYTES: usize = 1 << 20;

impl<R: Serialize + Default> CsvTable<R> {
    /// Creates (truncates) the file and writes the header, named by `R`'s fields; every row
    /// pushed is flushed to disk at once.
    pub fn create(path: &Path) -> Result<Self, TableError> {
        Self::open(path, true)
    }

    /// Like [`CsvTable::create`] for a table written in one go: rows are buffered, and
    /// [`CsvTable::finish`] flushes them (dropping the table unfinished flushes too, but cannot
    /// report a failure).
    pub fn create_export(path: &Path) -> Result<Self, TableError> {
        Self::open(path, false)
    }

    fn open(path: &Path, flush_each_row: bool) -> Result<Self, TableError> {
        let name = path.display().to_string();
        let io = |source| TableError::Io {
            path: name.clone(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let out = if flush_each_row {
            BufWriter::new(file)
        } else {
            BufWriter::with_capacity(EXPORT_BUFFER_BYTES, file)
        };
        let mut table = Self {
            out,
            path: name.clone(),
            line: String::new(),
            flush_each_row,
            written: 0,
            _row: PhantomData,
        };
        let header = header_of(&R::default()).map_err(|source| TableError::Row {
            path: name.clone(),
            source,
        })?;
        for (i, f) in header.iter().enumerate() {
            if i > 0 {
                table.line.push(',');
            }
            push_field(&mut table.line, f);
        }
        table.write_line()?;
        if !flush_each_row {
            // The header is on disk even if the export stops before its first flush.
            table.flush()?;
        }
        Ok(table)
    }
}

impl<R: Serialize> CsvTable<R> {
    /// Continues a table [`CsvTable::create`] wrote, cut back to its first `length` bytes
    /// (what [`CsvTable::bytes_written`] said at a checkpoint): the rows after are dropped,
    /// new rows follow, flushed one by one. Refuses a file shorter than `length`.
    pub fn reopen(path: &Path, length: u64) -> Result<Self, TableError> {
        let name = path.display().to_string();
        let io = |source| TableError::Io {
            path: name.clone(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io)?;
        let found = file.metadata().map_err(io)?.len();
        if found < length {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                format!("{found} bytes, the checkpoint needs {length}"),
            )));
        }
        file.set_len(length).map_err(io)?;
        let mut file = file;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(length)).map_err(io)?;
        Ok(Self {
            out: BufWriter::new(file),
            path: name,
            line: String::new(),
            flush_each_row: true,
            written: length,
            _row: PhantomData,
        })
    }

    /// Bytes written to the file so far, header included (its length once flushed).
    pub fn bytes_written(&self) -> u64 {
        self.written
    }

    /// Flushes and syncs the file to disk (before a checkpoint records its length).
    pub fn sync(&mut self) -> Result<(), TableError> {
        self.flush()?;
        self.out
            .get_ref()
            .sync_data()
            .map_err(|source| TableError::Io {
                path: self.path.clone(),
                source,
            })
    }

    /// Appends one row (flushed to disk unless the table is an export).
    pub fn push(&mut self, row: &R) -> Result<(), TableError> {
        self.line.clear();
        row.serialize(Record {
            sink: Sink::Line {
                line: &mut self.line,
                written: 0,
            },
        })
        .map_err(|source| TableError::Row {
            path: self.path.clone(),
            source,
        })?;
        self.write_line()
    }

    /// Flushes what is buffered and closes the table, reporting a failed write.
    pub fn finish(mut self) -> Result<(), TableError> {
        self.flush()
    }

    fn write_line(&mut self) -> Result<(), TableError> {
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|source| TableError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.written += self.line.len() as u64;
        self.line.clear();
        if self.flush_each_row {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TableError> {
        self.out.flush().map_err(|source| TableError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// The column names of a row type, in order.
pub fn header_of<R: Serialize>(row: &R) -> Result<Vec<String>, RowError> {
    let mut fields = Vec::new();
    row.serialize(Record {
        sink: Sink::Names(&mut fields),
    })?;
    Ok(fields)
}

/// The fields of one row as the table writes them (before CSV quoting).
pub fn fields_of<R: Serialize>(row: &R) -> Result<Vec<String>, RowError> {
    let mut fields = Vec::new();
    row.serialize(Record {
        sink: Sink::Values(&mut fields),
    })?;
    Ok(fields)
}

/// Appends `field`, quoted as RFC 4180 wants when it holds a comma, a quote or a line break.
fn push_field(line: &mut String, field: &str) {
    if field.contains([',', '"', '\n', '\r']) {
        line.push('"');
        line.push_str(&field.replace('"', "\"\""));
        line.push('"');
    } else {
        line.push_str(field);
    }
}

/// Serialises a flat struct into its field names, its field values, or one CSV line.
struct Record<'a> {
    sink: Sink<'a>,
}

/// Where [`Record`] puts what it serialises.
enum Sink<'a> {
    /// The field names.
    Names(&'a mut Vec<String>),
    /// The field values as text, unquoted.
    Values(&'a mut Vec<String>),
    /// One CSV line (quoted where needed), without its line break; `written` fields so far.
    Line {
        line: &'a mut String,
        written: usize,
    },
}

/// Serialises one field value as text onto `out`, quoted as CSV wants when `quote` is set.
struct Value<'a> {
    out: &'a mut String,
    quote: bool,
}

impl Value<'_> {
    fn text(self, v: &str) -> Result<(), RowError> {
        if self.quote {
            push_field(self.out, v);
        } else {
            self.out.push_str(v);
        }
        Ok(())
    }

    fn display(self, v: impl std::fmt::Display) -> Result<(), RowError> {
        write!(self.out, "{v}").map_err(|e| RowError::Custom(e.to_string()))
    }
}

impl ser::Serializer for Value<'_> {
    type Ok = ();
    type Error = RowError;
    type SerializeSeq = Impossible<(), RowError>;
    type SerializeTuple = Impossible<(), RowError>;
    type SerializeTupleStruct = Impossible<(), RowError>;
    type SerializeTupleVariant = Impossible<(), RowError>;
    type SerializeMap = Impossible<(), RowError>;
    type SerializeStruct = Impossible<(), RowError>;
    type SerializeStructVariant = Impossible<(), RowError>;

    fn serialize_bool(self, v: bool) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_i8(self, v: i8) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_i16(self, v: i16) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_i32(self, v: i32) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_i64(self, v: i64) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_u8(self, v: u8) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_u16(self, v: u16) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_u32(self, v: u32) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_u64(self, v: u64) -> Result<(), RowError> {
        self.display(v)
    }
    fn serialize_f32(self, v: f32) -> Result<(), RowError> {
        write!(self.out, "{v:?}").map_err(|e| RowError::Custom(e.to_string()))
    }
    // `{:?}`: shortest round-trip text, with an exponent below 1e-4 (as every drysim table
    // has always been written).
    fn serialize_f64(self, v: f64) -> Result<(), RowError> {
        write!(self.out, "{v:?}").map_err(|e| RowError::Custom(e.to_string()))
    }
    fn serialize_char(self, v: char) -> Result<(), RowError> {
        self.text(v.encode_utf8(&mut [0; 4]))
    }
    fn serialize_str(self, v: &str) -> Result<(), RowError> {
        self.text(v)
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<(), RowError> {
        Err(RowError::Unsupported("bytes"))
    }
    fn serialize_none(self) -> Result<(), RowError> {
        Ok(())
    }
    fn serialize_some<T: ?Sized + Serialize>(self, value: &T) -> Result<(), RowError> {
        value.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), RowError> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), RowError> {
        Ok(())
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
    ) -> Result<(), RowError> {
        self.text(variant)
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<(), RowError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), RowError> {
        Err(RowError::Unsupported("an enum variant with data"))
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, RowError> {
        Err(RowError::Unsupported("a sequence"))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, RowError> {
        Err(RowError::Unsupported("a tuple"))
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, RowError> {
        Err(RowError::Unsupported("a tuple struct"))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, RowError> {
        Err(RowError::Unsupported("an enum variant with data"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, RowError> {
        Err(RowError::Unsupported("a map"))
    }
    fn serialize_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStruct, RowError> {
        Err(RowError::Unsupported("a nested struct"))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, RowError> {
        Err(RowError::Unsupported("an enum variant with data"))
    }
}

impl ser::SerializeStruct for Record<'_> {
    type Ok = ();
    type Error = RowError;

    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), RowError> {
        match &mut self.sink {
            Sink::Names(names) => names.push(key.to_string()),
            Sink::Values(values) => {
                let mut text = String::new();
                value.serialize(Value {
                    out: &mut text,
                    quote: false,
                })?;
                values.push(text);
            }
            Sink::Line { line, written } => {
                if *written > 0 {
                    line.push(',');
                }
                *written += 1;
                value.serialize(Value {
                    out: line,
                    quote: true,
                })?;
            }
        }
        Ok(())
    }

    fn end(self) -> Result<(), RowError> {
        Ok(())
    }
}

impl<'a> ser::Serializer for Record<'a> {
    type Ok = ();
    type Error = RowError;
    type SerializeSeq = Impossible<(), RowError>;
    type SerializeTuple = Impossible<(), RowError>;
    type SerializeTupleStruct = Impossible<(), RowError>;
    type SerializeTupleVariant = Impossible<(), RowError>;
    type SerializeMap = Impossible<(), RowError>;
    type SerializeStruct = Record<'a>;
    type SerializeStructVariant = Impossible<(), RowError>;

    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Record<'a>, RowError> {
        Ok(self)
    }

    fn serialize_bool(self, _: bool) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_i8(self, _: i8) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_i16(self, _: i16) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_i32(self, _: i32) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_i64(self, _: i64) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_u8(self, _: u8) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_u16(self, _: u16) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_u32(self, _: u32) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_u64(self, _: u64) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_f32(self, _: f32) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_f64(self, _: f64) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_char(self, _: char) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_str(self, _: &str) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<(), RowError> {
        Err(RowError::Unsupported("bytes"))
    }
    fn serialize_none(self) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_unit(self) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<(), RowError> {
        Err(RowError::Unsupported("a bare value as a row"))
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<(), RowError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), RowError> {
        Err(RowError::Unsupported("an enum as a row"))
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, RowError> {
        Err(RowError::Unsupported("a sequence"))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, RowError> {
        Err(RowError::Unsupported("a tuple"))
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, RowError> {
        Err(RowError::Unsupported("a tuple struct"))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, RowError> {
        Err(RowError::Unsupported("an enum as a row"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, RowError> {
        Err(RowError::Unsupported("a map"))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, RowError> {
        Err(RowError::Unsupported("an enum as a row"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize, Default, serde::Deserialize, Debug, PartialEq)]
    struct Row {
        id: u32,
        value: f64,
        name: String,
        flag: bool,
    }

    #[test]
    fn rows_read_back_bit_identical_with_the_csv_crate() {
        let dir = std::env::temp_dir().join(format!("results-table-{}", std::process::id()));
        let path = dir.join("t.csv");
        let rows = [
            Row {
                id: 0,
                value: 0.1 + 0.2,
                name: "plain".into(),
                flag: true,
            },
            Row {
                id: 1,
                value: -1.234_567_890_123e-7,
                name: "a, \"quoted\" one".into(),
                flag: false,
            },
            Row {
                id: 2,
                value: 6.02e23,
                name: String::new(),
                flag: true,
            },
        ];
        let mut table = CsvTable::<Row>::create(&path).unwrap();
        for r in &rows {
            table.push(r).unwrap();
        }
        drop(table);
        let mut reader = csv::Reader::from_path(&path).unwrap();
        assert_eq!(
            reader.headers().unwrap().iter().collect::<Vec<_>>(),
            ["id", "value", "name", "flag"]
        );
        let back: Vec<Row> = reader.deserialize().map(|r| r.unwrap()).collect();
        assert_eq!(back, rows);
        assert_eq!(back[0].value.to_bits(), (0.1f64 + 0.2).to_bits());
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// A flushed table has every pushed row on disk at once; an export holds the same bytes
    /// once finished (and its header from the start).
    #[test]
    fn exports_write_the_same_bytes_as_flushed_tables() {
        let dir = std::env::temp_dir().join(format!("results-export-{}", std::process::id()));
        let rows: Vec<Row> = (0..1000)
            .map(|i| Row {
                id: i,
                value: (i as f64).sqrt() * 1e-7,
                name: if i % 7 == 0 {
                    format!("a,{i}")
                } else {
                    String::new()
                },
                flag: i % 2 == 0,
            })
            .collect();
        let (flushed, export) = (dir.join("flushed.csv"), dir.join("export.csv"));
        let mut a = CsvTable::<Row>::create(&flushed).unwrap();
        let mut b = CsvTable::<Row>::create_export(&export).unwrap();
        assert_eq!(
            std::fs::read_to_string(&export).unwrap(),
            "id,value,name,flag\n"
        );
        for r in &rows {
            a.push(r).unwrap();
            b.push(r).unwrap();
        }
        let on_disk = std::fs::read_to_string(&flushed).unwrap();
        assert_eq!(on_disk.lines().count(), rows.len() + 1);
        a.finish().unwrap();
        b.finish().unwrap();
        assert_eq!(
            std::fs::read(&flushed).unwrap(),
            std::fs::read(&export).unwrap()
        );
        let back: Vec<Row> = csv::Reader::from_path(&export)
            .unwrap()
            .deserialize()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(back, rows);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn nested_values_are_refused_by_name() {
        #[derive(serde::Serialize)]
        struct Bad {
            v: Vec<u8>,
        }
        let err = fields_of(&Bad { v: vec![1] }).unwrap_err();
        assert!(err.to_string().contains("sequence"), "{err}");
    }
}
