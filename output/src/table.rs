//! CSV tables whose header and rows come from one row type.
//!
//! A row is a plain struct deriving [`serde::Serialize`]; its field names are the column names
//! and its field order the column order, so a header can never drift from the rows written
//! under it. Numbers are written as Rust's `{:?}` writes them: the shortest text that parses
//! back to the same `f64` (`0.1`, `2.5e-5`, `1.0`), so a file read back gives bit-identical
//! values. Every row is flushed as it is written: a run that stops keeps every completed row.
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

/// A CSV file with the header of `R`, written one flushed row at a time.
pub struct CsvTable<R> {
    path: String,
    out: BufWriter<File>,
    fields: Vec<String>,
    _row: PhantomData<fn(&R)>,
}

impl<R: Serialize + Default> CsvTable<R> {
    /// Creates (truncates) the file and writes the header, named by `R`'s fields.
    pub fn create(path: &Path) -> Result<Self, TableError> {
        let name = path.display().to_string();
        let io = |source| TableError::Io {
            path: name.clone(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut table = Self {
            out: BufWriter::new(File::create(path).map_err(io)?),
            path: name.clone(),
            fields: Vec::new(),
            _row: PhantomData,
        };
        let header = header_of(&R::default()).map_err(|source| TableError::Row {
            path: name.clone(),
            source,
        })?;
        table.write_line(&header)?;
        Ok(table)
    }
}

impl<R: Serialize> CsvTable<R> {
    /// Appends one row and flushes it to disk.
    pub fn push(&mut self, row: &R) -> Result<(), TableError> {
        self.fields.clear();
        row.serialize(Record {
            fields: &mut self.fields,
            header: false,
        })
        .map_err(|source| TableError::Row {
            path: self.path.clone(),
            source,
        })?;
        let fields = std::mem::take(&mut self.fields);
        let written = self.write_line(&fields);
        self.fields = fields;
        written
    }

    fn write_line(&mut self, fields: &[String]) -> Result<(), TableError> {
        let mut line = String::new();
        for (i, f) in fields.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            push_field(&mut line, f);
        }
        line.push('\n');
        self.out
            .write_all(line.as_bytes())
            .and_then(|()| self.out.flush())
            .map_err(|source| TableError::Io {
                path: self.path.clone(),
                source,
            })
    }
}

/// The column names of a row type, in order.
pub fn header_of<R: Serialize>(row: &R) -> Result<Vec<String>, RowError> {
    let mut fields = Vec::new();
    row.serialize(Record {
        fields: &mut fields,
        header: true,
    })?;
    Ok(fields)
}

/// The fields of one row as the table writes them (before CSV quoting).
pub fn fields_of<R: Serialize>(row: &R) -> Result<Vec<String>, RowError> {
    let mut fields = Vec::new();
    row.serialize(Record {
        fields: &mut fields,
        header: false,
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

/// Serialises a flat struct into its field names (`header`) or its field values.
struct Record<'a> {
    fields: &'a mut Vec<String>,
    header: bool,
}

/// Serialises one field value to text.
struct Value;

impl ser::Serializer for Value {
    type Ok = String;
    type Error = RowError;
    type SerializeSeq = Impossible<String, RowError>;
    type SerializeTuple = Impossible<String, RowError>;
    type SerializeTupleStruct = Impossible<String, RowError>;
    type SerializeTupleVariant = Impossible<String, RowError>;
    type SerializeMap = Impossible<String, RowError>;
    type SerializeStruct = Impossible<String, RowError>;
    type SerializeStructVariant = Impossible<String, RowError>;

    fn serialize_bool(self, v: bool) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_i8(self, v: i8) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_i16(self, v: i16) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_i32(self, v: i32) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_i64(self, v: i64) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_u8(self, v: u8) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_u16(self, v: u16) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_u32(self, v: u32) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_u64(self, v: u64) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_f32(self, v: f32) -> Result<String, RowError> {
        Ok(format!("{v:?}"))
    }
    // `{:?}`: shortest round-trip text, with an exponent below 1e-4 (as every drysim table
    // has always been written).
    fn serialize_f64(self, v: f64) -> Result<String, RowError> {
        Ok(format!("{v:?}"))
    }
    fn serialize_char(self, v: char) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_str(self, v: &str) -> Result<String, RowError> {
        Ok(v.to_string())
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<String, RowError> {
        Err(RowError::Unsupported("bytes"))
    }
    fn serialize_none(self) -> Result<String, RowError> {
        Ok(String::new())
    }
    fn serialize_some<T: ?Sized + Serialize>(self, value: &T) -> Result<String, RowError> {
        value.serialize(self)
    }
    fn serialize_unit(self) -> Result<String, RowError> {
        Ok(String::new())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<String, RowError> {
        Ok(String::new())
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
    ) -> Result<String, RowError> {
        Ok(variant.to_string())
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<String, RowError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<String, RowError> {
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
        let text = if self.header {
            key.to_string()
        } else {
            value.serialize(Value)?
        };
        self.fields.push(text);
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
