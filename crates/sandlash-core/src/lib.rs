//! Numerical core of sandlash: sandwich systems with backlash (L1 -> backlash -> L2),
//! their simulation and the switched Kalman filters of Li, Tan, Dong and Li,
//! *Modified Kalman filter-based state estimation for sandwich systems with backlash*.
//!
//! Every convention follows `shared/design/paper-notes.md` (cited below as "notes §n");
//! equation numbers `(n)` are the paper's.
//!
//! Design rules of this crate:
//! * no I/O, no Python, no global random number generator: noise comes in as data;
//! * matrices are small, dense, row-major and stored compactly (stride = number of
//!   columns) inside fixed-capacity arrays, so nothing here allocates: with the
//!   default `std` feature off the crate is `no_std`;
//! * the caller owns every output buffer; failure is an [`Error`] value, never a panic
//!   on user data.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
// Index loops mirror the equations (x[i] = sum_j A[i][j] x[j]) and stay readable.
#![allow(clippy::needless_range_loop)]

/// Evaluates `$body` with `$k` bound to the state dimension `$n` as a constant, one
/// copy per possible n: inside, the small loops over n unroll and lose their bounds
/// checks (several times faster for n = 4 than one copy with n at run time).
macro_rules! with_state_dim {
    ($n:expr, |$k:ident| $body:expr) => {{
        const _: () = assert!(crate::MAX_STATES == 16, "extend the list in with_state_dim");
        with_state_dim!(@arms $n, $k, $body, 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16)
    }};
    (@arms $n:expr, $k:ident, $body:expr, $($lit:literal)*) => {
        match $n {
            $($lit => {
                let $k: usize = $lit;
                $body
            })*
            _ => unreachable!("the state dimension is checked at construction"),
        }
    };
}

pub mod backlash;
pub mod error;
pub mod filter;
pub mod linalg;
pub mod model;
#[cfg(feature = "std")]
pub mod particle;
pub mod rng;
pub mod simulate;
pub mod track;
pub mod unscented;

pub use backlash::{Backlash, Zone};
pub use error::Error;
pub use filter::{estimate_into, EstimateOut, Estimator, Filter, Method};
pub use track::{track_into, TrackConfig, TrackOut, Tracker};
pub use unscented::{Param, UnscentedFilter, MAX_PARAMS};
pub use model::{Model, ModelSpec};
#[cfg(feature = "std")]
pub use particle::{particle_estimate_into, ParticleConfig, ParticleFilter, ParticleMethod, MAX_PARTICLES};
pub use rng::{Rng, Ziggurat};
pub use simulate::{clean_output_into, simulate_into, SimulateOut};

/// Largest number of states (n1 + n2) a model may have.
pub const MAX_STATES: usize = 16;
/// Largest number of measured outputs p.
pub const MAX_OUTPUTS: usize = 4;
