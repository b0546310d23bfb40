//! Errors of the model format: a kind for programs and a message (with a hint) for people.

use std::fmt;

/// What was wrong with a model document.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FormatErrorKind {
    /// The bytes are not a gazeskin model (wrong magic, or not MessagePack at all).
    NotAModel,
    /// The format or gaze-layout version is one this build does not read.
    UnsupportedVersion,
    /// The document ends early, has trailing bytes, or a field has the wrong type.
    Malformed,
    /// Arrays whose lengths do not fit together.
    Shape,
    /// A NaN or infinite number.
    NonFinite,
    /// A value outside its documented range (other than non-finite numbers).
    OutOfRange,
}

/// An error reading or checking a model document.
#[derive(Clone, Debug, PartialEq)]
pub struct FormatError {
    kind: FormatErrorKind,
    message: String,
}

impl FormatError {
    /// A new error; `message` is lower case with no trailing period and says what to do about it.
    pub fn new(kind: FormatErrorKind, message: impl Into<String>) -> FormatError {
        FormatError { kind, message: message.into() }
    }

    /// What kind of problem this is.
    pub fn kind(&self) -> FormatErrorKind {
        self.kind
    }

    /// The message (also what `Display` prints).
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for FormatError {}

/// `text` for an error message about untrusted input: itself when it has at most `max_chars` characters,
/// else its first `max_chars` followed by how many more there were, so that a sender cannot make a message
/// (and the response or log line that carries it) as long as their upload.
pub fn excerpt(text: &str, max_chars: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max_chars) {
        None => text.into(),
        Some((cut, _)) => format!("{}... ({} more characters)", &text[..cut], text[cut..].chars().count()).into(),
    }
}

#[cfg(test)]
mod tests {
    use super::excerpt;

    #[test]
    fn excerpt_keeps_short_text_and_cuts_long_text_at_a_char_boundary() {
        assert_eq!(excerpt("magic", 8), "magic");
        assert_eq!(excerpt("\u{e9}\u{e9}\u{e9}", 2), "\u{e9}\u{e9}... (1 more characters)");
    }
}
