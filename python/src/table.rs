//! CSV text (what irlab writes, or would write) into typed columns for Python: a column whose
//! cells are all integers is `int` (i64), one of numbers and empty cells `float` (f64, empty as
//! NaN, as pandas reads it), anything else `text` (empty as None). The column names are the file's header, which the
//! library writes from its own column lists.
//!
//! Numbers are written in the shortest form that reads back as the same value, so the columns
//! hold exactly the values irlab computed.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyList};

/// One column: its name, kind and cells.
pub struct Column {
    pub name: String,
    pub cells: Vec<String>,
}

/// Parses CSV text with a header line into columns.
pub fn parse(text: &str, source: &str) -> Result<Vec<Column>, String> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(text.as_bytes());
    let header = reader
        .headers()
        .map_err(|e| format!("{source}: {e}"))?
        .clone();
    let mut columns: Vec<Column> = header
        .iter()
        .map(|name| Column {
            name: name.to_string(),
            cells: Vec::new(),
        })
        .collect();
    for record in reader.records() {
        let record = record.map_err(|e| format!("{source}: {e}"))?;
        for (column, cell) in columns.iter_mut().zip(record.iter()) {
            column.cells.push(cell.to_string());
        }
    }
    Ok(columns)
}

/// Columns as `[(name, kind, data)]`: `int` and `float` data are native-endian bytes of i64 and
/// f64 (for `numpy.frombuffer`), `text` data a list of str or None.
pub fn to_python<'py>(py: Python<'py>, columns: &[Column]) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for column in columns {
        let cells = &column.cells;
        let ints: Option<Vec<i64>> = cells.iter().map(|c| c.parse::<i64>().ok()).collect();
        let floats: Option<Vec<f64>> = cells
            .iter()
            .map(|c| {
                if c.is_empty() {
                    Some(f64::NAN)
                } else {
                    c.parse::<f64>().ok()
                }
            })
            .collect();
        let (kind, data) = match (ints, floats) {
            (Some(ints), _) => {
                let bytes: Vec<u8> = ints.iter().flat_map(|v| v.to_ne_bytes()).collect();
                ("int", PyByteArray::new(py, &bytes).into_any())
            }
            (_, Some(floats)) => {
                let bytes: Vec<u8> = floats.iter().flat_map(|v| v.to_ne_bytes()).collect();
                ("float", PyByteArray::new(py, &bytes).into_any())
            }
            _ => {
                let list = PyList::empty(py);
                for c in cells {
                    if c.is_empty() {
                        list.append(py.None())?;
                    } else {
                        list.append(c)?;
                    }
                }
                ("text", list.into_any())
            }
        };
        out.append((column.name.as_str(), kind, data))?;
    }
    Ok(out)
}

/// `read_csv(path)`: a CSV file irlab wrote, as typed columns.
#[pyfunction]
fn read_csv<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyList>> {
    let text = std::fs::read_to_string(&path)
        .map_err(|e| PyValueError::new_err(format!("cannot read {}: {e}", path.display())))?;
    let columns = parse(&text, &path.display().to_string()).map_err(PyValueError::new_err)?;
    to_python(py, &columns)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_csv, m)?)
}
