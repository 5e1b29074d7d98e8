//! The evaluation in the report: [`Evaluation::read`] takes the summary from `eval.json` (the
//! output of `rt-controller tap --json`) as an [`EvalSummary`], and per-episode [`EvalRows`] from
//! `eval.jsonl`, `eval.csv` or, failing those, the first array of objects inside `eval.json`.
//!
//! The expectation is loose: nested objects are flattened to dotted keys, the
//! [`KNOWN_METRICS`] are listed first (matched by key or by a dotted key ending in it) and
//! every other scalar after them; known metrics that are absent are named.

use std::path::Path;

use serde_json::{Map, Value};

use super::csv_table::CsvTable;
use super::{ReportError, io_error};

/// The metrics `rt-controller tap --json` reports: key and label.
pub const KNOWN_METRICS: [(&str, &str); 5] = [
    ("success_rate", "success rate"),
    ("beat_count_accuracy", "beat-count accuracy"),
    ("onset_error_ms", "onset error (ms)"),
    ("peak_error_db", "peak error (dB)"),
    ("dtw_norm", "normalised DTW distance"),
];

/// The evaluation summary of `eval.json`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EvalSummary {
    /// (label or dotted key, value as written), the known metrics first.
    pub entries: Vec<(String, String)>,
    /// Keys of the known metrics `eval.json` does not hold.
    pub missing: Vec<&'static str>,
}

/// Per-episode evaluation rows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EvalRows {
    /// Where they came from, e.g. `eval.jsonl` or `eval.json (episodes)`.
    pub source: String,
    /// Column names.
    pub columns: Vec<String>,
    /// Cells per row (empty where a row lacks a column).
    pub rows: Vec<Vec<String>>,
}

/// What the run directory holds of an evaluation.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Evaluation {
    /// From `eval.json`.
    pub summary: Option<EvalSummary>,
    /// From `eval.jsonl`, `eval.csv` or `eval.json`.
    pub rows: Option<EvalRows>,
}

impl Evaluation {
    /// Reads `eval.json` (`json`) and the per-episode file (`rows`: `.jsonl` or `.csv`).
    pub fn read(json: Option<&Path>, rows: Option<&Path>) -> Result<Self, ReportError> {
        let mut evaluation = Self::default();
        if let Some(path) = json {
            let text = std::fs::read_to_string(path).map_err(io_error(path))?;
            let value: Value = serde_json::from_str(&text).map_err(parse_error(path))?;
            let mut flat = Flat::default();
            flat.add("", &value);
            evaluation.summary = Some(summary(flat.scalars));
            evaluation.rows = flat.tables.into_iter().next().map(|(key, objects)| {
                let source = format!("{} ({key})", file_name(path));
                rows_from_objects(source, &objects)
            });
        }
        if let Some(path) = rows {
            evaluation.rows = Some(if path.extension().is_some_and(|e| e == "jsonl") {
                read_jsonl(path)?
            } else {
                let table = CsvTable::read(path)?;
                EvalRows {
                    source: file_name(path),
                    columns: table.header().to_vec(),
                    rows: table.rows().map(<[String]>::to_vec).collect(),
                }
            });
        }
        Ok(evaluation)
    }
}

/// A JSON value flattened: scalars under dotted keys, arrays of objects kept whole.
#[derive(Debug, Default)]
struct Flat {
    scalars: Vec<(String, String)>,
    tables: Vec<(String, Vec<Map<String, Value>>)>,
}

impl Flat {
    fn add(&mut self, key: &str, value: &Value) {
        let child = |k: &str| {
            if key.is_empty() {
                k.to_owned()
            } else {
                format!("{key}.{k}")
            }
        };
        match value {
            Value::Object(map) => map.iter().for_each(|(k, v)| self.add(&child(k), v)),
            Value::Array(items) if !items.is_empty() && items.iter().all(Value::is_object) => {
                let objects = items.iter().filter_map(Value::as_object).cloned().collect();
                self.tables.push((key.to_owned(), objects));
            }
            Value::String(s) => self.scalars.push((key.to_owned(), s.clone())),
            other => self.scalars.push((key.to_owned(), other.to_string())),
        }
    }
}

/// The known metrics first under their labels, then the other scalars under their keys.
fn summary(mut scalars: Vec<(String, String)>) -> EvalSummary {
    let mut entries = Vec::new();
    let mut missing = Vec::new();
    for (key, label) in KNOWN_METRICS {
        let dotted = format!(".{key}");
        match scalars
            .iter()
            .position(|(k, _)| k == key || k.ends_with(&dotted))
        {
            Some(i) => entries.push((label.to_owned(), scalars.remove(i).1)),
            None => missing.push(key),
        }
    }
    entries.extend(scalars);
    EvalSummary { entries, missing }
}

fn rows_from_objects(source: String, objects: &[Map<String, Value>]) -> EvalRows {
    let flat: Vec<Vec<(String, String)>> = objects
        .iter()
        .map(|object| {
            let mut f = Flat::default();
            object.iter().for_each(|(k, v)| f.add(k, v));
            f.scalars
        })
        .collect();
    let mut columns: Vec<String> = Vec::new();
    for (key, _) in flat.iter().flatten() {
        if !columns.contains(key) {
            columns.push(key.clone());
        }
    }
    let rows = flat
        .iter()
        .map(|row| {
            columns
                .iter()
                .map(|c| {
                    row.iter()
                        .find(|(k, _)| k == c)
                        .map(|(_, v)| v.clone())
                        .unwrap_or_default()
                })
                .collect()
        })
        .collect();
    EvalRows {
        source,
        columns,
        rows,
    }
}

/// One JSON object per non-empty line.
fn read_jsonl(path: &Path) -> Result<EvalRows, ReportError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let mut objects = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line).map_err(parse_error(path))? {
            Value::Object(map) => objects.push(map),
            _ => {
                return Err(ReportError::Parse {
                    path: path.to_path_buf(),
                    reason: format!("line {} is not a JSON object", i + 1),
                });
            }
        }
    }
    Ok(rows_from_objects(file_name(path), &objects))
}

fn parse_error(path: &Path) -> impl FnOnce(serde_json::Error) -> ReportError + '_ {
    move |e| ReportError::Parse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn known_metrics_come_first_and_missing_ones_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let json = write(
            dir.path(),
            "eval.json",
            r#"{"episodes_run": 10, "dtw_norm": 0.12, "metrics": {"success_rate": 0.8},
                "reference": "ref.wav"}"#,
        );
        let sut = Evaluation::read(Some(&json), None).unwrap();
        let summary = sut.summary.unwrap();
        assert_eq!(
            summary.entries,
            [
                ("success rate".to_owned(), "0.8".to_owned()),
                ("normalised DTW distance".to_owned(), "0.12".to_owned()),
                ("episodes_run".to_owned(), "10".to_owned()),
                ("reference".to_owned(), "ref.wav".to_owned()),
            ]
        );
        assert_eq!(
            summary.missing,
            ["beat_count_accuracy", "onset_error_ms", "peak_error_db"]
        );
        assert_eq!(sut.rows, None);
    }

    #[test]
    fn an_array_of_objects_in_eval_json_gives_rows() {
        let dir = tempfile::tempdir().unwrap();
        let json = write(
            dir.path(),
            "eval.json",
            r#"{"success_rate": 1, "episodes": [{"beats": 2, "ok": true}, {"beats": 1, "err": {"ms": 4}}]}"#,
        );
        let rows = Evaluation::read(Some(&json), None).unwrap().rows.unwrap();
        assert_eq!(rows.source, "eval.json (episodes)");
        assert_eq!(rows.columns, ["beats", "ok", "err.ms"]);
        assert_eq!(rows.rows, [["2", "true", ""], ["1", "", "4"]]);
    }

    #[test]
    fn jsonl_and_csv_rows_are_read_and_take_precedence() {
        let dir = tempfile::tempdir().unwrap();
        let json = write(dir.path(), "eval.json", r#"{"episodes": [{"a": 1}]}"#);
        let jsonl = write(dir.path(), "eval.jsonl", "{\"b\": 2}\n\n{\"b\": 3}\n");
        let rows = Evaluation::read(Some(&json), Some(&jsonl))
            .unwrap()
            .rows
            .unwrap();
        assert_eq!(
            (rows.source.as_str(), rows.columns.len()),
            ("eval.jsonl", 1)
        );
        assert_eq!(rows.rows, [["2"], ["3"]]);
        let csv = write(dir.path(), "eval.csv", "episode,beats\n1,2\n");
        let rows = Evaluation::read(None, Some(&csv)).unwrap().rows.unwrap();
        assert_eq!(rows.columns, ["episode", "beats"]);
        assert_eq!(rows.rows, [["1", "2"]]);
    }

    #[test]
    fn malformed_evaluation_files_are_errors_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        let json = write(dir.path(), "eval.json", "{ not json");
        let err = Evaluation::read(Some(&json), None).unwrap_err();
        assert!(err.to_string().contains("eval.json"), "{err}");
        let jsonl = write(dir.path(), "eval.jsonl", "{}\n[1]\n");
        let err = Evaluation::read(None, Some(&jsonl)).unwrap_err();
        assert!(
            err.to_string().contains("line 2 is not a JSON object"),
            "{err}"
        );
    }

    #[test]
    fn nothing_to_read_is_an_empty_evaluation() {
        assert_eq!(Evaluation::read(None, None).unwrap(), Evaluation::default());
    }
}
