//! The one error type of the core. The binding layer maps it to Python exceptions.

use thiserror::Error;

/// Everything that can go wrong in the pure-Rust core.
///
/// Each variant names the offending argument so that the message reaching Python tells the
/// user what to fix and what the valid range is.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum KrangError {
    /// An argument is outside its valid range (non-finite, negative, wrong size, ...).
    #[error("invalid {name}: {reason}")]
    InvalidArgument {
        /// The argument, by the name the caller knows it by.
        name: String,
        /// What is wrong and what the valid range is.
        reason: String,
    },
    /// Matrix arguments whose shapes do not fit together.
    #[error("shape mismatch for {name}: expected {expected}, got {got}")]
    Shape {
        /// The argument, by the name the caller knows it by.
        name: String,
        /// The shape it must have.
        expected: String,
        /// The shape it has.
        got: String,
    },
    /// A numerical procedure (Riccati solver, matrix inverse, ...) did not succeed.
    #[error("{0}")]
    Numerical(String),
    /// Something the core needs from the system (threads) could not be had.
    #[error("{0}")]
    Resource(String),
    /// A buffer whose size the caller chose could not be allocated; the message names the
    /// argument that sized it.
    #[error("{0}")]
    OutOfMemory(String),
    /// A long call stopped early because its caller asked it to (Ctrl-C in Python).
    #[error("interrupted")]
    Interrupted,
    /// An object that an interrupted call left part-way must be reset before this call.
    #[error("{0}")]
    NeedsReset(String),
}

impl KrangError {
    /// Shorthand for [`KrangError::InvalidArgument`].
    pub fn invalid(name: impl Into<String>, reason: impl Into<String>) -> Self {
        KrangError::InvalidArgument { name: name.into(), reason: reason.into() }
    }

    /// Shorthand for [`KrangError::Shape`].
    pub fn shape(name: impl Into<String>, expected: impl Into<String>, got: impl Into<String>) -> Self {
        KrangError::Shape { name: name.into(), expected: expected.into(), got: got.into() }
    }
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, KrangError>;
