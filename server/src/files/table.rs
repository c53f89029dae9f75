//! One exported table, written row by row as CSV or as Parquet, with the columns and
//! types the codebook declares ([`crate::files::codebook`]): the export writes every table through
//! this, so both formats hold the same values with the same types.
//!
//! Parquet: `int` → INT64, `float` → DOUBLE, `bool` → BOOLEAN, `string`, `timestamp`
//! and `json` → BYTE_ARRAY (UTF8); `?` columns are OPTIONAL, the others REQUIRED. Rows go
//! out in row groups of [`ROW_GROUP`] rows, Snappy-compressed.

use crate::error::Context;
use crate::files::codebook::{self, Column};
use crate::{Error, Result};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Rows per Parquet row group.
pub const ROW_GROUP: usize = 1 << 17;

/// A value of one cell.
enum Cell<'a> {
    Int(i64),
    Float(f64),
    Bool(bool),
    Text(&'a str),
    Null,
}

/// A table being written.
pub struct Table {
    name: &'static str,
    /// The file, for error messages.
    path: PathBuf,
    columns: &'static [Column],
    col: usize,
    rows: u64,
    sink: Sink,
}

enum Sink {
    Csv(BufWriter<std::fs::File>),
    Parquet(Box<ParquetSink>),
}

struct ParquetSink {
    writer: SerializedFileWriter<BufWriter<std::fs::File>>,
    buffers: Vec<Buffer>,
    buffered: usize,
}

/// One column's values of the current row group, and its definition levels (0 = empty).
enum Buffer {
    Int(Vec<i64>, Vec<i16>),
    Float(Vec<f64>, Vec<i16>),
    Bool(Vec<bool>, Vec<i16>),
    Text(Vec<ByteArray>, Vec<i16>),
}

impl Buffer {
    fn for_type(ty: &str) -> Self {
        match ty.trim_end_matches('?') {
            "int" => Buffer::Int(Vec::new(), Vec::new()),
            "float" => Buffer::Float(Vec::new(), Vec::new()),
            "bool" => Buffer::Bool(Vec::new(), Vec::new()),
            _ => Buffer::Text(Vec::new(), Vec::new()),
        }
    }
}

fn parquet_schema(table: &str, columns: &[Column]) -> String {
    let mut s = format!("message {table} {{\n");
    for c in columns {
        let rep = if c.ty.ends_with('?') { "OPTIONAL" } else { "REQUIRED" };
        let ty = match c.ty.trim_end_matches('?') {
            "int" => "INT64".to_string(),
            "float" => "DOUBLE".to_string(),
            "bool" => "BOOLEAN".to_string(),
            _ => "BYTE_ARRAY".to_string() + " (UTF8)",
        };
        let (ty, ann) = ty.split_once(' ').map_or((ty.as_str(), ""), |(a, b)| (a, b));
        s.push_str(&format!("  {rep} {ty} {} {ann};\n", c.name));
    }
    s.push('}');
    s
}

/// The `pandas` key of a Parquet file's metadata (what pyarrow writes from a DataFrame):
/// each column's codebook dtype as its `numpy_type`, so that a plain `pd.read_parquet`
/// gives `Int64`, `boolean` and `string` columns — the codebook's dtypes — whatever the
/// data (a nullable integer without a blank in one run is still `Int64`), and no index.
fn pandas_metadata(columns: &[Column]) -> String {
    let cols: Vec<serde_json::Value> = columns
        .iter()
        .map(|c| {
            let dtype = codebook::pandas_dtype(c.ty);
            let pandas_type = match dtype {
                "int64" | "Int64" => "int64",
                "float64" => "float64",
                "boolean" => "bool",
                _ => "unicode",
            };
            serde_json::json!({ "name": c.name, "field_name": c.name, "pandas_type": pandas_type, "numpy_type": dtype, "metadata": null })
        })
        .collect();
    serde_json::json!({
        "index_columns": [],
        "column_indexes": [],
        "columns": cols,
        "creator": { "library": "corral", "version": codebook::SCHEMA_VERSION },
        "pandas_version": "2.2.0",
    })
    .to_string()
}

impl Table {
    /// Creates `{table}.csv` or `{table}.parquet` in `out`, for a table of the codebook.
    pub fn create(out: &Path, table: &'static str, parquet: bool) -> Result<Self> {
        let columns = codebook::columns(table);
        if columns.is_empty() {
            return Err(Error::format(table, "no such table in the codebook"));
        }
        let file_name = format!("{table}.{}", if parquet { "parquet" } else { "csv" });
        let path = out.join(&file_name);
        let f = std::fs::File::create(&path).context(format_args!("cannot create {}", path.display()))?;
        let sink = if parquet {
            let schema =
                Arc::new(parquet::schema::parser::parse_message_type(&parquet_schema(table, columns)).context(path.display())?);
            let props = Arc::new(
                WriterProperties::builder()
                    .set_compression(parquet::basic::Compression::SNAPPY)
                    .set_created_by(format!("corral {}", codebook::SCHEMA_VERSION))
                    .set_key_value_metadata(Some(vec![parquet::file::metadata::KeyValue::new(
                        "pandas".to_string(),
                        pandas_metadata(columns),
                    )]))
                    .build(),
            );
            let writer =
                SerializedFileWriter::new(BufWriter::with_capacity(1 << 20, f), schema, props).context(path.display())?;
            Sink::Parquet(Box::new(ParquetSink {
                writer,
                buffers: columns.iter().map(|c| Buffer::for_type(c.ty)).collect(),
                buffered: 0,
            }))
        } else {
            let mut w = BufWriter::with_capacity(1 << 20, f);
            w.write_all(columns.iter().map(|c| c.name).collect::<Vec<_>>().join(",").as_bytes()).context(path.display())?;
            w.write_all(b"\n").context(path.display())?;
            Sink::Csv(w)
        };
        Ok(Table { name: table, path, columns, col: 0, rows: 0, sink })
    }

    /// The file name written.
    pub fn file_name(&self) -> String {
        format!("{}.{}", self.name, if matches!(self.sink, Sink::Parquet(_)) { "parquet" } else { "csv" })
    }

    fn cell(&mut self, v: Cell<'_>) -> Result<&mut Self> {
        let Some(column) = self.columns.get(self.col) else {
            return Err(Error::format(self.name, format_args!("more cells than the {} columns", self.columns.len())));
        };
        let nullable = column.ty.ends_with('?');
        if matches!(v, Cell::Null) && !nullable {
            return Err(Error::format(
                format_args!("{}.{}", self.name, column.name),
                format_args!("empty, but the codebook says {}", column.ty),
            ));
        }
        match &mut self.sink {
            Sink::Csv(w) => {
                let written = (|| {
                    if self.col > 0 {
                        w.write_all(b",")?;
                    }
                    match v {
                        Cell::Int(i) => w.write_all(itoa::Buffer::new().format(i).as_bytes()),
                        Cell::Float(x) if x.is_finite() => w.write_all(ryu::Buffer::new().format_finite(x).as_bytes()),
                        Cell::Float(_) | Cell::Null => Ok(()),
                        Cell::Bool(b) => w.write_all(if b { b"true" } else { b"false" }),
                        Cell::Text(s) if s.contains([',', '"', '\n', '\r']) => {
                            w.write_all(b"\"")?;
                            w.write_all(s.replace('"', "\"\"").as_bytes())?;
                            w.write_all(b"\"")
                        }
                        Cell::Text(s) => w.write_all(s.as_bytes()),
                    }
                })();
                written.context(self.path.display())?;
            }
            Sink::Parquet(p) => {
                let def = i16::from(!matches!(v, Cell::Null) && !matches!(v, Cell::Float(x) if !x.is_finite()));
                let (name, ty) = (column.name, column.ty);
                match (&mut p.buffers[self.col], v) {
                    (Buffer::Int(vals, defs), v) => {
                        if let Cell::Int(i) = v {
                            vals.push(i);
                        } else if def == 1 {
                            return Err(Error::format(name, format_args!("not an {ty}")));
                        }
                        defs.push(def);
                    }
                    (Buffer::Float(vals, defs), v) => {
                        match v {
                            Cell::Float(x) if x.is_finite() => vals.push(x),
                            Cell::Float(_) | Cell::Null => {}
                            _ => return Err(Error::format(name, format_args!("not a {ty}"))),
                        }
                        if def == 0 && !nullable {
                            return Err(Error::format(name, format_args!("not finite, but the codebook says {ty}")));
                        }
                        defs.push(def);
                    }
                    (Buffer::Bool(vals, defs), v) => {
                        if let Cell::Bool(b) = v {
                            vals.push(b);
                        } else if def == 1 {
                            return Err(Error::format(name, format_args!("not a {ty}")));
                        }
                        defs.push(def);
                    }
                    (Buffer::Text(vals, defs), v) => {
                        if let Cell::Text(s) = v {
                            vals.push(ByteArray::from(s.as_bytes().to_vec()));
                        } else if def == 1 {
                            return Err(Error::format(name, format_args!("not a {ty}")));
                        }
                        defs.push(def);
                    }
                }
            }
        }
        self.col += 1;
        Ok(self)
    }

    pub fn int(&mut self, v: i64) -> Result<&mut Self> {
        self.cell(Cell::Int(v))
    }
    pub fn opt_int(&mut self, v: Option<i64>) -> Result<&mut Self> {
        self.cell(v.map_or(Cell::Null, Cell::Int))
    }
    pub fn num(&mut self, v: f64) -> Result<&mut Self> {
        self.cell(Cell::Float(v))
    }
    pub fn opt_num(&mut self, v: Option<f64>) -> Result<&mut Self> {
        self.cell(v.map_or(Cell::Null, Cell::Float))
    }
    pub fn boolean(&mut self, v: bool) -> Result<&mut Self> {
        self.cell(Cell::Bool(v))
    }
    pub fn opt_bool(&mut self, v: Option<bool>) -> Result<&mut Self> {
        self.cell(v.map_or(Cell::Null, Cell::Bool))
    }
    pub fn text(&mut self, s: &str) -> Result<&mut Self> {
        self.cell(Cell::Text(s))
    }
    pub fn opt_text(&mut self, s: Option<&str>) -> Result<&mut Self> {
        self.cell(s.map_or(Cell::Null, Cell::Text))
    }

    /// Ends the row; it must have every column.
    pub fn end(&mut self) -> Result<()> {
        if self.col != self.columns.len() {
            return Err(Error::format(
                self.name,
                format_args!("a row of {} cells; the table has {} columns", self.col, self.columns.len()),
            ));
        }
        self.col = 0;
        self.rows += 1;
        match &mut self.sink {
            Sink::Csv(w) => w.write_all(b"\n").context(self.path.display())?,
            Sink::Parquet(p) => {
                p.buffered += 1;
                if p.buffered >= ROW_GROUP {
                    p.flush_group().context(self.path.display())?;
                }
            }
        }
        Ok(())
    }

    /// Writes what is buffered and closes the file; returns the rows written.
    pub fn finish(self) -> Result<u64> {
        let path = self.path.display();
        match self.sink {
            Sink::Csv(mut w) => w.flush().context(path)?,
            Sink::Parquet(mut p) => {
                p.flush_group().context(&path)?;
                let mut inner = p.writer.into_inner().context(&path)?;
                inner.flush().context(path)?;
            }
        }
        Ok(self.rows)
    }
}

impl ParquetSink {
    fn flush_group(&mut self) -> parquet::errors::Result<()> {
        if self.buffered == 0 {
            return Ok(());
        }
        let mut rg = self.writer.next_row_group()?;
        let mut i = 0;
        while let Some(mut col) = rg.next_column()? {
            match &mut self.buffers[i] {
                Buffer::Int(v, d) => {
                    col.typed::<Int64Type>().write_batch(v, Some(d), None)?;
                    v.clear();
                    d.clear();
                }
                Buffer::Float(v, d) => {
                    col.typed::<DoubleType>().write_batch(v, Some(d), None)?;
                    v.clear();
                    d.clear();
                }
                Buffer::Bool(v, d) => {
                    col.typed::<BoolType>().write_batch(v, Some(d), None)?;
                    v.clear();
                    d.clear();
                }
                Buffer::Text(v, d) => {
                    col.typed::<ByteArrayType>().write_batch(v, Some(d), None)?;
                    v.clear();
                    d.clear();
                }
            }
            col.close()?;
            i += 1;
        }
        rg.close()?;
        self.buffered = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_against_the_codebook_is_a_format_error_naming_the_column() {
        let dir = std::env::temp_dir().join(format!("corral-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for parquet in [false, true] {
            let mut t = Table::create(&dir, "selection", parquet).unwrap();
            // selection: trial_id, herder, order, target, tick — every one an int.
            match t.int(1).and_then(|t| t.opt_int(None)) {
                Err(Error::Format { context, message }) => {
                    assert_eq!(context, "selection.herder");
                    assert!(message.contains("empty, but the codebook says int"), "{message}");
                }
                other => panic!("{:?}", other.map(|_| ())),
            }
            let mut t = Table::create(&dir, "selection", parquet).unwrap();
            t.int(1).unwrap();
            match t.end() {
                Err(Error::Format { context, message }) => {
                    assert_eq!(context, "selection");
                    assert!(message.contains("a row of 1 cells"), "{message}");
                }
                other => panic!("{other:?}"),
            }
        }
        match Table::create(&dir, "no_such_table", false) {
            Err(Error::Format { context, .. }) => assert_eq!(context, "no_such_table"),
            other => panic!("{:?}", other.map(|t| t.file_name())),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
