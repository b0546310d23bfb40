//! The one error type of the animation importers: what is wrong, where (line and column) and how to fix it.

/// What kind of problem an imported file has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ImportErrorKind {
    /// The text is not valid JSON, or a CSV line cannot be split.
    Syntax,
    /// The file has no header line (or no data after it).
    Empty,
    /// A column or field the format needs is missing.
    MissingColumn,
    /// A name the format does not know (channel, field, interpolation).
    UnknownName,
    /// A name given twice.
    Duplicate,
    /// A data line has more or fewer fields than the header.
    FieldCount,
    /// A field that should hold a number (or a timecode) does not.
    NotANumber,
    /// A number that is not finite or outside its documented range.
    OutOfRange,
    /// Times that do not increase from one line (or key) to the next.
    NotIncreasing,
    /// A format tag or version this build does not read.
    Unsupported,
}

/// Something an importer put right rather than refuse the file for (a final line cut off mid-way, a junk
/// last sample), with the 1-based line it concerns.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ImportWarning {
    /// The 1-based line.
    pub line: usize,
    /// What was done and why, lower case.
    pub message: String,
}

/// Longest message an [`ImportError`] keeps, in characters (a safety net behind the importers' own
/// excerpts of the input, which are at most 200 characters each).
const MAX_MESSAGE_CHARS: usize = 1000;

/// An error importing an animation file, with the 1-based line and column (in characters) of the problem.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}, column {column}: {message}")]
pub struct ImportError {
    kind: ImportErrorKind,
    line: usize,
    column: usize,
    message: String,
}

impl ImportError {
    /// A new error; `message` is lower case with no trailing period and says how to fix the file.
    /// Messages longer than 1000 characters are cut there (with "...").
    pub fn new(kind: ImportErrorKind, line: usize, column: usize, message: impl Into<String>) -> ImportError {
        let mut message = message.into();
        if let Some((cut, _)) = message.char_indices().nth(MAX_MESSAGE_CHARS) {
            message.truncate(cut);
            message.push_str("...");
        }
        ImportError { kind, line, column, message }
    }

    /// What kind of problem this is.
    pub fn kind(&self) -> ImportErrorKind {
        self.kind
    }

    /// The 1-based line of the problem.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The 1-based column (in characters) of the problem.
    pub fn column(&self) -> usize {
        self.column
    }

    /// The message without the position.
    pub fn message(&self) -> &str {
        &self.message
    }
}
