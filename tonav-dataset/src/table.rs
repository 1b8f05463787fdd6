//! Parquet tables through the low-level column API, and crash-safe file replacement.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use parquet::basic::{ConvertedType, Repetition, Type as Physical};
use parquet::data_type::{ByteArray, ByteArrayType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::record::{Field, Row};
use parquet::schema::types::{Type, TypePtr};

use super::{DatasetError, EncodedImage};

/// One column of a table to write.
#[derive(Debug)]
pub(crate) enum Column {
    /// Required float32 per row.
    F32(Vec<f32>),
    /// Required int64 per row.
    I64(Vec<i64>),
    /// Required UTF-8 string per row.
    Str(Vec<String>),
    /// A list of `width` float32 per row (`values.len() == rows * width`).
    F32List { width: usize, values: Vec<f32> },
    /// A list of strings per row.
    StrList(Vec<Vec<String>>),
    /// An HF `Image` struct `{bytes, path}` per row.
    Image(Vec<EncodedImage>),
}

impl Column {
    fn rows(&self) -> usize {
        match self {
            Self::F32(v) => v.len(),
            Self::I64(v) => v.len(),
            Self::Str(v) => v.len(),
            Self::F32List { width, values } => values.len() / (*width).max(1),
            Self::StrList(v) => v.len(),
            Self::Image(v) => v.len(),
        }
    }
}

fn pq_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> DatasetError + '_ {
    move |source| DatasetError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

fn list_type(name: &str, element: Type) -> parquet::errors::Result<Type> {
    let repeated = Type::group_type_builder("list")
        .with_repetition(Repetition::REPEATED)
        .with_fields(vec![Arc::new(element)])
        .build()?;
    Type::group_type_builder(name)
        .with_repetition(Repetition::REQUIRED)
        .with_converted_type(ConvertedType::LIST)
        .with_fields(vec![Arc::new(repeated)])
        .build()
}

fn string_type(name: &str, repetition: Repetition) -> parquet::errors::Result<Type> {
    Type::primitive_type_builder(name, Physical::BYTE_ARRAY)
        .with_repetition(repetition)
        .with_converted_type(ConvertedType::UTF8)
        .build()
}

fn column_type(name: &str, column: &Column) -> parquet::errors::Result<Type> {
    let prim = |n: &str, t: Physical| {
        Type::primitive_type_builder(n, t)
            .with_repetition(Repetition::REQUIRED)
            .build()
    };
    match column {
        Column::F32(_) => prim(name, Physical::FLOAT),
        Column::I64(_) => prim(name, Physical::INT64),
        Column::Str(_) => string_type(name, Repetition::REQUIRED),
        Column::F32List { .. } => list_type(name, prim("element", Physical::FLOAT)?),
        Column::StrList(_) => list_type(name, string_type("element", Repetition::REQUIRED)?),
        Column::Image(_) => {
            let bytes = Type::primitive_type_builder("bytes", Physical::BYTE_ARRAY)
                .with_repetition(Repetition::OPTIONAL)
                .build()?;
            let path = string_type("path", Repetition::OPTIONAL)?;
            Type::group_type_builder(name)
                .with_repetition(Repetition::OPTIONAL)
                .with_fields(vec![Arc::new(bytes), Arc::new(path)])
                .build()
        }
    }
}

/// The temporary name a file is written under before it is renamed into place.
pub(crate) fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` crash-safely: a temporary file, synced, then renamed.
pub(crate) fn replace_file(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let tmp = temp_path(path);
    write_synced(&tmp, |f| f.write_all(bytes))?;
    commit(&tmp, path)
}

fn write_synced(
    tmp: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<(), DatasetError> {
    if let Some(dir) = tmp.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    }
    let mut f = File::create(tmp).map_err(|e| DatasetError::io(tmp, e))?;
    write(&mut f).map_err(|e| DatasetError::io(tmp, e))?;
    f.sync_all().map_err(|e| DatasetError::io(tmp, e))
}

fn commit(tmp: &Path, path: &Path) -> Result<(), DatasetError> {
    std::fs::rename(tmp, path).map_err(|e| DatasetError::io(path, e))?;
    // Make the rename itself durable where the platform allows opening a folder.
    if let Some(dir) = path.parent()
        && let Ok(d) = File::open(dir)
    {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes a one-row-group table to `path` (temporary file, then rename), with optional
/// key-value metadata (`huggingface` feature types).
pub(crate) fn write_table(
    path: &Path,
    columns: &[(&str, Column)],
    metadata: Option<(String, String)>,
) -> Result<(), DatasetError> {
    let err = pq_err(path);
    let rows = columns.first().map_or(0, |(_, c)| c.rows());
    if let Some((name, _)) = columns.iter().find(|(_, c)| c.rows() != rows) {
        return Err(DatasetError::InvalidInput {
            field: "table",
            what: format!("column `{name}` has a different row count"),
        });
    }
    let fields = columns
        .iter()
        .map(|(n, c)| column_type(n, c).map(Arc::new))
        .collect::<Result<Vec<TypePtr>, _>>()
        .map_err(&err)?;
    let schema = Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .map_err(&err)?,
    );
    let kv = metadata.map(|(key, value)| vec![KeyValue::new(key, value)]);
    let props = Arc::new(
        WriterProperties::builder()
            .set_key_value_metadata(kv)
            .set_created_by("tonav-policy".to_owned())
            .build(),
    );
    let tmp = temp_path(path);
    let mut buffer = Vec::new();
    {
        let mut writer = SerializedFileWriter::new(&mut buffer, schema, props).map_err(&err)?;
        let mut group = writer.next_row_group().map_err(&err)?;
        for (_, column) in columns {
            write_column(&mut group, column, rows).map_err(&err)?;
        }
        group.close().map_err(&err)?;
        writer.close().map_err(&err)?;
    }
    write_synced(&tmp, |f| f.write_all(&buffer))?;
    commit(&tmp, path)
}

fn next<'a, 'b, W: Write + Send>(
    group: &'a mut parquet::file::writer::SerializedRowGroupWriter<'b, W>,
) -> parquet::errors::Result<parquet::file::writer::SerializedColumnWriter<'a>> {
    group
        .next_column()?
        .ok_or_else(|| parquet::errors::ParquetError::General("schema has fewer columns".into()))
}

fn write_column<W: Write + Send>(
    group: &mut parquet::file::writer::SerializedRowGroupWriter<'_, W>,
    column: &Column,
    rows: usize,
) -> parquet::errors::Result<()> {
    match column {
        Column::F32(v) => {
            let mut c = next(group)?;
            c.typed::<FloatType>().write_batch(v, None, None)?;
            c.close()
        }
        Column::I64(v) => {
            let mut c = next(group)?;
            c.typed::<Int64Type>().write_batch(v, None, None)?;
            c.close()
        }
        Column::Str(v) => {
            let values: Vec<ByteArray> = v.iter().map(|s| ByteArray::from(s.as_str())).collect();
            let mut c = next(group)?;
            c.typed::<ByteArrayType>()
                .write_batch(&values, None, None)?;
            c.close()
        }
        Column::F32List { width, values } => {
            let (def, rep) = list_levels(rows, |_| *width);
            let mut c = next(group)?;
            c.typed::<FloatType>()
                .write_batch(values, Some(&def), Some(&rep))?;
            c.close()
        }
        Column::StrList(v) => {
            let values: Vec<ByteArray> = v
                .iter()
                .flatten()
                .map(|s| ByteArray::from(s.as_str()))
                .collect();
            let (def, rep) = list_levels(rows, |r| v[r].len());
            let mut c = next(group)?;
            c.typed::<ByteArrayType>()
                .write_batch(&values, Some(&def), Some(&rep))?;
            c.close()
        }
        Column::Image(v) => {
            let bytes: Vec<ByteArray> =
                v.iter().map(|i| ByteArray::from(i.bytes.clone())).collect();
            let mut c = next(group)?;
            c.typed::<ByteArrayType>()
                .write_batch(&bytes, Some(&vec![2; v.len()]), None)?;
            c.close()?;
            let paths: Vec<ByteArray> = v
                .iter()
                .filter_map(|i| i.path.as_deref().map(ByteArray::from))
                .collect();
            let def: Vec<i16> = v
                .iter()
                .map(|i| if i.path.is_some() { 2 } else { 1 })
                .collect();
            let mut c = next(group)?;
            c.typed::<ByteArrayType>()
                .write_batch(&paths, Some(&def), None)?;
            c.close()
        }
    }
}

/// Definition and repetition levels of a required list of required elements
/// (an empty list is definition level 0).
fn list_levels(rows: usize, len: impl Fn(usize) -> usize) -> (Vec<i16>, Vec<i16>) {
    let (mut def, mut rep) = (Vec::new(), Vec::new());
    for r in 0..rows {
        let n = len(r);
        if n == 0 {
            def.push(0);
            rep.push(0);
        }
        for k in 0..n {
            def.push(1);
            rep.push(i16::from(k > 0));
        }
    }
    (def, rep)
}

/// Reads every row of a parquet file.
pub(crate) fn read_rows(path: &Path) -> Result<Vec<Row>, DatasetError> {
    let err = pq_err(path);
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let reader = SerializedFileReader::new(file).map_err(&err)?;
    let iter = reader.get_row_iter(None).map_err(&err)?;
    iter.map(|r| r.map_err(&err)).collect()
}

/// A row's field by column name.
pub(crate) fn field<'r>(row: &'r Row, name: &str) -> Option<&'r Field> {
    row.get_column_iter()
        .find(|(n, _)| n.as_str() == name)
        .map(|(_, f)| f)
}

/// A number as `f64` (any integer or float field).
pub(crate) fn as_f64(f: &Field) -> Option<f64> {
    Some(match f {
        Field::Bool(b) => f64::from(u8::from(*b)),
        Field::Byte(v) => f64::from(*v),
        Field::Short(v) => f64::from(*v),
        Field::Int(v) => f64::from(*v),
        Field::Long(v) => *v as f64,
        Field::UByte(v) => f64::from(*v),
        Field::UShort(v) => f64::from(*v),
        Field::UInt(v) => f64::from(*v),
        Field::ULong(v) => *v as f64,
        Field::Float16(v) => f64::from(*v),
        Field::Float(v) => f64::from(*v),
        Field::Double(v) => *v,
        _ => return None,
    })
}

/// An integer field as `i64`.
pub(crate) fn as_i64(f: &Field) -> Option<i64> {
    Some(match f {
        Field::Byte(v) => i64::from(*v),
        Field::Short(v) => i64::from(*v),
        Field::Int(v) => i64::from(*v),
        Field::Long(v) => *v,
        Field::UByte(v) => i64::from(*v),
        Field::UShort(v) => i64::from(*v),
        Field::UInt(v) => i64::from(*v),
        Field::ULong(v) => i64::try_from(*v).ok()?,
        _ => return None,
    })
}

/// A list of numbers (nested lists flattened, row-major).
pub(crate) fn as_f64_list(f: &Field, out: &mut Vec<f64>) -> Option<()> {
    match f {
        Field::ListInternal(list) => list.elements().iter().try_for_each(|e| as_f64_list(e, out)),
        other => {
            out.push(as_f64(other)?);
            Some(())
        }
    }
}

/// A string field.
pub(crate) fn as_str(f: &Field) -> Option<String> {
    match f {
        Field::Str(s) => Some(s.clone()),
        Field::Bytes(b) => b.as_utf8().ok().map(str::to_owned),
        _ => None,
    }
}

/// An HF `Image` struct `{bytes, path}`.
pub(crate) fn as_image(f: &Field) -> Option<EncodedImage> {
    let Field::Group(row) = f else { return None };
    let bytes = match field(row, "bytes") {
        Some(Field::Bytes(b)) => b.data().to_vec(),
        Some(Field::Null) | None => Vec::new(),
        Some(_) => return None,
    };
    let path = match field(row, "path") {
        Some(Field::Null) | None => None,
        Some(p) => Some(as_str(p)?),
    };
    Some(EncodedImage { bytes, path })
}
