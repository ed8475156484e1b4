//! An unscented Kalman filter over the state augmented with the backlash memory.
//!
//! The switched filters of the paper (mkf, skf) decide one zone from the point estimate
//! and then treat the backlash memory v̂(k-1) as known exactly. This filter instead
//! carries z(k) = [x(k); v(k-1); o(k-1)] as one Gaussian, so the uncertainty of the
//! memory and of the zone is part of P: the backlash is applied to each sigma point,
//! and sigma points on different sides of a switching threshold blend the zones'
//! models in proportion to how likely each is. The measurement y = C2 x2 is linear in z,
//! so the update is the exact Kalman update (Joseph form) of the predicted moments: the
//! crate's one update, [`crate::kalman`], on the augmented state.
//!
//! Sigma points: the 2L points z̄ ± sqrt(L) S e_j (L = n + 2, S S' = P, weights 1/(2L)),
//! i.e. the unscented transform with alpha = 1, kappa = 0; all weights are positive.
//!
//! The engine behind it (`Augmented`, crate-private) can carry backlash parameters (d1, d2, m2) as
//! further states with a random walk, z = [x; v(k-1); o(k-1); theta]: every sigma
//! point then runs the backlash with its own parameters. The online backlash tracker
//! ([`crate::track::Tracker`]) is that; the ukf is the engine with no parameter states.

use crate::backlash::{Backlash, M2_FLOOR};
use crate::error::Error;
use crate::kalman::{KalmanScratch, Measurement, Observed, MAX_UPDATE_STATES};
use crate::linalg::sqrt;
use crate::model::Model;
use crate::step::{check_prior, check_step, delegate_filter_state, FilterState};
use crate::{MAX_OUTPUTS, MAX_PARAMS};

const ML: usize = MAX_UPDATE_STATES;
const MO: usize = MAX_OUTPUTS;
const MP: usize = 2 * ML;

/// Relative size below which a pivot of the square root of P counts as zero: P is only
/// positive semidefinite (the memory starts known exactly, and o(-1) = o(0) exactly).
const PIVOT_RTOL: f64 = 1e-13;

/// A lower-triangular `s` with s s' = p for a symmetric positive semidefinite `p`
/// (m x m): Cholesky, with a column set to zero where its pivot is (numerically) zero
/// or negative.
#[inline(always)]
fn psd_sqrt(p: &[f64], m: usize, s: &mut [f64]) {
    let mut scale: f64 = 0.0;
    for i in 0..m {
        scale = scale.max(p[i * m + i].abs());
    }
    let tol = PIVOT_RTOL * scale;
    for j in 0..m {
        let mut d = p[j * m + j];
        for k in 0..j {
            d -= s[j * m + k] * s[j * m + k];
        }
        if d > tol {
            let l = sqrt(d);
            s[j * m + j] = l;
            for i in j + 1..m {
                let mut v = p[i * m + j];
                for k in 0..j {
                    v -= s[i * m + k] * s[j * m + k];
                }
                s[i * m + j] = v / l;
            }
        } else {
            for i in j..m {
                s[i * m + j] = 0.0;
            }
        }
        for k in j + 1..m {
            s[j * m + k] = 0.0;
        }
    }
}

/// A backlash parameter that an augmented filter may carry as a state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Param {
    /// d1, the half-width of the dead band on the rising side.
    D1,
    /// d2, the half-width on the falling side.
    D2,
    /// m2, the slope of the falling line.
    M2,
}

/// The backlash that a sigma point (or the mean) `pt` of an [`Augmented`] filter runs:
/// `base` with the parameters that are states (`params`, the first `np`) taken from
/// `pt`, clipped to d >= 0 and m2 >= [`M2_FLOOR`] m1 (a parameter state m2 below the
/// floor is run with the floor, d1 and d2 below 0 with 0).
#[inline(always)]
fn sigma_backlash(params: &[Param; MAX_PARAMS], base: &Backlash, pt: &[f64], n: usize, np: usize) -> Backlash {
    let mut b = *base;
    for a in 0..np {
        let value = pt[n + 2 + a];
        match params[a] {
            Param::D1 => b.d1 = value.max(0.0),
            Param::D2 => b.d2 = value.max(0.0),
            Param::M2 => b.m2 = value.max(M2_FLOOR * b.m1),
        }
    }
    b
}

/// The augmented unscented filter: state, memory and scratch, allocation-free. Read
/// its state through [`FilterState`].
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct UnscentedFilter {
    inner: Augmented,
}

/// The unscented engine over z = [x; v(k-1); o(k-1); theta] with `np` parameter states
/// theta (np = 0 for the ukf): state, memory and scratch, allocation-free. Every
/// sigma point runs the backlash `base` with its own parameters where they are states
/// (clipped: d >= 0, m2 >= M2_FLOOR m1); theta(k+1) = theta(k) + w_theta,
/// w_theta ~ N(0, diag(q_theta)).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub(crate) struct Augmented {
    n: usize,
    p: usize,
    k: usize,
    first: bool,
    np: usize,
    params: [Param; MAX_PARAMS],
    q_theta: [f64; MAX_PARAMS],
    mean: [f64; ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    cov: [f64; ML * ML],
    // reported at k
    o: f64,
    v: f64,
    zone: u8,
    updated: bool,
    innovation: [f64; MO],
    s: [f64; MO * MO],
    // sigma points of the posterior at k, their backlash input and output
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig: [f64; MP * ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig_o: [f64; MP],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig_v: [f64; MP],
    // scratch
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    root: [f64; ML * ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pred: [f64; MP * ML],
    pm: [f64; ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pp: [f64; ML * ML],
    kalman: KalmanScratch,
}

impl UnscentedFilter {
    /// Starts at k = 0 from x̂(0) = `x0`, P(0) = `p0` (n x n), with the memory
    /// v(-1) = v0 known exactly and o(-1) = o(0) (notes §2).
    pub fn new(m: &Model, x0: &[f64], p0: &[f64]) -> Result<UnscentedFilter, Error> {
        let mut inner = Augmented::new(m, x0, p0, &[], &[], &[], &[])?;
        inner.prepare(m, m.backlash(), inner.n, 0);
        Ok(UnscentedFilter { inner })
    }

    /// One step k -> k+1 with u(k) and y(k+1) (NaN entries missing). Returns whether
    /// the measurement update was applied. On error the filter is left unchanged.
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        let f = &mut self.inner;
        with_state_dim!(f.n, |n| f.step_n(m, m.backlash(), u, y, n, 0))
    }
}

impl UnscentedFilter {
    /// The dimensions (n, p) the filter was made for.
    pub fn dims(&self) -> (usize, usize) {
        let (n, p, _) = self.inner.dims();
        (n, p)
    }
}

delegate_filter_state!(UnscentedFilter, |s| s.inner);

impl Augmented {
    /// Starts at k = 0 from x̂(0) = `x0`, P(0) = `p0` (n x n), with the memory
    /// v(-1) = v0 known exactly and o(-1) = o(0) (notes §2), and the parameter states
    /// `params` with prior mean `theta0`, prior covariance `theta_cov0` (np x np,
    /// uncorrelated with x) and random-walk variances `q_theta` (all of length np;
    /// checked by the caller). Call [`Augmented::prepare`] before the first step.
    pub(crate) fn new(m: &Model, x0: &[f64], p0: &[f64], params: &[Param], theta0: &[f64], theta_cov0: &[f64],
                      q_theta: &[f64]) -> Result<Augmented, Error> {
        // the same checks as the Kalman filters'
        check_prior(m, x0, p0)?;
        let (n, p, n1) = (m.n(), m.p(), m.n1());
        let np = params.len();
        if np > MAX_PARAMS {
            return Err(Error::TooLarge { field: "parameter states", max: MAX_PARAMS, got: np });
        }
        let l = n + 2 + np;
        let mut f = Augmented {
            n,
            p,
            k: 0,
            first: true,
            np,
            params: [Param::D1; MAX_PARAMS],
            q_theta: [0.0; MAX_PARAMS],
            mean: [0.0; ML],
            cov: [0.0; ML * ML],
            o: 0.0,
            v: 0.0,
            zone: 0,
            updated: false,
            innovation: [f64::NAN; MO],
            s: [f64::NAN; MO * MO],
            sig: [0.0; MP * ML],
            sig_o: [0.0; MP],
            sig_v: [0.0; MP],
            root: [0.0; ML * ML],
            pred: [0.0; MP * ML],
            pm: [0.0; ML],
            pp: [0.0; ML * ML],
            kalman: KalmanScratch::new(),
        };
        f.mean[..n].copy_from_slice(x0);
        for i in 0..n {
            for j in 0..n {
                f.cov[i * l + j] = p0[i * n + j];
            }
        }
        // v(-1) = v0 with no uncertainty
        f.mean[n] = m.backlash().v0;
        // o(-1) = o(0) = C1 x1(0): mean, variance and covariance with x follow from P0
        let c1 = &m.c1[..n1];
        f.mean[n + 1] = (0..n1).map(|j| c1[j] * x0[j]).sum();
        for i in 0..n {
            let cross: f64 = (0..n1).map(|j| c1[j] * p0[j * n + i]).sum();
            f.cov[(n + 1) * l + i] = cross;
            f.cov[i * l + n + 1] = cross;
        }
        f.cov[(n + 1) * l + n + 1] = (0..n1).map(|i| c1[i] * (0..n1).map(|j| p0[i * n + j] * c1[j]).sum::<f64>()).sum();
        // the parameter states: their own mean and covariance, no correlation with x
        for a in 0..np {
            f.params[a] = params[a];
            f.q_theta[a] = q_theta[a];
            f.mean[n + 2 + a] = theta0[a];
            for b in 0..np {
                f.cov[(n + 2 + a) * l + n + 2 + b] = theta_cov0[a * np + b];
            }
        }
        Ok(f)
    }

    /// Sigma points of the current posterior and the backlash on each; fills the
    /// reported ô(k), v̂(k), zone(k).
    #[inline(always)]
    pub(crate) fn prepare(&mut self, m: &Model, base: &Backlash, n: usize, np: usize) {
        let n1 = m.n1();
        let l = n + 2 + np;
        psd_sqrt(&self.cov[..l * l], l, &mut self.root[..l * l]);
        let gamma = sqrt(l as f64);
        let params = self.params;
        let mut v_sum = 0.0;
        for j in 0..l {
            for (sign, idx) in [(1.0, j), (-1.0, j + l)] {
                let pt = &mut self.sig[idx * ML..idx * ML + l];
                for i in 0..l {
                    // z_j = z̄ ± sqrt(L) S e_j
                    pt[i] = self.mean[i] + sign * gamma * self.root[i * l + j];
                }
                // o = C1 x1 of this sigma point; its memory (v(k-1), o(k-1))
                let o: f64 = (0..n1).map(|q| m.c1[q] * pt[q]).sum();
                let o_prev = if self.first { o } else { pt[n + 1] };
                let (v, _) = sigma_backlash(&params, base, pt, n, np).step(o, o_prev, pt[n]);
                self.sig_o[idx] = o;
                self.sig_v[idx] = v;
                v_sum += v;
            }
        }
        // v̂(k): the sigma-point mean of v(k); zone(k): the backlash at the mean
        self.v = v_sum / (2 * l) as f64;
        let o_mean: f64 = (0..n1).map(|q| m.c1[q] * self.mean[q]).sum();
        let o_prev = if self.first { o_mean } else { self.mean[n + 1] };
        let (_, zone) = sigma_backlash(&params, base, &self.mean, n, np).step(o_mean, o_prev, self.mean[n]);
        self.o = o_mean;
        self.zone = zone as u8;
    }

    /// One step k -> k+1 with u(k) and y(k+1) (NaN entries missing), the sigma points
    /// running the backlash `base` (their parameter states in place of its own).
    /// Returns whether the measurement update was applied. On error the filter is left
    /// unchanged. `n` and `np` are the filter's (passed for the caller to make them
    /// constants).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step_n(&mut self, m: &Model, base: &Backlash, u: f64, y: &[f64], n: usize, np: usize) -> Result<bool, Error> {
        let (p, n1, n2) = (self.p, m.n1(), m.n2());
        let l = n + 2 + np;
        if m.n() != n {
            return Err(Error::Invalid { field: "model", reason: "has other dimensions than the filter" });
        }
        check_step(m, n1, n2, p, self.k, u, y)?;
        let ns = 2 * l;
        let w = 1.0 / ns as f64;
        // ---- predict each sigma point through the exact model (notes §4) ----
        self.pm = [0.0; ML];
        for s in 0..ns {
            let pt = &self.sig[s * ML..s * ML + l];
            let out = &mut self.pred[s * ML..s * ML + l];
            // x1(k+1) = A11 x1 + B11 u
            for i in 0..n1 {
                let mut acc = m.b11[i] * u;
                for j in 0..n1 {
                    acc += m.a11[i * n1 + j] * pt[j];
                }
                out[i] = acc;
            }
            // x2(k+1) = A22 x2 + B22 v(k)
            for i in 0..n2 {
                let mut acc = m.b22[i] * self.sig_v[s];
                for j in 0..n2 {
                    acc += m.a22[i * n2 + j] * pt[n1 + j];
                }
                out[n1 + i] = acc;
            }
            // the memory moves on: (v(k), o(k))
            out[n] = self.sig_v[s];
            out[n + 1] = self.sig_o[s];
            // theta(k+1) = theta(k) (+ w_theta, in P below)
            for a in 0..np {
                out[n + 2 + a] = pt[n + 2 + a];
            }
            for i in 0..l {
                self.pm[i] += w * out[i];
            }
        }
        // deviations z_s - z̄, in place
        for s in 0..ns {
            for i in 0..l {
                self.pred[s * ML + i] -= self.pm[i];
            }
        }
        // P(k+1|k) = sum w (z - z̄)(z - z̄)' + Q on the x block + diag(q_theta) on theta
        for i in 0..l {
            for j in i..l {
                let mut acc = 0.0;
                for s in 0..ns {
                    acc += self.pred[s * ML + i] * self.pred[s * ML + j];
                }
                let mut v = w * acc;
                if i < n && j < n {
                    v += m.q()[i * n + j];
                } else if i == j && i >= n + 2 {
                    v += self.q_theta[i - n - 2];
                }
                self.pp[i * l + j] = v;
                self.pp[j * l + i] = v;
            }
        }

        // ---- update with the observed components of y = C2 x2 ----
        // (C acts on the x block of z only; nothing can fail after the gain, so the
        // update writes the posterior straight into the state)
        let obs = Observed::of(y);
        if obs.is_empty() {
            // P(k+1) = P(k+1|k)
            self.mean = self.pm;
            self.cov[..l * l].copy_from_slice(&self.pp[..l * l]);
            self.innovation = [f64::NAN; MO];
            self.s = [f64::NAN; MO * MO];
        } else {
            let meas = Measurement { c: m.c(), cols: n, r: m.r(), p };
            self.kalman.update(&meas, &obs, y, &self.pm[..l], &self.pp[..l * l], &mut self.mean[..l],
                               &mut self.cov[..l * l], l, l, self.k + 1)?;
            self.kalman.report(&obs, p, &mut self.innovation, &mut self.s);
        }
        let mo = obs.len();
        self.updated = mo > 0;
        self.first = false;
        self.k += 1;
        self.prepare(m, base, n, np);
        Ok(self.updated)
    }

    /// The number of states n.
    pub(crate) fn n(&self) -> usize {
        self.n
    }
    /// The number of parameter states.
    pub(crate) fn np(&self) -> usize {
        self.np
    }
    /// The dimensions (n, p, np): states, outputs and parameter states.
    pub(crate) fn dims(&self) -> (usize, usize, usize) {
        (self.n, self.p, self.np)
    }
    /// The random-walk variance per step of parameter state `a` (0 .. np).
    pub(crate) fn q_theta(&self, a: usize) -> f64 {
        self.q_theta[a]
    }
    /// The posterior mean of parameter state `a` (0 .. np).
    pub(crate) fn theta(&self, a: usize) -> f64 {
        self.mean[self.n + 2 + a]
    }
    /// The posterior covariance of parameter states `a` and `b`.
    pub(crate) fn theta_cov(&self, a: usize, b: usize) -> f64 {
        let (n, l) = (self.n, self.n + 2 + self.np);
        self.cov[(n + 2 + a) * l + n + 2 + b]
    }
}

impl FilterState for Augmented {
    fn k(&self) -> usize {
        self.k
    }
    fn x(&self) -> &[f64] {
        &self.mean[..self.n]
    }
    /// P(k) of x: the n x n block of the augmented covariance.
    fn cov_into(&self, out: &mut [f64]) {
        let (n, l) = (self.n, self.n + 2 + self.np);
        for i in 0..n {
            out[i * n..i * n + n].copy_from_slice(&self.cov[i * l..i * l + n]);
        }
    }
    fn o(&self) -> f64 {
        self.o
    }
    /// v̂(k): the sigma-point mean of the backlash output at k.
    fn v(&self) -> f64 {
        self.v
    }
    /// zone(k): the backlash's zone at the posterior mean.
    fn zone(&self) -> u8 {
        self.zone
    }
    fn updated(&self) -> bool {
        self.updated
    }
    fn innovation(&self) -> &[f64] {
        &self.innovation[..self.p]
    }
    fn innovation_cov(&self) -> &[f64] {
        &self.s[..self.p * self.p]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psd_sqrt_handles_a_known_zero_direction() {
        // P = [[4, 2, 0], [2, 2, 0], [0, 0, 0]]: rank 2
        let p = [4.0, 2.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let mut s = [0.0; 9];
        psd_sqrt(&p, 3, &mut s);
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| s[i * 3 + k] * s[j * 3 + k]).sum();
                assert!((v - p[i * 3 + j]).abs() < 1e-14);
            }
        }
        assert_eq!(s[8], 0.0);
    }
}
