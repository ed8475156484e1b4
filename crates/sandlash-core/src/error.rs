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
    /// A run diverged: a value it computes became non-finite (an overflow to infinity,
    /// or a NaN) at time step `step`.
    Diverged {
        /// The run: "simulate", or the method ("mkf", "skf", "kf", "ukf", "pf", "rbpf",
        /// "track").
        run: &'static str,
        /// What became non-finite: "state", "output", "estimate", "covariance", ...
        quantity: &'static str,
        /// The time step at which it happened.
        step: usize,
        /// Whether an entry overflowed to infinity (else a NaN appeared).
        overflow: bool,
        /// The spectral radii of A11 (L1) and A22 (L2), for the message.
        radius: [f64; 2],
    },
}

impl Error {
    /// The [`Error::Diverged`] of run `run` at step `step` for the non-finite values
    /// `values` of `quantity`, with the spectral radii of the model's L1 and L2.
    pub(crate) fn diverged(m: &crate::Model, run: &'static str, quantity: &'static str, step: usize,
                           values: &[crate::Real]) -> Error {
        let overflow = values.iter().any(|v| v.is_infinite());
        // (the identity in the f64 build, a widening in the f32 one)
        #[allow(clippy::useless_conversion)]
        let radius = m.spectral_radii().map(f64::from);
        Error::Diverged { run, quantity, step, overflow, radius }
    }
}

/// Whether every entry of `v` is finite.
#[inline(always)]
pub(crate) fn all_finite(v: &[crate::Real]) -> bool {
    // a sum of finite numbers can overflow, so test each (the loop vectorises)
    v.iter().fold(true, |ok, x| ok & x.is_finite())
}

/// Four significant digits, for messages.
fn sig4(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    let e = libm::floor(libm::log10(libm::fabs(x)));
    let scale = libm::pow(10.0, 3.0 - e);
    libm::round(x * scale) / scale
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
            Error::Diverged { run, quantity, step, overflow, radius } => {
                let cause = if overflow { "an entry overflowed to infinity" } else { "an entry became NaN" };
                let subject = if run == "simulate" { "system" } else { "model" };
                write!(f, "{run}: the {quantity} became non-finite at step {step} ({cause}); ")?;
                let (r1, r2) = (sig4(radius[0]), sig4(radius[1]));
                match (radius[0] > 1.0, radius[1] > 1.0) {
                    (true, false) => write!(f, "the {subject} is unstable (L1's spectral radius {r1})"),
                    (false, true) => write!(f, "the {subject} is unstable (L2's spectral radius {r2})"),
                    (true, true) => write!(f, "the {subject} is unstable (spectral radii: L1 {r1}, L2 {r2})"),
                    (false, false) => write!(
                        f,
                        "L1 and L2 are not unstable (spectral radii {r1} and {r2}): the input, the data or the prior drove it there"
                    ),
                }
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}
