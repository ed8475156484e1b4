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
/// copy per possible n (1 ..= [`MAX_STATES`]): inside, the small loops over n unroll
/// and lose their bounds checks (several times faster for n = 4 than one copy with n
/// at run time). A smaller capacity (the `max-states-*` features) compiles fewer copies.
#[cfg(any(feature = "max-states-16", not(any(feature = "max-states-8", feature = "max-states-4"))))]
macro_rules! with_state_dim {
    ($n:expr, |$k:ident| $body:expr) => {{
        const _: () = assert!(crate::MAX_STATES == 16, "the arms of with_state_dim must match MAX_STATES");
        state_dim_arms!($n, $k, $body, 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16)
    }};
}
#[cfg(all(not(feature = "max-states-16"), feature = "max-states-8"))]
macro_rules! with_state_dim {
    ($n:expr, |$k:ident| $body:expr) => {{
        const _: () = assert!(crate::MAX_STATES == 8, "the arms of with_state_dim must match MAX_STATES");
        state_dim_arms!($n, $k, $body, 1 2 3 4 5 6 7 8)
    }};
}
#[cfg(all(not(feature = "max-states-16"), not(feature = "max-states-8"), feature = "max-states-4"))]
macro_rules! with_state_dim {
    ($n:expr, |$k:ident| $body:expr) => {{
        const _: () = assert!(crate::MAX_STATES == 4, "the arms of with_state_dim must match MAX_STATES");
        state_dim_arms!($n, $k, $body, 1 2 3 4)
    }};
}
macro_rules! state_dim_arms {
    ($n:expr, $k:ident, $body:expr, $($lit:literal)*) => {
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
// identification, simulation and the particle filters are f64 only: the f32 build is
// the filters' firmware build (docs/firmware.md)
#[cfg(not(feature = "f32"))]
pub mod likelihood;
pub mod linalg;
pub mod model;
#[cfg(all(feature = "std", not(feature = "f32")))]
pub mod particle;
#[cfg(all(test, feature = "std", not(feature = "f32")))]
mod proptests;
pub mod real;
#[cfg(not(feature = "f32"))]
pub mod recursive;
#[cfg(not(feature = "f32"))]
pub mod rng;
#[cfg(not(feature = "f32"))]
pub mod simulate;
pub mod step;
pub mod track;
pub mod unscented;

pub use backlash::{Backlash, Zone, M2_FLOOR};
pub use error::Error;
pub use estimator::{estimate_into, Estimator, Method};
pub use filter::{Filter, SwitchedMethod, NO_ZONE};
pub use kalman::{KalmanScratch, Measurement, Observed};
#[cfg(not(feature = "f32"))]
pub use likelihood::{clean_output_tangent_into, ukf_innovations_into, ukf_tangent_into, TangentOut, Tangents, MAX_DIRECTIONS};
pub use model::{Model, ModelSpec};
#[cfg(all(feature = "std", not(feature = "f32")))]
pub use particle::filter::{particle_estimate_into, ParticleConfig, ParticleFilter, ParticleMethod};
#[cfg(all(feature = "std", not(feature = "f32")))]
pub use particle::MAX_PARTICLES;
pub use real::Real;
#[cfg(not(feature = "f32"))]
pub use recursive::{RecursiveConfig, RecursivePls, MAX_REGRESSORS};
#[cfg(not(feature = "f32"))]
pub use rng::{Rng, Ziggurat};
#[cfg(not(feature = "f32"))]
pub use simulate::{clean_output_into, simulate_from_into, simulate_into, simulate_wear_from_into, simulate_wear_into, SimState,
                   SimulateOut, Wear};
pub use step::{EstimateOut, FilterState};
pub use track::{track_into, TrackConfig, TrackOut, Tracker};
pub use unscented::{Param, UnscentedFilter};

/// Largest number of states (n1 + n2) a model may have: 16, or the capacity a
/// firmware build chose with the features `max-states-8` or `max-states-4`. The
/// features are additive in the only safe direction: the largest capacity enabled
/// wins (`max-states-16`, in the default features, pins 16 whatever else a dependency
/// enables), and with none of them it is 16.
pub const MAX_STATES: usize = if cfg!(feature = "max-states-16") {
    16
} else if cfg!(feature = "max-states-8") {
    8
} else if cfg!(feature = "max-states-4") {
    4
} else {
    16
};
/// Largest number of measured outputs p: 4, or 2 or 1 with the features
/// `max-outputs-2`, `max-outputs-1` (the largest enabled wins, as for
/// [`MAX_STATES`]).
pub const MAX_OUTPUTS: usize = if cfg!(feature = "max-outputs-4") {
    4
} else if cfg!(feature = "max-outputs-2") {
    2
} else if cfg!(feature = "max-outputs-1") {
    1
} else {
    4
};
/// Largest number of backlash parameters the tracker carries as states (d1, d2, m2).
pub const MAX_PARAMS: usize = 3;

// The firmware footprint of issue 13: a switched filter (mkf, skf, kf) for the paper's
// n = 4, p = 1 holds at most 1 KB, checked wherever the crate is built with that
// capacity (`--no-default-features --features max-states-4,max-outputs-1`).
const _: () = assert!(
    !(MAX_STATES == 4 && MAX_OUTPUTS == 1) || core::mem::size_of::<Filter>() <= 1024,
    "a Filter of 4 states and 1 output must fit in 1 KB"
);

#[cfg(test)]
mod firmware_footprint {
    extern crate std;
    use super::*;
    use core::mem::size_of;

    /// The sizes of the states at this build's capacity, printed (`--nocapture`), and
    /// the 1 KB bound of a 4-state, 1-output filter asserted.
    #[test]
    fn state_sizes_at_this_capacity() {
        let real = size_of::<Real>();
        std::println!(
            "capacity {MAX_STATES} states, {MAX_OUTPUTS} outputs, {real}-byte reals: Filter {} B, UnscentedFilter {} B, \
             Tracker {} B, Model {} B, Estimator {} B",
            size_of::<Filter>(),
            size_of::<UnscentedFilter>(),
            size_of::<Tracker>(),
            size_of::<Model>(),
            size_of::<Estimator>()
        );
        // a Filter holds at least its state: x̂ (n), the factor L and P (n x n each)
        assert!(size_of::<Filter>() >= real * (MAX_STATES + 2 * MAX_STATES * MAX_STATES));
        if MAX_STATES == 4 && MAX_OUTPUTS == 1 {
            assert!(size_of::<Filter>() <= 1024, "Filter is {} B", size_of::<Filter>());
        }
    }

    /// One state or output beyond this build's capacity is refused as too large, with
    /// the capacity in the error.
    #[test]
    fn a_model_beyond_the_capacity_is_refused() {
        let (n1, n2) = (MAX_STATES / 2 + 1, MAX_STATES - MAX_STATES / 2);
        let eye = |n: usize| -> [Real; 400] { core::array::from_fn(|i| if i < n * n && i % (n + 1) == 0 { 1.0 } else { 0.0 }) };
        let (a11, a22, q) = (eye(n1), eye(n2), eye(n1 + n2));
        let ones = [1.0 as Real; 16];
        let spec = ModelSpec { n1, n2, p: 1, p1: 0, a11: &a11[..n1 * n1], b11: &ones[..n1], c1: &ones[..n1],
                               backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.0, d2: 0.0, v0: 0.0 }, a22: &a22[..n2 * n2],
                               b22: &ones[..n2], cy1: &[], c2: &ones[..n2], offset: &[0.0], q: &q[..(n1 + n2) * (n1 + n2)],
                               r: &[1.0] };
        assert_eq!(Model::new(&spec).unwrap_err(), Error::TooLarge { field: "n1 + n2", max: MAX_STATES, got: MAX_STATES + 1 });
        let p = MAX_OUTPUTS + 1;
        let r = eye(p);
        let c2 = [1.0 as Real; 64];
        let spec = ModelSpec { n1: 1, n2: 1, p, p1: 0, a11: &[0.5], b11: &[1.0], c1: &[1.0], a22: &[0.5], b22: &[1.0], c2: &c2[..p],
                               offset: &ones[..p], q: &q[..4], r: &r[..p * p], ..spec };
        assert_eq!(Model::new(&spec).unwrap_err(), Error::TooLarge { field: "p", max: MAX_OUTPUTS, got: p });
    }
}

/// The f32 build against an independent f64 computation: the conventional KF (kf, the
/// linear cascade with v = o) of the paper's simulation example run in f32 by the
/// crate, and the textbook covariance-form Kalman filter in f64 here, on the same
/// record.
#[cfg(all(test, feature = "f32"))]
mod firmware_f32 {
    use super::*;

    #[test]
    fn the_f32_kf_follows_an_f64_kalman_filter_to_f32_precision() {
        // paper-sim (notes §9): A11, B11, C1, A22, B22, C2; Q = 0.005 I, R = 2e-4
        let (a11, b11, c1) = ([0.25f64, 0.0, 0.1, 0.75], [0.05f64, 0.0], [0.4f64, 0.5]);
        let (a22, b22, c2) = ([0.5f64, 0.0, 0.3, 0.4], [0.9f64, 0.0], [0.3f64, 0.2]);
        let (q, r) = (0.005f64, 2e-4f64);
        let f = |v: &[f64]| -> [f32; 4] { core::array::from_fn(|i| if i < v.len() { v[i] as f32 } else { 0.0 }) };
        let mut q32 = [0.0f32; 16];
        for i in 0..4 {
            q32[i * 5] = q as f32;
        }
        let spec = ModelSpec {
            n1: 2, n2: 2, p: 1, p1: 0,
            a11: &f(&a11), b11: &f(&b11)[..2], c1: &f(&c1)[..2],
            backlash: Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 },
            a22: &f(&a22), b22: &f(&b22)[..2], cy1: &[], c2: &f(&c2)[..2], offset: &[0.0], q: &q32, r: &[r as f32],
        };
        let m = Model::new(&spec).unwrap();
        let mut p0 = [0.0f32; 16];
        for i in 0..4 {
            p0[i * 5] = 1.0;
        }
        let mut filt = Filter::new(&m, SwitchedMethod::Kf, &[0.5; 4], &p0).unwrap();
        // the f64 reference: A = [[A11, 0], [B22 C1, A22]], B = [B11; 0], C = [0, C2]
        let mut a = [[0.0f64; 4]; 4];
        for i in 0..2 {
            for j in 0..2 {
                a[i][j] = a11[i * 2 + j];
                a[2 + i][j] = b22[i] * c1[j];
                a[2 + i][2 + j] = a22[i * 2 + j];
            }
        }
        let (b, c) = ([b11[0], b11[1], 0.0, 0.0], [0.0, 0.0, c2[0], c2[1]]);
        let mut x = [0.5f64; 4];
        let mut p = [[0.0f64; 4]; 4];
        for i in 0..4 {
            p[i][i] = 1.0;
        }
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for k in 0..400 {
            let u = 5.0 * libm::sin(0.05 * k as f64);
            // a record with a deterministic disturbance in place of noise
            let y = 0.3 * libm::sin(0.05 * k as f64 - 0.6) + 0.01 * libm::sin(1.3 * k as f64);
            // the textbook step: predict, then update with y(k+1)
            let mut xp = [0.0; 4];
            let mut pp = [[0.0; 4]; 4];
            for i in 0..4 {
                xp[i] = b[i] * u + (0..4).map(|j| a[i][j] * x[j]).sum::<f64>();
            }
            for i in 0..4 {
                for j in 0..4 {
                    pp[i][j] = (0..4).map(|l| (0..4).map(|t| a[i][l] * p[l][t] * a[j][t]).sum::<f64>()).sum::<f64>()
                               + if i == j { q } else { 0.0 };
                }
            }
            let pc: [f64; 4] = core::array::from_fn(|i| (0..4).map(|j| pp[i][j] * c[j]).sum());
            let s = r + (0..4).map(|i| c[i] * pc[i]).sum::<f64>();
            let e = y - (0..4).map(|i| c[i] * xp[i]).sum::<f64>();
            for i in 0..4 {
                x[i] = xp[i] + pc[i] / s * e;
                for j in 0..4 {
                    p[i][j] = pp[i][j] - pc[i] * pc[j] / s;
                }
            }
            filt.step(&m, u as f32, &[y as f32]).unwrap();
            for i in 0..4 {
                worst = worst.max((filt.x()[i] as f64 - x[i]).abs());
                largest = largest.max(x[i].abs());
            }
        }
        // A stable filter forgets each step's rounding at the rate of its closed loop
        // (spectral radius about 0.75 here), so the roundings of about 1 / (1 - 0.75) =
        // 4 steps add up, each step's a few per state entry (n = 4), and the model's data
        // carry one each: the f32 filter should stay within n / (1 - 0.75) = 16
        // roundings of the f64 one, relative to the size of the state; allowed: four
        // times that. A tolerance tuned for f64 that misfires in f32, or a lost digit of
        // the algebra, is orders of magnitude above.
        let bound = 4.0 * 16.0 * (f32::EPSILON as f64) * (1.0 + largest);
        assert!(worst <= bound, "max |x_f32 - x_f64| = {worst:e}, bound {bound:e} (largest |x| {largest})");
        assert!(worst > 0.0, "the f32 build computes in f32");
    }
}
