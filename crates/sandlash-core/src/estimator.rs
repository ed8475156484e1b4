//! Every deterministic filter behind one name: [`Method`] (mkf, skf, kf, ukf), the
//! streaming [`Estimator`] and the batch run [`estimate_into`].
//!
//! This module sits above [`crate::filter`] and [`crate::unscented`] and dispatches to
//! them; neither of them knows it (the imports go one way).

use crate::real::Real;
use crate::error::Error;
use crate::filter::{self, Filter, SwitchedMethod};
use crate::model::Model;
use crate::step::{delegate_filter_state, run_chunk, run_rows, EstimateOut, FilterState};
use crate::unscented::UnscentedFilter;

/// Which deterministic filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Method {
    /// The paper's MKF ([`SwitchedMethod::Mkf`]).
    Mkf,
    /// Switched model, update at every step ([`SwitchedMethod::Skf`]).
    Skf,
    /// Conventional KF on the linear cascade with v = o ([`SwitchedMethod::Kf`]).
    Kf,
    /// Unscented KF on the state augmented with the backlash memory
    /// ([`crate::unscented::UnscentedFilter`]).
    Ukf,
}

impl Method {
    /// Parses "mkf", "skf", "kf" or "ukf".
    pub fn from_name(name: &str) -> Option<Method> {
        match name {
            "ukf" => Some(Method::Ukf),
            _ => SwitchedMethod::from_name(name).map(Method::from),
        }
    }
    /// The switched Kalman filter this method is, or None for the ukf.
    pub fn switched(self) -> Option<SwitchedMethod> {
        match self {
            Method::Mkf => Some(SwitchedMethod::Mkf),
            Method::Skf => Some(SwitchedMethod::Skf),
            Method::Kf => Some(SwitchedMethod::Kf),
            Method::Ukf => None,
        }
    }
}

impl From<SwitchedMethod> for Method {
    fn from(m: SwitchedMethod) -> Method {
        match m {
            SwitchedMethod::Mkf => Method::Mkf,
            SwitchedMethod::Skf => Method::Skf,
            SwitchedMethod::Kf => Method::Kf,
        }
    }
}

/// Any of the deterministic filters behind one type, for streaming use: the switched
/// Kalman filters ([`Filter`]) or the augmented unscented filter. Read its state
/// through [`FilterState`].
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[allow(clippy::large_enum_variant)] // both are fixed-size buffers; no_std has no Box
pub enum Estimator {
    /// mkf, skf or kf.
    Switched(Filter),
    /// ukf.
    Unscented(UnscentedFilter),
}

impl Estimator {
    /// Starts the filter of `method` from the prior.
    pub fn new(m: &Model, method: Method, x0: &[Real], p0: &[Real]) -> Result<Estimator, Error> {
        Ok(match method.switched() {
            Some(sm) => Estimator::Switched(Filter::new(m, sm, x0, p0)?),
            None => Estimator::Unscented(UnscentedFilter::new(m, x0, p0)?),
        })
    }
    /// One step with u(k) and y(k+1); see [`Filter::step`].
    pub fn step(&mut self, m: &Model, u: Real, y: &[Real]) -> Result<bool, Error> {
        match self {
            Estimator::Switched(f) => f.step(m, u, y),
            Estimator::Unscented(f) => f.step(m, u, y),
        }
    }
    /// Runs the filter over a chunk of N = `u.len()` steps: row i of `out` is the state
    /// after the step with u[i] and y[i] (`y` is N x p, NaN entries missing). Chunk
    /// after chunk, the rows are, bit for bit, rows 1.. of [`estimate_into`] over the
    /// whole record (whose row 0 is the prior), and equal to calling [`Self::step`] row
    /// by row. On a step error the filter holds the state after the rows before it.
    pub fn run_into(&mut self, m: &Model, u: &[Real], y: &[Real], mut out: EstimateOut<'_>) -> Result<(), Error> {
        let (n, p) = (m.n(), m.p());
        out.check(y.len(), u.len(), n, p)?;
        match self {
            Estimator::Switched(f) => run_chunk(f, u, y, p, &mut out, |f, u, y| f.step(m, u, y), |_, _| {}),
            Estimator::Unscented(f) => run_chunk(f, u, y, p, &mut out, |f, u, y| f.step(m, u, y), |_, _| {}),
        }
    }
    /// Whether the filter's dimensions are those of the model `m` (a check for a state
    /// that was stored and read back: with other dimensions it cannot be stepped or
    /// read).
    pub fn fits(&self, m: &Model) -> bool {
        match self {
            Estimator::Switched(f) => f.dims() == (m.n1(), m.n(), m.p()),
            Estimator::Unscented(f) => f.dims() == (m.n(), m.p()),
        }
    }
    /// The method.
    pub fn method(&self) -> Method {
        match self {
            Estimator::Switched(f) => f.method().into(),
            Estimator::Unscented(_) => Method::Ukf,
        }
    }
    /// The filter inside, for reading its state (the one dispatch of every accessor).
    pub fn state(&self) -> &dyn FilterState {
        match self {
            Estimator::Switched(f) => f,
            Estimator::Unscented(f) => f,
        }
    }
}

delegate_filter_state!(Estimator, |s| s.state());

/// Runs a filter over N = `u.len()` steps: row 0 is the prior, row k+1 follows from
/// u(k) and y(k+1) (`y` is N x p, row 0 unused). Equal, step for step, to driving a
/// [`Filter`] (or an [`UnscentedFilter`]) by hand.
#[allow(clippy::too_many_arguments)]
pub fn estimate_into(m: &Model, method: Method, u: &[Real], y: &[Real], x0: &[Real], p0: &[Real], mut out: EstimateOut<'_>) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p(), u.len());
    out.check(y.len(), big_n, n, p)?;
    if big_n == 0 {
        return Ok(());
    }
    match method.switched() {
        Some(sm) => filter::run_into(m, sm, u, y, x0, p0, out),
        None => {
            let mut f = UnscentedFilter::new(m, x0, p0)?;
            run_rows(&mut f, u, y, p, &mut out, |f, u, y| f.step(m, u, y), |_, _| {})
        }
    }
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;
    use crate::model::tests::paper_sim;

    const N: usize = 60;

    /// The rows of one batch run of `method` over N samples, and the same record run
    /// in chunks of `chunk` steps after the prior: equal bit for bit.
    fn compare(method: Method, chunk: usize) {
        let m = paper_sim();
        let u: [f64; N] = core::array::from_fn(|k| 5.0 * (0.07 * k as f64).sin());
        let y: [f64; N] = core::array::from_fn(|k| if k % 9 == 4 { f64::NAN } else { 0.2 * (0.07 * k as f64 - 0.4).sin() });
        let x0 = [0.5; 4];
        let mut p0 = [0.0; 16];
        for i in 0..4 {
            p0[i * 4 + i] = 1.0;
        }
        let (mut x, mut p, mut zone, mut v, mut upd, mut e, mut s) =
            ([0.0; N * 4], [0.0; N * 16], [0u8; N], [0.0; N], [0u8; N], [0.0; N], [0.0; N]);
        let out = EstimateOut { x: &mut x, p: &mut p, zone: &mut zone, v: &mut v, updated: &mut upd, innovation: &mut e, innovation_cov: &mut s };
        estimate_into(&m, method, &u, &y, &x0, &p0, out).unwrap();

        let mut f = Estimator::new(&m, method, &x0, &p0).unwrap();
        assert_eq!(f.method(), method);
        let mut start = 1;
        while start < N {
            let end = (start + chunk).min(N);
            let c = end - start;
            let (mut cx, mut cp, mut cz, mut cv, mut cu, mut ce, mut cs) =
                ([0.0; N * 4], [0.0; N * 16], [0u8; N], [0.0; N], [0u8; N], [0.0; N], [0.0; N]);
            let out = EstimateOut { x: &mut cx[..c * 4], p: &mut cp[..c * 16], zone: &mut cz[..c], v: &mut cv[..c], updated: &mut cu[..c],
                                    innovation: &mut ce[..c], innovation_cov: &mut cs[..c] };
            f.run_into(&m, &u[start - 1..end - 1], &y[start..end], out).unwrap();
            let bits = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(bits(&cx[..c * 4], &x[start * 4..end * 4]), "{method:?} chunk {chunk} x at {start}");
            assert!(bits(&cp[..c * 16], &p[start * 16..end * 16]));
            assert!(bits(&cv[..c], &v[start..end]));
            assert!(bits(&ce[..c], &e[start..end]) && bits(&cs[..c], &s[start..end]));
            assert_eq!(&cz[..c], &zone[start..end]);
            assert_eq!(&cu[..c], &upd[start..end]);
            start = end;
        }
        assert_eq!(f.k(), N - 1);
    }

    #[test]
    fn chunked_runs_are_the_batch_run_bit_for_bit() {
        for method in [Method::Mkf, Method::Skf, Method::Kf, Method::Ukf] {
            for chunk in [1, 7, N - 1] {
                compare(method, chunk);
            }
        }
    }

    #[test]
    fn a_chunk_error_names_its_row_and_keeps_the_rows_before() {
        let m = paper_sim();
        let mut p0 = [0.0; 16];
        for i in 0..4 {
            p0[i * 4 + i] = 1.0;
        }
        let mut f = Estimator::new(&m, Method::Skf, &[0.0; 4], &p0).unwrap();
        let u = [0.1, 0.2, f64::NAN, 0.4];
        let y = [0.0; 4];
        let (mut x, mut p, mut zone, mut v, mut upd, mut e, mut s) = ([0.0; 16], [0.0; 64], [0u8; 4], [0.0; 4], [0u8; 4], [0.0; 4], [0.0; 4]);
        let out = EstimateOut { x: &mut x, p: &mut p, zone: &mut zone, v: &mut v, updated: &mut upd, innovation: &mut e, innovation_cov: &mut s };
        assert_eq!(f.run_into(&m, &u, &y, out).unwrap_err(), Error::NonFinite { field: "u", index: 2 });
        assert_eq!(f.k(), 2);
    }

    #[cfg(feature = "serde")]
    #[test]
    fn a_filter_read_back_from_its_encoding_continues_bit_for_bit() {
        let m = paper_sim();
        let mut p0 = [0.0; 16];
        for i in 0..4 {
            p0[i * 4 + i] = 1.0;
        }
        for method in [Method::Mkf, Method::Skf, Method::Kf, Method::Ukf] {
            let mut f = Estimator::new(&m, method, &[0.3; 4], &p0).unwrap();
            for k in 0..25 {
                f.step(&m, (0.2 * k as f64).sin(), &[0.05 * k as f64]).unwrap();
            }
            let bytes = postcard::to_allocvec(&f).unwrap();
            let mut g: Estimator = postcard::from_bytes(&bytes).unwrap();
            assert!(g.fits(&m) && g.method() == method && g.k() == 25);
            for k in 25..60 {
                let (u, y) = ((0.2 * k as f64).sin(), [if k % 5 == 0 { f64::NAN } else { 0.05 * k as f64 }]);
                assert_eq!(f.step(&m, u, &y).unwrap(), g.step(&m, u, &y).unwrap());
                assert!(f.x().iter().zip(g.x()).all(|(a, b)| a.to_bits() == b.to_bits()), "{method:?} at {k}");
            }
        }
    }
}
