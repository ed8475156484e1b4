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
//!
//! The modules, each piece of mathematics in one of them (imports go down this list,
//! never up):
//! * [`estimator`]: [`Method`], the streaming [`Estimator`] and [`estimate_into`], the
//!   dispatch over the deterministic filters;
//! * [`likelihood`]: what identification needs: the ukf's innovations alone, and
//!   forward-mode sensitivities of them and of the clean output;
//! * [`filter`]: the paper's switched Kalman filters ([`Filter`], [`SwitchedMethod`]);
//! * [`track`] over [`unscented`]: the augmented unscented filter and the backlash
//!   tracker;
// (the links to the particle filters resolve only where they are built, with `std`)
#![cfg_attr(feature = "std", doc = " * [`particle`]: the bootstrap and the Rao-Blackwellised particle filters over shared")]
#![cfg_attr(not(feature = "std"), doc = " * `particle`: the bootstrap and the Rao-Blackwellised particle filters over shared")]
//!   weighting and resampling (needs `std`, so not in this build without it);
//! * [`step`]: what every filter's step shares (the checks, the [`FilterState`] trait,
//!   the batch rows [`EstimateOut`]);
//! * [`kalman`]: the one Kalman measurement update and the selection of the observed
//!   outputs;
//! * [`simulate`]: the noisy and the clean system, with fixed or per-step backlash
//!   half-widths; [`recursive`]: the recursive pseudo-linear least squares of the
//!   identification;
//! * [`model`], [`backlash`], [`linalg`], [`rng`], [`error`]: the model, the backlash
//!   operator, small dense algebra, the seeded generator, the error type.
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
pub mod estimator;
pub mod filter;
pub mod kalman;
pub mod likelihood;
pub mod linalg;
pub mod model;
#[cfg(feature = "std")]
pub mod particle;
#[cfg(all(test, feature = "std"))]
mod proptests;
pub mod recursive;
pub mod rng;
pub mod simulate;
pub mod step;
pub mod track;
pub mod unscented;

pub use backlash::{Backlash, Zone, M2_FLOOR};
pub use error::Error;
pub use estimator::{estimate_into, Estimator, Method};
pub use filter::{Filter, SwitchedMethod, NO_ZONE};
pub use kalman::{KalmanScratch, Measurement, Observed};
pub use likelihood::{clean_output_tangent_into, ukf_innovations_into, ukf_tangent_into, TangentOut, Tangents, MAX_DIRECTIONS};
pub use model::{Model, ModelSpec};
#[cfg(feature = "std")]
pub use particle::filter::{particle_estimate_into, ParticleConfig, ParticleFilter, ParticleMethod};
#[cfg(feature = "std")]
pub use particle::MAX_PARTICLES;
pub use recursive::{RecursiveConfig, RecursivePls, MAX_REGRESSORS};
pub use rng::{Rng, Ziggurat};
pub use simulate::{clean_output_into, simulate_from_into, simulate_into, simulate_wear_from_into, simulate_wear_into, SimState,
                   SimulateOut, Wear};
pub use step::{EstimateOut, FilterState};
pub use track::{track_into, TrackConfig, TrackOut, Tracker};
pub use unscented::{Param, UnscentedFilter};

/// Largest number of states (n1 + n2) a model may have.
pub const MAX_STATES: usize = 16;
/// Largest number of measured outputs p.
pub const MAX_OUTPUTS: usize = 4;
/// Largest number of backlash parameters the tracker carries as states (d1, d2, m2).
pub const MAX_PARAMS: usize = 3;
