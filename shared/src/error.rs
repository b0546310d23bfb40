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
