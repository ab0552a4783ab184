//! Typed errors of the navigation core: every bad input is named, never a panic or NaN.

use thiserror::Error;

/// What can go wrong in the pure navigation core.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// Fewer points (or poses) than the method needs.
    #[error("{what}: need at least {needed}, got {got}")]
    TooFew {
        /// What was counted (e.g. "points", "poses").
        what: &'static str,
        /// The minimum the method needs.
        needed: usize,
        /// How many were given.
        got: usize,
    },
    /// Two paired sets of different length.
    #[error("point counts differ: {fixed} fixed vs {moving} moving")]
    CountMismatch {
        /// Length of the fixed set.
        fixed: usize,
        /// Length of the moving set.
        moving: usize,
    },
    /// A NaN or infinite value in the input.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where the value was found.
        what: &'static str,
    },
    /// The input is geometrically degenerate (coincident, collinear, no spread).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// A matrix that should be a rigid transform is not.
    #[error("not a rigid transform: {0}")]
    NotRigid(String),
    /// A setting that cannot work (out of its range).
    #[error("invalid setting: {0}")]
    InvalidSetting(String),
    /// A setting that is not a finite number in its range.
    #[error(transparent)]
    OutOfRange(#[from] crate::finite::OutOfRange),
    /// A calibration refused by its quality gates.
    #[error("calibration refused: {0}")]
    Refused(String),
    /// A transform that the frame graph cannot chain.
    #[error("missing transform {0}")]
    MissingTransform(String),
    /// Text that could not be parsed.
    #[error("parse error: {0}")]
    Parse(String),
    /// Text that could not be parsed, at a known line (1-based).
    #[error("line {line}: {message}")]
    Syntax {
        /// 1-based line number in the parsed text.
        line: usize,
        /// What is wrong on that line.
        message: String,
    },
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Fails with [`CoreError::NonFinite`] unless every value is finite.
pub fn ensure_finite<'a>(
    what: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(CoreError::NonFinite { what })
    }
}
