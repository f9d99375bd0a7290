//! Reading the project's CSV files (recordings, obstacle sets, demonstrations, the shipped
//! world tables): RFC 4180 through the `csv` crate, one row at a time with its line number,
//! so that every reader's errors name the file, the line and the column alike.

use std::fmt;

/// One row of a table: its 1-based line and its fields (read trimmed of surrounding
/// whitespace).
#[derive(Debug, Clone)]
pub struct Row {
    /// Line the row starts on (1-based).
    pub line: usize,
    record: csv::StringRecord,
}

impl Row {
    /// Number of fields.
    pub fn len(&self) -> usize {
        self.record.len()
    }

    /// Whether the row has no fields.
    pub fn is_empty(&self) -> bool {
        self.record.is_empty()
    }

    /// Field `i`, trimmed ("" past the end).
    pub fn get(&self, i: usize) -> &str {
        self.record.get(i).unwrap_or("").trim()
    }

    /// The fields, trimmed.
    pub fn fields(&self) -> impl Iterator<Item = &str> {
        self.record.iter().map(str::trim)
    }

    /// The row as its fields joined by commas (what a header is compared as).
    pub fn joined(&self) -> String {
        self.fields().collect::<Vec<_>>().join(",")
    }
}

/// Text that is not CSV (an unterminated quote, invalid UTF-8 in a field).
#[derive(Debug, Clone, PartialEq)]
pub struct TableError {
    /// Line of the problem (1-based).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for TableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for TableError {}

/// The rows of CSV `text`, the header line first, in order; lines that are empty or hold only
/// whitespace are skipped (a reader that refuses gaps sees them in the line numbers), and a
/// leading byte-order mark is dropped. Rows may have any number of fields: the reader checks
/// the count it expects.
pub fn rows(text: &str) -> impl Iterator<Item = Result<Row, TableError>> + '_ {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    // Lines are counted here from the records' byte offsets: the reader's own line count
    // runs one short after a CRLF line end (its record then starts at the `\n`, which the
    // skip below steps over).
    let (mut counted_to, mut line) = (0usize, 1usize);
    let mut line_at = move |byte: usize| {
        let mut byte = byte.min(text.len());
        while matches!(text.as_bytes().get(byte), Some(b'\r' | b'\n')) {
            byte += 1;
        }
        if byte > counted_to {
            line += text.as_bytes()[counted_to..byte]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            counted_to = byte;
        }
        line
    };
    let mut done = false;
    std::iter::from_fn(move || {
        while !done {
            let mut record = csv::StringRecord::new();
            match reader.read_record(&mut record) {
                Ok(false) => done = true,
                Ok(true) => {
                    let line = line_at(record.position().map_or(0, |p| p.byte() as usize));
                    if record.iter().all(|f| f.trim().is_empty()) {
                        continue;
                    }
                    return Some(Ok(Row { line, record }));
                }
                Err(e) => {
                    done = true;
                    let line = line_at(e.position().map_or(0, |p| p.byte() as usize));
                    return Some(Err(TableError {
                        line,
                        message: e.to_string(),
                    }));
                }
            }
        }
        None
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_carry_their_lines_and_trimmed_fields() {
        let text = "\u{feff}a,b,c\n1, 2 ,3\n\n   \n\"x,y\",\"q\"\"uote\",z\r\n4,5\n";
        let rows: Vec<Row> = rows(text).collect::<Result<_, _>>().unwrap();
        assert_eq!(rows.len(), 4);
        assert_eq!((rows[0].line, rows[0].joined()), (1, "a,b,c".to_string()));
        assert_eq!((rows[1].line, rows[1].get(1)), (2, "2"));
        // Blank and whitespace-only lines are skipped; the next row keeps its own line.
        assert_eq!(rows[2].line, 5);
        assert_eq!(
            rows[2].fields().collect::<Vec<_>>(),
            ["x,y", "q\"uote", "z"]
        );
        assert_eq!((rows[3].line, rows[3].len(), rows[3].get(7)), (6, 2, ""));
        assert_eq!(super::rows("").count(), 0);
    }

    #[test]
    fn a_quoted_line_break_stays_in_its_field_and_the_lines_count_on() {
        let rows: Vec<Row> = rows("a,b\n\"two\nlines\",2\n3,4\n")
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(rows[1].get(0), "two\nlines");
        assert_eq!((rows[1].line, rows[2].line), (2, 4));
    }
}
