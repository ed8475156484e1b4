//! An unscented Kalman filter over the state augmented with the backlash memory.
//!
//! The switched filters of the paper (mkf, skf) decide one zone from the point estimate
//! and then treat the backlash memory v̂(k-1) as known exactly. This filter instead
//! carries z(k) = [x(k); v(k-1); o(k-1)] as one Gaussian, so the uncertainty of the
//! memory and of the zone is part of P: the backlash is applied to each sigma point,
//! and sigma points on different sides of a switching threshold blend the zones'
//! models in proportion to how likely each is.
//!
//! A sigma point runs the backlash as the play operator ([`Backlash::play`]: v(k-1)
//! clamped to the band at o(k)), not the direction-gated table of [`Backlash::step`].
//! The two agree for every memory the backlash itself produces, but sigma points
//! combine o(k), o(k-1) and v(k-1) freely, and at a memory outside the band `step`
//! jumps where o(k) - o(k-1) changes sign. Through those jumps the filter's innovations,
//! and so its likelihood, were discontinuous in the model's parameters (by up to 0.07
//! in -log L on the paper-xaxis record), which broke the derivatives that
//! identification takes; the play operator is continuous. The measurement y = C2 x2 is linear in z,
//! so the update is the exact Kalman update of the predicted moments: the crate's one
//! update in its square-root form, [`crate::kalman::SqrtUpdate`], on the augmented state.
//!
//! Sigma points: the 2L points z̄ ± sqrt(L) S e_j (L = n + 2, S S' = P, weights 1/(2L)),
//! i.e. the unscented transform with alpha = 1, kappa = 0; all weights are positive.
//!
//! It is a square-root filter: S, the lower-triangular (Cholesky) factor of P, is the
//! state, and P is never formed in the recursion. The predicted factor is the
//! triangularisation ([`crate::linalg::tria`]) of [sqrt(w) (Z - z̄), L_Q], Z the
//! predicted sigma points and L_Q a factor of the process noise (Q on x, diag(q_theta)
//! on theta, none on the memory), so P stays positive semidefinite by construction. The
//! memory can be exactly determined by x (v(k-1) the same for every sigma point, or
//! v(k-1) = m1 (o(k-1) - d1) when all rise): the rows of the memory and of theta whose
//! remaining part is at most 1e-13 of the largest variance count as dependent (a zero
//! column of S, as a Cholesky factorisation that skips a zero pivot), so the sigma points
//! do not spread along rounding noise.
//!
//! The engine behind it (`Augmented`, crate-private) can carry backlash parameters (d1, d2, m2) as
//! further states with a random walk, z = [x; v(k-1); o(k-1); theta]: every sigma
//! point then runs the backlash with its own parameters. The online backlash tracker
//! ([`crate::track::Tracker`]) is that; the ukf is the engine with no parameter states.

use crate::real::Real;
use crate::backlash::{Backlash, M2_FLOOR};
use crate::error::Error;
use crate::error::all_finite;
use crate::kalman::{Measurement, Observed, SqrtUpdate, MAX_UPDATE_STATES};
use crate::linalg::{psd_factor, sqrt, tria, PIVOT_RTOL};
use crate::model::Model;
use crate::step::{check_prior, check_step, delegate_filter_state, FilterState};
use crate::{MAX_OUTPUTS, MAX_PARAMS};

const ML: usize = MAX_UPDATE_STATES;
const MO: usize = MAX_OUTPUTS;
const MP: usize = 2 * ML;
// row stride of the time update's array [sqrt(w) (Z - z̄), L_Q]: 2L + n + np columns
const PS: usize = 3 * ML;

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
fn sigma_backlash(params: &[Param; MAX_PARAMS], base: &Backlash, pt: &[Real], n: usize, np: usize) -> Backlash {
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
    q_theta: [Real; MAX_PARAMS],
    mean: [Real; ML],
    // S, the lower-triangular factor of P (S S' = P), L x L compact
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    root: [Real; ML * ML],
    // whether this is the tracker's engine (errors name "track", else "ukf")
    tracker: bool,
    // reported at k
    o: Real,
    v: Real,
    zone: u8,
    updated: bool,
    innovation: [Real; MO],
    s: [Real; MO * MO],
    // sigma points of the posterior at k, their backlash input and output
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig: [Real; MP * ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig_o: [Real; MP],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    sig_v: [Real; MP],
    // scratch: the predicted sigma points and mean, the time update's array, the
    // posterior mean before it is accepted
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pred: [Real; MP * ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pm: [Real; ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pre: [Real; ML * PS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pool: [usize; ML],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    mean_new: [Real; ML],
    #[cfg_attr(feature = "serde", serde(skip))]
    sqrt: SqrtUpdate,
}

impl UnscentedFilter {
    /// Starts at k = 0 from x̂(0) = `x0`, P(0) = `p0` (n x n), with the memory
    /// v(-1) = v0 known exactly and o(-1) = o(0) (notes §2).
    pub fn new(m: &Model, x0: &[Real], p0: &[Real]) -> Result<UnscentedFilter, Error> {
        let mut inner = Augmented::new(m, x0, p0, &[], &[], &[], &[], "ukf")?;
        inner.prepare(m, m.backlash(), inner.n, 0);
        Ok(UnscentedFilter { inner })
    }

    /// One step k -> k+1 with u(k) and y(k+1) (NaN entries missing). Returns whether
    /// the measurement update was applied. On error the filter is left unchanged.
    pub fn step(&mut self, m: &Model, u: Real, y: &[Real]) -> Result<bool, Error> {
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
    /// The run's name in errors: "track" for the tracker's engine, else "ukf".
    fn run_name(&self) -> &'static str {
        if self.tracker { "track" } else { "ukf" }
    }

    /// Starts at k = 0 from x̂(0) = `x0`, P(0) = `p0` (n x n), with the memory
    /// v(-1) = v0 known exactly and o(-1) = o(0) (notes §2), and the parameter states
    /// `params` with prior mean `theta0`, prior covariance `theta_cov0` (np x np,
    /// uncorrelated with x) and random-walk variances `q_theta` (all of length np;
    /// checked by the caller). `run` names the filter in errors. Call
    /// [`Augmented::prepare`] before the first step.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(m: &Model, x0: &[Real], p0: &[Real], params: &[Param], theta0: &[Real], theta_cov0: &[Real],
                      q_theta: &[Real], run: &'static str) -> Result<Augmented, Error> {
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
            root: [0.0; ML * ML],
            tracker: run == "track",
            o: 0.0,
            v: 0.0,
            zone: 0,
            updated: false,
            innovation: [Real::NAN; MO],
            s: [Real::NAN; MO * MO],
            sig: [0.0; MP * ML],
            sig_o: [0.0; MP],
            sig_v: [0.0; MP],
            pred: [0.0; MP * ML],
            pm: [0.0; ML],
            pre: [0.0; ML * PS],
            pool: [0; ML],
            mean_new: [0.0; ML],
            sqrt: SqrtUpdate::new(),
        };
        // the prior covariance of z, then its factor
        let mut cov = [0.0; ML * ML];
        f.mean[..n].copy_from_slice(x0);
        for i in 0..n {
            for j in 0..n {
                cov[i * l + j] = p0[i * n + j];
            }
        }
        // v(-1) = v0 with no uncertainty
        f.mean[n] = m.backlash().v0;
        // o(-1) = o(0) = C1 x1(0): mean, variance and covariance with x follow from P0
        let c1 = &m.c1[..n1];
        f.mean[n + 1] = (0..n1).map(|j| c1[j] * x0[j]).sum();
        for i in 0..n {
            let cross: Real = (0..n1).map(|j| c1[j] * p0[j * n + i]).sum();
            cov[(n + 1) * l + i] = cross;
            cov[i * l + n + 1] = cross;
        }
        cov[(n + 1) * l + n + 1] = (0..n1).map(|i| c1[i] * (0..n1).map(|j| p0[i * n + j] * c1[j]).sum::<Real>()).sum();
        // the parameter states: their own mean and covariance, no correlation with x
        for a in 0..np {
            f.params[a] = params[a];
            f.q_theta[a] = q_theta[a];
            f.mean[n + 2 + a] = theta0[a];
            for b in 0..np {
                cov[(n + 2 + a) * l + n + 2 + b] = theta_cov0[a * np + b];
            }
        }
        if !psd_factor(&cov[..l * l], l, &mut f.root[..l * l]) {
            let field = if psd_factor(p0, n, &mut f.pre[..n * n]) { "theta_cov0" } else { "P0" };
            return Err(Error::Invalid { field, reason: "must be positive semidefinite" });
        }
        Ok(f)
    }

    /// Sigma points of the current posterior and the backlash on each; fills the
    /// reported ô(k), v̂(k), zone(k).
    #[inline(always)]
    pub(crate) fn prepare(&mut self, m: &Model, base: &Backlash, n: usize, np: usize) {
        let n1 = m.n1();
        let l = n + 2 + np;
        let gamma = sqrt(l as Real);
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
                let o: Real = (0..n1).map(|q| m.c1[q] * pt[q]).sum();
                let v = sigma_backlash(&params, base, pt, n, np).play(o, pt[n]);
                self.sig_o[idx] = o;
                self.sig_v[idx] = v;
                v_sum += v;
            }
        }
        // v̂(k): the sigma-point mean of v(k); zone(k): the backlash at the mean
        self.v = v_sum / (2 * l) as Real;
        let o_mean: Real = (0..n1).map(|q| m.c1[q] * self.mean[q]).sum();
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
    pub(crate) fn step_n(&mut self, m: &Model, base: &Backlash, u: Real, y: &[Real], n: usize, np: usize) -> Result<bool, Error> {
        let (p, n1, n2) = (self.p, m.n1(), m.n2());
        let l = n + 2 + np;
        if m.n() != n {
            return Err(Error::Invalid { field: "model", reason: "has other dimensions than the filter" });
        }
        check_step(m, n1, n2, p, self.k, u, y)?;
        // the update works on y - c: its innovation is y - C x - c
        let y_debiased = m.debias(y);
        let y = &y_debiased[..p];
        let ns = 2 * l;
        let w = 1.0 / ns as Real;
        // ---- predict each sigma point through the exact model (notes §4) ----
        // z̄- = sum w z_s accumulates as each entry is computed (the same additions in the
        // same order as a pass over the stored points; reading a point back right after
        // its entries were stored one by one stalls on the store)
        let mut pm = [0.0; ML];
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
                pm[i] += w * acc;
            }
            // x2(k+1) = A22 x2 + B22 v(k)
            for i in 0..n2 {
                let mut acc = m.b22[i] * self.sig_v[s];
                for j in 0..n2 {
                    acc += m.a22[i * n2 + j] * pt[n1 + j];
                }
                out[n1 + i] = acc;
                pm[n1 + i] += w * acc;
            }
            // the memory moves on: (v(k), o(k))
            let (v, o) = (self.sig_v[s], self.sig_o[s]);
            out[n] = v;
            out[n + 1] = o;
            pm[n] += w * v;
            pm[n + 1] += w * o;
            // theta(k+1) = theta(k) (+ w_theta, in P below)
            for a in 0..np {
                let th = pt[n + 2 + a];
                out[n + 2 + a] = th;
                pm[n + 2 + a] += w * th;
            }
        }
        self.pm = pm;
        // P(k+1|k) = sum w (z - z̄)(z - z̄)' + Q on the x block + diag(q_theta) on theta
        //          = S- S-', S- = tria([sqrt(w) (Z - z̄), L_Q]) (l x (ns + n + np))
        let sw = sqrt(w);
        let cols = ns + n + np;
        let lq = m.q_factor();
        let mut scale: Real = 0.0;
        for i in 0..l {
            let row = &mut self.pre[i * PS..i * PS + cols];
            let mut d = 0.0;
            for s in 0..ns {
                let v = sw * (self.pred[s * ML + i] - self.pm[i]);
                row[s] = v;
                d += v * v;
            }
            for j in 0..n {
                let v = if i < n { lq[i * n + j] } else { 0.0 };
                row[ns + j] = v;
                d += v * v;
            }
            for a in 0..np {
                let v = if i == n + 2 + a { sqrt(self.q_theta[a]) } else { 0.0 };
                row[ns + n + a] = v;
                d += v * v;
            }
            // d = P(k+1|k)_ii
            scale = scale.max(d);
        }
        // the memory and theta rows (from n on) may be dependent on those above
        let tol = PIVOT_RTOL * scale;
        tria(&mut self.pre[..l * PS], l, cols, PS, n, tol, &mut self.pool);

        // ---- update with the observed components of y - c = C x = [Cy1 x1; C2 x2] ----
        // (C acts on the x block of z only: the L1-side rows measure x1(k), which is
        // linear in z, so the update stays the linear one)
        let obs = Observed::of(y);
        if obs.is_empty() {
            self.mean_new = self.pm;
        } else {
            let meas = Measurement { c: m.c(), cols: n, r: m.r(), p };
            self.sqrt.update(&meas, m.r_factor(), &obs, y, &self.pm[..l], &mut self.pre[..l * PS], &mut self.mean_new[..l],
                             l, PS, n, tol, self.k + 1)?;
        }
        let step = self.k + 1;
        if !all_finite(&self.mean_new[..l]) {
            return Err(Error::diverged(m, self.run_name(), "estimate", step, &self.mean_new[..l]));
        }
        // P_ii = |row i of S|^2 finite bounds every entry of P (|P_ij|^2 <= P_ii P_jj),
        // and |z̄_i| + sqrt(L) sqrt(P_ii) finite every sigma point
        let gamma = sqrt(l as Real);
        for i in 0..l {
            let row = &self.pre[i * PS..i * PS + i + 1];
            let d: Real = row.iter().map(|v| v * v).sum();
            if !(d.is_finite() && (self.mean_new[i].abs() + gamma * sqrt(d)).is_finite()) {
                let bad = if all_finite(row) { Real::INFINITY } else { row.iter().copied().find(|v| !v.is_finite()).unwrap_or(Real::NAN) };
                return Err(Error::diverged(m, self.run_name(), "covariance", step, &[bad]));
            }
        }
        // accept: the mean and the factor (the array's first l columns)
        self.mean = self.mean_new;
        for i in 0..l {
            for j in 0..l {
                self.root[i * l + j] = if j <= i { self.pre[i * PS + j] } else { 0.0 };
            }
        }
        if obs.is_empty() {
            self.innovation = [Real::NAN; MO];
            self.s = [Real::NAN; MO * MO];
        } else {
            self.sqrt.report(&obs, p, &mut self.innovation, &mut self.s);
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
    pub(crate) fn q_theta(&self, a: usize) -> Real {
        self.q_theta[a]
    }
    /// The posterior mean of parameter state `a` (0 .. np).
    pub(crate) fn theta(&self, a: usize) -> Real {
        self.mean[self.n + 2 + a]
    }
    /// The posterior covariance of parameter states `a` and `b`: (S S')_ab.
    pub(crate) fn theta_cov(&self, a: usize, b: usize) -> Real {
        let (n, l) = (self.n, self.n + 2 + self.np);
        let (ra, rb) = (n + 2 + a, n + 2 + b);
        let mut s = 0.0;
        for j in 0..=ra.min(rb) {
            s += self.root[ra * l + j] * self.root[rb * l + j];
        }
        s
    }
}

impl FilterState for Augmented {
    fn k(&self) -> usize {
        self.k
    }
    fn x(&self) -> &[Real] {
        &self.mean[..self.n]
    }
    /// P(k) of x: the n x n block of the augmented covariance, S_x S_x' with S_x the
    /// leading n x n block of S (S is lower triangular).
    fn cov_into(&self, out: &mut [Real]) {
        let (n, l) = (self.n, self.n + 2 + self.np);
        for i in 0..n {
            for j in 0..=i {
                let mut s = 0.0;
                for q in 0..=j {
                    s += self.root[i * l + q] * self.root[j * l + q];
                }
                out[i * n + j] = s;
                out[j * n + i] = s;
            }
        }
    }
    fn o(&self) -> Real {
        self.o
    }
    /// v̂(k): the sigma-point mean of the backlash output at k.
    fn v(&self) -> Real {
        self.v
    }
    /// zone(k): the backlash's zone at the posterior mean.
    fn zone(&self) -> u8 {
        self.zone
    }
    fn updated(&self) -> bool {
        self.updated
    }
    fn innovation(&self) -> &[Real] {
        &self.innovation[..self.p]
    }
    fn innovation_cov(&self) -> &[Real] {
        &self.s[..self.p * self.p]
    }
}
