//! The one error type of the core.

use core::fmt;

/// Why a core call refused its input or could not finish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Error {
    /// An array has the wrong length: `field` was expected to hold `expected` numbers.
    Dimension {
        /// The argument or model field at fault.
        field: &'static str,
        /// The length the other arguments imply.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A dimension exceeds the fixed capacity of the core.
    TooLarge {
        /// The dimension at fault.
        field: &'static str,
        /// The largest value supported.
        max: usize,
        /// The value given.
        got: usize,
    },
    /// A number that must be finite is not (NaN or infinite).
    NonFinite {
        /// The argument or field at fault.
        field: &'static str,
        /// The flat index of the first offending entry.
        index: usize,
    },
    /// A parameter violates its constraint (`reason` says which).
    Invalid {
        /// The argument or field at fault.
        field: &'static str,
        /// What was expected.
        reason: &'static str,
    },
    /// A matrix that must be positive definite is not (numerically) at time step `step`.
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
        /// The time step at which it happened.
        step: usize,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Dimension { field, expected, got } => {
                write!(f, "{field} has {got} entries, expected {expected}")
            }
            Error::TooLarge { field, max, got } => {
                write!(f, "{field} is {got}, at most {max} is supported")
            }
            Error::NonFinite { field, index } => {
                write!(f, "{field} has a non-finite entry at flat index {index}")
            }
            Error::Invalid { field, reason } => write!(f, "{field} {reason}"),
            Error::NotPositiveDefinite { what, step } => {
                write!(f, "{what} is not positive definite at step {step}")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}
