//! A small delimited-text reader for the recording importers: lines with numbers, columns in characters.

use super::error::{ImportError, ImportErrorKind};

/// One field of a line with its 1-based character column.
#[derive(Clone, Copy, Debug)]
pub(super) struct Field<'a> {
    pub(super) text: &'a str,
    pub(super) column: usize,
}

/// Longest excerpt of the input an error message quotes, in characters: a field or a name of a 50 MB
/// one-line file must not make a 50 MB message.
pub(super) const MAX_EXCERPT_CHARS: usize = 200;

/// `text` for an error message: itself when it has at most [`MAX_EXCERPT_CHARS`] characters, else its
/// first ones followed by how many more there are ([`crate::error::excerpt`]).
pub(super) fn excerpt(text: &str) -> std::borrow::Cow<'_, str> {
    crate::error::excerpt(text, MAX_EXCERPT_CHARS)
}

/// Non-empty, non-comment lines (`#` starts a comment line) with their 1-based numbers; comment lines
/// separately. A UTF-8 byte-order mark at the start (what Windows tools write) is skipped.
pub(super) fn lines(text: &str) -> (Vec<(usize, &str)>, Vec<&str>) {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut data = Vec::new();
    let mut comments = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.strip_suffix('\r').unwrap_or(line);
        let trimmed = line.trim();
        if trimmed.is_empty() {
            continue;
        }
        if let Some(c) = trimmed.strip_prefix('#') {
            comments.push(c);
        } else {
            data.push((i + 1, line));
        }
    }
    (data, comments)
}

/// Tab when the header has one, else semicolon when it has one and no comma, else comma.
pub(super) fn detect_delimiter(header: &str) -> char {
    if header.contains('\t') {
        '\t'
    } else if header.contains(';') && !header.contains(',') {
        ';'
    } else {
        ','
    }
}

/// Splits a line at `delimiter` (no quoting), trimming spaces around fields.
pub(super) fn split(line: &str, delimiter: char) -> Vec<Field<'_>> {
    let mut out = Vec::new();
    let mut column = 1;
    for part in line.split(delimiter) {
        let lead = part.chars().take_while(|c| c.is_whitespace()).count();
        out.push(Field { text: part.trim(), column: column + lead });
        column += part.chars().count() + 1;
    }
    out
}

/// Whether the last line `line` of `text` was cut off mid-way (a recorder stopped while writing): fewer
/// fields than the header's `n_fields`, or no line break after it.
pub(super) fn is_cut_off(text: &str, line: &str, delimiter: char, n_fields: usize) -> bool {
    split(line, delimiter).len() < n_fields || !text.ends_with('\n')
}

/// Splits a data line and checks its field count against the header's.
pub(super) fn split_checked<'a>(
    line_no: usize,
    line: &'a str,
    delimiter: char,
    n_header: usize,
) -> Result<Vec<Field<'a>>, ImportError> {
    let fields = split(line, delimiter);
    if fields.len() != n_header {
        let column = if fields.len() > n_header { fields[n_header].column } else { line.chars().count() + 1 };
        let d = if delimiter == '\t' { "tab".to_owned() } else { format!("'{delimiter}'") };
        return Err(ImportError::new(
            ImportErrorKind::FieldCount,
            line_no,
            column,
            format!(
                "{} fields where the header has {n_header}; give every line one {d}-separated field per header \
                 column",
                fields.len()
            ),
        ));
    }
    Ok(fields)
}

/// The field as a finite number.
pub(super) fn number(line_no: usize, field: Field<'_>, name: &str) -> Result<f64, ImportError> {
    let v: f64 = field.text.parse().map_err(|_| {
        ImportError::new(
            ImportErrorKind::NotANumber,
            line_no,
            field.column,
            format!(
                "{} is \"{}\", not a number; write a decimal number such as 12.5",
                excerpt(name),
                excerpt(field.text)
            ),
        )
    })?;
    if !v.is_finite() {
        return Err(ImportError::new(
            ImportErrorKind::OutOfRange,
            line_no,
            field.column,
            format!("{} is {}; write a finite number", excerpt(name), excerpt(field.text)),
        ));
    }
    Ok(v)
}

/// The field as a number, `None` for a missing value (empty, `nan`, `-`).
pub(super) fn optional_number(line_no: usize, field: Field<'_>, name: &str) -> Result<Option<f64>, ImportError> {
    let t = field.text;
    if t.is_empty() || t == "-" || t.eq_ignore_ascii_case("nan") || t.eq_ignore_ascii_case("na") {
        return Ok(None);
    }
    number(line_no, field, name).map(Some)
}
