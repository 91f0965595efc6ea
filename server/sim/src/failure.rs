//! Why a command failed, as its exit code and the JSON error object it prints: the type the
//! commands (`cli`) and the libraries they call (`identify`) share, below both.

/// A command's failure: its exit code and the JSON error object.
#[derive(Debug)]
pub struct Failure {
    /// Process exit code.
    pub code: u8,
    /// `kind` in the JSON error.
    pub kind: &'static str,
    /// Human-readable explanation.
    pub message: String,
}

impl Failure {
    /// Exit 2: the arguments are wrong.
    pub fn usage(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            kind: "usage",
            message: message.into(),
        }
    }

    /// Exit 1: an input file or its data cannot be used.
    pub fn input(kind: &'static str, message: impl Into<String>) -> Self {
        Self {
            code: 1,
            kind,
            message: message.into(),
        }
    }
}
