//! [`CsvTable`]: the comma-separated files of a run (`episodes.csv`, `updates.csv`, `eval.csv`)
//! read as a header and rows of cells, with typed columns looked up by name.
//!
//! Read with the `csv` crate, so a quoted cell may hold commas or quotes. Blank lines are
//! skipped; every other row must have the header's width.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::{ReportError, io_error};

/// A CSV file: its header and its rows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvTable {
    path: PathBuf,
    header: Vec<String>,
    /// Each row with its line number in the file (1 = the header).
    rows: Vec<(usize, Vec<String>)>,
}

impl CsvTable {
    /// Reads and parses the file at `path`.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(io_error(path))?;
        Self::parse(path, &text)
    }

    /// Parses `text`; `path` names the file in errors. Cells are trimmed; quoted cells (RFC 4180)
    /// may hold commas; blank lines are skipped.
    pub fn parse(path: &Path, text: &str) -> Result<Self, ReportError> {
        let error = |line: usize, reason: String| ReportError::Csv {
            path: path.to_path_buf(),
            line,
            reason,
        };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records().filter(|record| {
            record
                .as_ref()
                .map_or(true, |r| r.iter().any(|cell| !cell.is_empty()))
        });
        // The line a record's first cell is on, counted from the record's byte offset past any
        // blank lines the reader skipped before it.
        let bytes = text.as_bytes();
        let line_at = |position: Option<&csv::Position>| {
            position.map_or(0, |p| {
                let mut byte =
                    usize::try_from(p.byte()).map_or(bytes.len(), |b| b.min(bytes.len()));
                while bytes.get(byte).is_some_and(u8::is_ascii_whitespace) {
                    byte += 1;
                }
                bytes[..byte].iter().filter(|&&b| b == b'\n').count() + 1
            })
        };
        let line_of = |record: &csv::StringRecord| line_at(record.position());
        let parse_error = |e: csv::Error| error(line_at(e.position()), e.to_string());
        let header = match records.next() {
            None => return Err(error(1, "the file is empty (no header)".to_owned())),
            Some(record) => record.map_err(parse_error)?,
        };
        let header: Vec<String> = header.iter().map(str::to_owned).collect();
        let mut rows = Vec::new();
        for record in records {
            let record = record.map_err(parse_error)?;
            let line = line_of(&record);
            if record.len() != header.len() {
                return Err(error(
                    line,
                    format!("{} cells, the header has {}", record.len(), header.len()),
                ));
            }
            rows.push((line, record.iter().map(str::to_owned).collect()));
        }
        Ok(Self {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    /// The column names.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The rows' cells, in file order.
    pub fn rows(&self) -> impl Iterator<Item = &[String]> {
        self.rows.iter().map(|(_, cells)| cells.as_slice())
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The column `name` parsed as `T`, or `None` when there is no such column; a cell that does
    /// not parse is an error naming its line.
    pub fn column<T: FromStr>(&self, name: &str) -> Result<Option<Vec<T>>, ReportError> {
        let Some(index) = self.header.iter().position(|h| h == name) else {
            return Ok(None);
        };
        self.rows
            .iter()
            .map(|(line, cells)| {
                let cell = cells.get(index).map_or("", String::as_str);
                cell.parse().map_err(|_| ReportError::Csv {
                    path: self.path.clone(),
                    line: *line,
                    reason: format!(
                        "`{name}` = {cell:?} is not a {}",
                        std::any::type_name::<T>()
                    ),
                })
            })
            .collect::<Result<Vec<T>, _>>()
            .map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<CsvTable, ReportError> {
        CsvTable::parse(Path::new("t.csv"), text)
    }

    #[test]
    fn columns_are_found_by_name_and_parsed() {
        let sut = parse("a,return,c\n1,2.5,x\n\n3,NaN,y\r\n").unwrap();
        assert_eq!(sut.len(), 2);
        assert_eq!(sut.column::<u64>("a").unwrap(), Some(vec![1, 3]));
        let returns = sut.column::<f64>("return").unwrap().unwrap();
        assert_eq!(returns[0], 2.5);
        assert!(returns[1].is_nan());
        assert_eq!(sut.column::<f64>("missing").unwrap(), None);
        assert_eq!(sut.rows().nth(1).unwrap()[2], "y");
    }

    #[test]
    fn a_quoted_cell_keeps_its_commas() {
        let sut = parse("name,n\n\"a, b\",2\n").unwrap();
        assert_eq!(sut.rows().next().unwrap()[0], "a, b");
        assert_eq!(sut.column::<u64>("n").unwrap(), Some(vec![2]));
    }

    #[test]
    fn a_cell_that_does_not_parse_names_its_line() {
        let sut = parse("a\n1\n\nx\n").unwrap();
        let err = sut.column::<u64>("a").unwrap_err();
        assert!(matches!(err, ReportError::Csv { line: 4, .. }), "{err}");
        assert!(err.to_string().contains("`a` = \"x\""), "{err}");
    }

    #[test]
    fn a_row_of_the_wrong_width_is_an_error() {
        let err = parse("a,b\n1,2\n3\n").unwrap_err();
        assert!(matches!(err, ReportError::Csv { line: 3, .. }), "{err}");
    }

    #[test]
    fn an_empty_file_is_an_error() {
        assert!(matches!(
            parse("\n\n"),
            Err(ReportError::Csv { line: 1, .. })
        ));
    }
}
