//! Every deterministic filter behind one name: [`Method`] (mkf, skf, kf, ukf), the
//! streaming [`Estimator`] and the batch run [`estimate_into`].
//!
//! This module sits above [`crate::filter`] and [`crate::unscented`] and dispatches to
//! them; neither of them knows it (the imports go one way).

use crate::error::Error;
use crate::filter::{self, Filter, SwitchedMethod};
use crate::model::Model;
use crate::step::{delegate_filter_state, run_rows, EstimateOut, FilterState};
use crate::unscented::UnscentedFilter;

/// Which deterministic filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
#[allow(clippy::large_enum_variant)] // both are fixed-size buffers; no_std has no Box
pub enum Estimator {
    /// mkf, skf or kf.
    Switched(Filter),
    /// ukf.
    Unscented(UnscentedFilter),
}

impl Estimator {
    /// Starts the filter of `method` from the prior.
    pub fn new(m: &Model, method: Method, x0: &[f64], p0: &[f64]) -> Result<Estimator, Error> {
        Ok(match method.switched() {
            Some(sm) => Estimator::Switched(Filter::new(m, sm, x0, p0)?),
            None => Estimator::Unscented(UnscentedFilter::new(m, x0, p0)?),
        })
    }
    /// One step with u(k) and y(k+1); see [`Filter::step`].
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        match self {
            Estimator::Switched(f) => f.step(m, u, y),
            Estimator::Unscented(f) => f.step(m, u, y),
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
pub fn estimate_into(m: &Model, method: Method, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64], mut out: EstimateOut<'_>) -> Result<(), Error> {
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
