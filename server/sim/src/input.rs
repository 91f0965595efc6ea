//! TOML input files (machines, scenarios): parsed into their serde form with the file, line
//! and field of any error.

use serde::de::DeserializeOwned;
use std::ops::Range;

/// A field of an input file that is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {location}field `{field}`: {reason}")]
pub struct FileError {
    /// The file, as named by the caller.
    pub file: String,
    /// `line N: ` when known, else empty.
    pub location: String,
    /// Path of the field, e.g. `joints[2].min_deg` (`(document)` for syntax errors).
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

impl FileError {
    /// An error at byte range `span` of `text` (its line, when known).
    pub fn new(
        file: &str,
        text: &str,
        span: Option<Range<usize>>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        let location = span
            .map(|s| format!("line {}: ", line_of(text, s.start)))
            .unwrap_or_default();
        Self {
            file: file.to_owned(),
            location,
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Parses `text` (named `file` in errors) into `T`, naming the field path and line of the
/// first error; unknown fields are errors where `T` denies them.
pub fn parse_toml<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, FileError> {
    let deserializer = toml::Deserializer::parse(text)
        .map_err(|e| FileError::new(file, text, e.span(), "(document)", e.message().trim()))?;
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        FileError::new(file, text, inner.span(), field, inner.message().trim())
    })
}

/// Where a named input is found: a built-in (its index in the list), or a file at that path.
pub enum Named {
    /// The built-in at this index.
    Builtin(usize),
    /// A file's text.
    File(String),
}

/// Why a name is neither a built-in nor a readable file.
pub struct Unknown {
    /// The built-ins' names, comma-separated.
    pub known: String,
    /// Why the file could not be read.
    pub reason: String,
}

/// The input `spec` names: the built-in of `builtins` of that name, else the file at that
/// path — the one lookup of machines and scenarios.
pub fn builtin_or_file(spec: &str, builtins: &[&str]) -> Result<Named, Unknown> {
    if let Some(index) = builtins.iter().position(|name| *name == spec) {
        return Ok(Named::Builtin(index));
    }
    std::fs::read_to_string(std::path::Path::new(spec))
        .map(Named::File)
        .map_err(|error| Unknown {
            known: builtins.join(", "),
            reason: error.to_string(),
        })
}

/// 1-based line of byte offset `at`.
fn line_of(text: &str, at: usize) -> usize {
    text.get(..at).map_or(0, |head| head.matches('\n').count()) + 1
}
