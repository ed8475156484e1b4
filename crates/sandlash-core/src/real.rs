//! The real type of the filters' arithmetic, [`Real`]: `f64`, or `f32` with the
//! feature `f32` (for a microcontroller whose FPU is single precision), and the few
//! functions and tolerances that depend on it.
//!
//! The tolerances of the f64 build are the crate's tuned values, unchanged; the f32
//! build scales each one to its precision (named below with the reason), so that a
//! check means the same thing: "rounding" is rounding of the type in use.

/// The real type of the model, the filters, the tracker and the algebra under them.
#[cfg(not(feature = "f32"))]
pub type Real = f64;
/// The real type of the model, the filters, the tracker and the algebra under them.
#[cfg(feature = "f32")]
pub type Real = f32;

/// Square root (the hardware's with `std`, libm's without).
#[inline(always)]
pub fn sqrt(x: Real) -> Real {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(all(not(feature = "std"), not(feature = "f32")))]
    {
        libm::sqrt(x)
    }
    #[cfg(all(not(feature = "std"), feature = "f32"))]
    {
        libm::sqrtf(x)
    }
}

/// Natural logarithm.
#[inline]
pub fn ln(x: Real) -> Real {
    #[cfg(not(feature = "f32"))]
    {
        libm::log(x)
    }
    #[cfg(feature = "f32")]
    {
        libm::logf(x)
    }
}

/// Exponential.
#[inline]
pub fn exp(x: Real) -> Real {
    #[cfg(not(feature = "f32"))]
    {
        libm::exp(x)
    }
    #[cfg(feature = "f32")]
    {
        libm::expf(x)
    }
}

/// The relative asymmetry |S - S'| / |S| above which a matrix that must be symmetric
/// (Q, R, P0, the tracker's prior) is refused: 1e-12 in f64, 1e-5 in f32 (about a
/// hundred roundings of either).
#[cfg(not(feature = "f32"))]
pub const ASYMMETRY_TOL: Real = 1e-12;
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const ASYMMETRY_TOL: Real = 1e-5;

/// How negative (relative to the largest diagonal entry) a pivot of a positive
/// semidefinite matrix may come out from rounding: 1e-10 in f64, 1e-5 in f32.
#[cfg(not(feature = "f32"))]
pub const PSD_NEG_TOL: Real = 1e-10;
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const PSD_NEG_TOL: Real = 1e-5;

/// Relative size (against the largest diagonal entry) below which a pivot counts as
/// zero: 1e-13 in f64 (about 450 roundings), 5e-5 in f32 (as many).
#[cfg(not(feature = "f32"))]
pub const PIVOT_RTOL: Real = 1e-13;
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const PIVOT_RTOL: Real = 5e-5;

/// Where the predicted covariance formed as M M' + Q is factored directly: each
/// Cholesky pivot must keep more than this fraction of its diagonal entry, i.e.
/// forming P- must not have cost half the digits (1e-8 in f64, 3e-4 in f32, about
/// the square root of each one's rounding).
#[cfg(not(feature = "f32"))]
pub const CANCELLATION_TOL: Real = 1e-8;
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const CANCELLATION_TOL: Real = 3e-4;

/// The range of a squared norm that the orthogonal triangularisation squares without
/// scaling (outside it the row is scaled first): (1e-150, 1e150) in f64, (1e-30,
/// 1e30) in f32, well inside each one's range.
#[cfg(not(feature = "f32"))]
pub const SQUARE_RANGE: (Real, Real) = (1e-150, 1e150);
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const SQUARE_RANGE: (Real, Real) = (1e-30, 1e30);

/// The part of a row's squared norm below which a reflection drops it as rounding:
/// 1e-32 in f64 (a fifth of its rounding squared), 3e-15 in f32 (the same).
#[cfg(not(feature = "f32"))]
pub const NEGLIGIBLE_SQUARE: Real = 1e-32;
#[cfg(feature = "f32")]
#[allow(missing_docs)]
pub const NEGLIGIBLE_SQUARE: Real = 3e-15;
