//! The CSV data file of a data objective: a header line of column names, then one sample per
//! line, every cell a finite number.
//!
//! ```text
//! mean radius,mean texture,...,target
//! 17.99,10.38,...,0
//! ```
//!
//! Cells are separated by commas and trimmed of surrounding blanks; there is no quoting, so a
//! name cannot contain a comma. Blank lines are skipped, a `\r\n` line end is accepted. Every
//! error names the file, the line (1 is the header) and, where there is one, the column (its
//! 1-based position and its name).

use std::path::{Path, PathBuf};
use thiserror::Error;

/// A data file that is not usable.
#[derive(Debug, Error)]
pub enum DataFileError {
    /// The file could not be read.
    #[error("{file}: cannot read: {cause}")]
    Io {
        /// The data file.
        file: PathBuf,
        /// The cause (quoted, not a `source`, as for the scenario's errors).
        cause: std::io::Error,
    },
    /// A whole line is wrong (a ragged row, a header that lacks a column, no data).
    #[error("{file}: line {line}: {problem}")]
    Line {
        /// The data file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// One cell is wrong (not a number, not finite, a label outside the allowed set, a column
    /// name that is not allowed).
    #[error("{file}: line {line}, column {column} (`{name}`): {problem}")]
    Cell {
        /// The data file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// 1-based column number.
        column: usize,
        /// The column's name from the header.
        name: String,
        /// What is wrong.
        problem: String,
    },
}

/// A data file read into memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The file it was read from.
    pub file: PathBuf,
    /// The column names, from the header.
    pub columns: Vec<String>,
    /// The samples: their 1-based line numbers and their cells.
    pub rows: Vec<(usize, Vec<f64>)>,
}

impl Table {
    /// Read and check a data file.
    pub fn read(file: &Path) -> Result<Table, DataFileError> {
        let text = std::fs::read_to_string(file).map_err(|cause| DataFileError::Io {
            file: file.to_path_buf(),
            cause,
        })?;
        Table::parse(file, &text)
    }

    /// Parse the text of a data file; `file` names it in errors.
    pub fn parse(file: &Path, text: &str) -> Result<Table, DataFileError> {
        let mut lines = text
            .split('\n')
            .enumerate()
            .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
            .filter(|(_, l)| !l.trim().is_empty());
        let line_error = |line, problem: String| DataFileError::Line {
            file: file.to_path_buf(),
            line,
            problem,
        };
        let Some((header_line, header)) = lines.next() else {
            return Err(line_error(
                1,
                "is empty: expected a header line of column names".into(),
            ));
        };
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        for (c, name) in columns.iter().enumerate() {
            let problem = if name.is_empty() {
                "the header has an empty column name".to_string()
            } else if columns[..c].contains(name) {
                "the header names this column twice".to_string()
            } else {
                continue;
            };
            return Err(DataFileError::Cell {
                file: file.to_path_buf(),
                line: header_line,
                column: c + 1,
                name: name.clone(),
                problem,
            });
        }
        let mut rows = Vec::new();
        for (line, text) in lines {
            let cells: Vec<&str> = text.split(',').collect();
            if cells.len() != columns.len() {
                return Err(line_error(
                    line,
                    format!(
                        "has {} cells, but the header has {} columns",
                        cells.len(),
                        columns.len()
                    ),
                ));
            }
            let mut row = Vec::with_capacity(cells.len());
            for (c, cell) in cells.iter().enumerate() {
                let cell = cell.trim();
                let problem = match cell.parse::<f64>() {
                    Ok(x) if x.is_finite() => {
                        row.push(x);
                        continue;
                    }
                    Ok(_) => format!("`{cell}` is not finite"),
                    Err(_) => format!("`{cell}` is not a number"),
                };
                return Err(DataFileError::Cell {
                    file: file.to_path_buf(),
                    line,
                    column: c + 1,
                    name: columns[c].clone(),
                    problem,
                });
            }
            rows.push((line, row));
        }
        Ok(Table {
            file: file.to_path_buf(),
            columns,
            rows,
        })
    }

    /// The 0-based index of the column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// An error about the cell of column `column` (0-based) on `line`.
    pub fn cell_error(&self, line: usize, column: usize, problem: String) -> DataFileError {
        DataFileError::Cell {
            file: self.file.clone(),
            line,
            column: column + 1,
            name: self.columns[column].clone(),
            problem,
        }
    }

    /// An error about a whole line.
    pub fn line_error(&self, line: usize, problem: String) -> DataFileError {
        DataFileError::Line {
            file: self.file.clone(),
            line,
            problem,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Table, DataFileError> {
        Table::parse(Path::new("d/agent-1.csv"), text)
    }

    #[test]
    fn a_table_is_read_with_its_line_numbers() {
        let t = parse("a, b ,target\r\n1,2.5,0\n\n-3e-2 ,4,1\n").unwrap();
        assert_eq!(t.columns, ["a", "b", "target"]);
        assert_eq!(
            t.rows,
            vec![(2, vec![1.0, 2.5, 0.0]), (4, vec![-0.03, 4.0, 1.0])]
        );
        assert_eq!(t.column("target"), Some(2));
        assert_eq!(t.column("c"), None);
    }

    #[test]
    fn every_error_names_the_file_line_and_column() {
        for (text, words) in [
            ("", "d/agent-1.csv: line 1: is empty"),
            (
                "a,b\n1,2\n3\n",
                "d/agent-1.csv: line 3: has 1 cells, but the header has 2",
            ),
            (
                "a,b\n1,2\n3,x1\n",
                "d/agent-1.csv: line 3, column 2 (`b`): `x1` is not a number",
            ),
            (
                "a,b\n1,2\n\n3,4\nNaN,1\n",
                "d/agent-1.csv: line 5, column 1 (`a`): `NaN` is not finite",
            ),
            (
                "a,b\n1,inf\n",
                "d/agent-1.csv: line 2, column 2 (`b`): `inf` is not finite",
            ),
            (
                "a,,b\n",
                "line 1, column 2 (``): the header has an empty column name",
            ),
            (
                "a,b,a\n",
                "line 1, column 3 (`a`): the header names this column twice",
            ),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(words), "{text:?}: {e}");
        }
        let e = Table::read(Path::new("no/such/file.csv")).unwrap_err();
        assert!(
            e.to_string().starts_with("no/such/file.csv: cannot read: "),
            "{e}"
        );
    }
}
