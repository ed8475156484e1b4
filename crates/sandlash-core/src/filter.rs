//! The paper's filters on the switched model: the modified Kalman filter (MKF, eqs.
//! (13)-(14), notes §5), the same switched model updated at every step (SKF), and the
//! conventional KF on the cascade with the backlash as identity (notes §6).
//!
//! The covariance is carried in square-root form, P = L L' with L square, and never
//! propagated itself: the time update triangularises [A_i L, L_Q] (L_Q L_Q' = Q) by
//! orthogonal transformations ([`crate::linalg::tria`]); the measurement update of one
//! observed output is Potter's, L = L- (I - alpha f f'), and of several the array form
//! of the crate's Kalman update ([`crate::kalman::SqrtUpdate`]). P is then positive
//! semidefinite by construction, and definite whenever the prior is, for every Q >= 0
//! and R > 0; the reported P(k) is L L', formed once per step. The prediction and the
//! gate are this module's. The dispatch over every method, the
//! unscented filter included, is [`crate::estimator`]'s.

use crate::real::Real;
use crate::backlash::Zone;
use crate::error::Error;
use crate::error::all_finite;
use crate::kalman::{Measurement, Observed, SqrtUpdateN};
use crate::linalg::{psd_factor, sqrt, tria};
use crate::real::CANCELLATION_TOL;
use crate::model::Model;
use crate::step::{at_step, check_prior, check_step, EstimateOut, FilterState};
use crate::{MAX_OUTPUTS, MAX_STATES};

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;
/// The states the array form of the update serves here: it runs only when two or more
/// outputs are observed (one is Potter's update), so a capacity of one output needs
/// none of its scratch.
const SQRT_STATES: usize = if MO > 1 { MS } else { 0 };
/// The square-root update sized for the switched filters' state (not the unscented
/// engine's augmented one).
type FilterSqrt = SqrtUpdateN<{ MO + SQRT_STATES }, { (MO + SQRT_STATES) * (MO + SQRT_STATES) }>;

/// Which switched Kalman filter: the methods a [`Filter`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SwitchedMethod {
    /// The paper's MKF: switched model, update gated by Phi = 1 only in the memory zone,
    /// exactly as eq. (14) is printed.
    Mkf,
    /// Switched model, update at every step.
    Skf,
    /// Conventional KF on the linear cascade with v = o.
    Kf,
}

impl SwitchedMethod {
    /// The method's name: "mkf", "skf" or "kf".
    pub fn name(self) -> &'static str {
        match self {
            SwitchedMethod::Mkf => "mkf",
            SwitchedMethod::Skf => "skf",
            SwitchedMethod::Kf => "kf",
        }
    }
    /// Parses "mkf", "skf" or "kf".
    pub fn from_name(name: &str) -> Option<SwitchedMethod> {
        match name {
            "mkf" => Some(SwitchedMethod::Mkf),
            "skf" => Some(SwitchedMethod::Skf),
            "kf" => Some(SwitchedMethod::Kf),
            _ => None,
        }
    }
}

/// The zone code reported by the conventional KF, whose model has no backlash.
pub const NO_ZONE: u8 = 0;

/// The state of a running filter, and nothing else: the estimate x̂(k), P(k), the
/// backlash memory (ô(k), v̂(k), zone(k)) and the last step's innovation, plus scratch
/// space so that [`Filter::step`] allocates nothing. Read it through [`FilterState`].
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Filter {
    method: SwitchedMethod,
    n1: usize,
    n: usize,
    p: usize,
    k: usize,
    x: [Real; MS],
    // P(k) = L L', and its factor L (lower triangular), both n x n compact
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    cov: [Real; MS * MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    root: [Real; MS * MS],
    // whether root is lower triangular (it is not after Potter's update)
    lower: bool,
    o: Real,
    v: Real,
    zone: u8,
    updated: bool,
    innovation: [Real; MO],
    s: [Real; MO * MO],
    // scratch: the predicted mean, the time update's array [A L, L_Q] (n x 2n, row
    // stride 2n), the posterior (mean, factor, P) before it is accepted
    xp: [Real; MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    pre: [Real; MS * 2 * MS],
    pool: [usize; MS],
    x_new: [Real; MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    root_new: [Real; MS * MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    cov_new: [Real; MS * MS],
    // scratch only: not part of a checkpoint
    #[cfg_attr(feature = "serde", serde(skip))]
    sqrt: FilterSqrt,
}

impl Filter {
    /// Starts a filter at k = 0 from the prior x̂(0) = `x0`, P(0) = `p0` (n x n,
    /// positive semidefinite). y(0) is not used (notes §5); zone(0) and v̂(0) come from
    /// the backlash on ô(0) = C1 x̂1(0) with ô(-1) = ô(0), v̂(-1) = v0.
    pub fn new(m: &Model, method: SwitchedMethod, x0: &[Real], p0: &[Real]) -> Result<Filter, Error> {
        check_prior(m, x0, p0)?;
        let n = m.n();
        let mut root = [0.0; MS * MS];
        if !psd_factor(p0, n, &mut root[..n * n]) {
            return Err(Error::Invalid { field: "P0", reason: "must be positive semidefinite" });
        }
        let (n, p) = (m.n(), m.p());
        let mut f = Filter {
            method,
            n1: m.n1(),
            n,
            p,
            k: 0,
            x: [0.0; MS],
            cov: [0.0; MS * MS],
            root,
            lower: true,
            o: 0.0,
            v: 0.0,
            zone: NO_ZONE,
            updated: false,
            innovation: [Real::NAN; MO],
            s: [Real::NAN; MO * MO],
            xp: [0.0; MS],
            pre: [0.0; MS * 2 * MS],
            pool: [0; MS],
            x_new: [0.0; MS],
            root_new: [0.0; MS * MS],
            cov_new: [0.0; MS * MS],
            sqrt: FilterSqrt::new(),
        };
        f.x[..n].copy_from_slice(x0);
        // P(0) is reported as given; the filter runs on its factor
        f.cov[..n * n].copy_from_slice(p0);
        let o = f.output_o(m);
        f.set_backlash(m, o, o, m.backlash().v0);
        Ok(f)
    }

    /// ô = C1 x̂1 of the current estimate.
    #[inline(always)]
    fn output_o(&self, m: &Model) -> Real {
        let mut o = 0.0;
        for j in 0..m.n1() {
            o += m.c1[j] * self.x[j];
        }
        o
    }

    /// The backlash of notes §2 on the filter's own ô (for the KF: v = o, no zone).
    #[inline(always)]
    fn set_backlash(&mut self, m: &Model, o: Real, o_prev: Real, v_prev: Real) {
        self.o = o;
        if self.method == SwitchedMethod::Kf {
            self.v = o;
            self.zone = NO_ZONE;
        } else {
            let (v, zone) = m.backlash().step(o, o_prev, v_prev);
            self.v = v;
            self.zone = zone as u8;
        }
    }

    /// One step k -> k+1 with u(k) and y(k+1) (p entries; a NaN entry is a missing
    /// measurement, and a step with none observed only predicts). Returns whether the
    /// measurement update was applied. On error the filter is left unchanged; an
    /// estimate or covariance that would become non-finite is [`Error::Diverged`].
    pub fn step(&mut self, m: &Model, u: Real, y: &[Real]) -> Result<bool, Error> {
        with_state_dim!(self.n, |n| self.step_n(m, u, y, n))
    }

    #[inline(always)]
    fn step_n(&mut self, m: &Model, u: Real, y: &[Real], n: usize) -> Result<bool, Error> {
        let p = self.p;
        // the model has the filter's n1, n2 = n - n1 and p
        check_step(m, self.n1, n - self.n1, p, self.k, u, y)?;
        // the update works on y - c: its innovation is y - C x - c
        let y_debiased = m.debias(y);
        let y = &y_debiased[..p];

        // ---- predict, eq. (13), with i = zone(k) ----
        let (a, eta, eta_scale): (&[Real], &[Real], Real) = match self.method {
            SwitchedMethod::Kf => (m.a_kf(), m.eta1(), 0.0),
            _ => match self.zone {
                1 => (m.a(Zone::Rising), m.eta1(), 1.0),
                3 => (m.a(Zone::Falling), m.eta3(), 1.0),
                // eta_2 = [0; B22] v̂(k-1), and v̂(k) = v̂(k-1) in the memory zone
                _ => (m.a(Zone::Memory), m.eta2(), self.v),
            },
        };
        // x̂(k+1|k) = A_i x̂(k) + B u(k) + eta_i
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..n {
                s += a[i * n + j] * self.x[j];
            }
            self.xp[i] = s + m.b[i] * u + eta_scale * eta[i];
        }
        // P(k+1|k) = A_i P(k) A_i' + Q = L- L-' with L- = tria([A_i L, L_Q])
        let (lq, w) = (m.q_factor(), 2 * n);
        for i in 0..n {
            let row = &mut self.pre[i * w..(i + 1) * w];
            // (A_i L)_ij: L is square, lower triangular unless the last step updated
            // with Potter's form (then sum over every l)
            for j in 0..n {
                let mut s = 0.0;
                let from = if self.lower { j } else { 0 };
                for l in from..n {
                    s += a[i * n + l] * self.root[l * n + j];
                }
                row[j] = s;
            }
            row[n..w].copy_from_slice(&lq[i * n..(i + 1) * n]);
        }
        // the Cholesky factor of the formed P- (it leaves P- in cov_new's lower
        // triangle and L- in root_new), or the orthogonal triangularisation
        let formed = self.factor_predicted(m.q(), n, w);
        if !formed {
            tria(&mut self.pre[..n * w], n, w, w, n, 0.0, &mut self.pool);
        }

        // ---- gate, eq. (14): Phi = 1 only in the memory zone for the MKF ----
        let obs = Observed::of(y);
        let phi = !obs.is_empty() && (self.method != SwitchedMethod::Mkf || self.zone == Zone::Memory as u8);

        let mut potter = None;
        if phi && obs.len() == 1 {
            // ---- update with the one observed component a of y (Potter's square-root
            // form): f = L-' c', sigma = f'f + R_aa = S, g = L- f = P- c', and
            // L = L- (I - alpha f f') with alpha = 1 / (sigma + sqrt(sigma R_aa)), so
            // that L L' = P- - g g' / sigma exactly; L is square, not triangular ----
            let ia = obs.indices()[0];
            let c = &m.c()[ia * n..(ia + 1) * n];
            let r = m.r()[ia * p + ia];
            let mut f = [0.0; MS];
            for j in 0..n {
                let mut s = 0.0;
                for l in j..n {
                    s += c[l] * self.pre[l * w + j];
                }
                f[j] = s;
            }
            let mut sigma = r;
            for j in 0..n {
                sigma += f[j] * f[j];
            }
            let mut g = [0.0; MS];
            for i in 0..n {
                let mut s = 0.0;
                for j in 0..=i {
                    s += self.pre[i * w + j] * f[j];
                }
                g[i] = s;
            }
            let alpha = 1.0 / (sigma + sqrt(sigma * r));
            let mut cx = 0.0;
            for l in 0..n {
                cx += c[l] * self.xp[l];
            }
            let e = y[ia] - cx;
            let ke = e / sigma;
            for i in 0..n {
                self.x_new[i] = self.xp[i] + g[i] * ke;
                let ag = alpha * g[i];
                for j in 0..n {
                    let lij = if j <= i { self.pre[i * w + j] } else { 0.0 };
                    self.root_new[i * n + j] = lij - ag * f[j];
                }
            }
            potter = Some((ia, e, sigma));
        } else if phi {
            // ---- several observed components: the array form (lower triangular) ----
            // (never reached with a capacity of one output: Observed holds at most one)
            // (L- is the first n columns of the array, row stride 2n)
            let meas = Measurement { c: m.c(), cols: n, r: m.r(), p };
            self.sqrt.update(&meas, m.r_factor(), &obs, y, &self.xp[..n], &mut self.pre[..n * w], &mut self.x_new[..n],
                             n, w, n, 0.0, self.k + 1)?;
        } else {
            self.x_new[..n].copy_from_slice(&self.xp[..n]);
        }
        if !phi && formed {
            // a prediction only, and P- was formed: P = P-, L = L- (in root_new)
            for i in 0..n {
                for j in 0..i {
                    self.cov_new[j * n + i] = self.cov_new[i * n + j];
                }
            }
        } else {
            if potter.is_none() {
                // the posterior factor is the array's first n columns, lower triangular
                for i in 0..n {
                    for j in 0..n {
                        self.root_new[i * n + j] = if j <= i { self.pre[i * w + j] } else { 0.0 };
                    }
                }
            }
            // P = L L' (L lower triangular except after Potter's update)
            for i in 0..n {
                for j in 0..=i {
                    let mut s = 0.0;
                    let to = if potter.is_none() { j + 1 } else { n };
                    for l in 0..to {
                        s += self.root_new[i * n + l] * self.root_new[j * n + l];
                    }
                    self.cov_new[i * n + j] = s;
                    self.cov_new[j * n + i] = s;
                }
            }
        }
        let step = self.k + 1;
        if !all_finite(&self.x_new[..n]) {
            return Err(Error::diverged(m, self.method.name(), "estimate", step, &self.x_new[..n]));
        }
        if !all_finite(&self.cov_new[..n * n]) {
            return Err(Error::diverged(m, self.method.name(), "covariance", step, &self.cov_new[..n * n]));
        }
        self.x[..n].copy_from_slice(&self.x_new[..n]);
        self.root[..n * n].copy_from_slice(&self.root_new[..n * n]);
        self.lower = potter.is_none();
        self.cov[..n * n].copy_from_slice(&self.cov_new[..n * n]);
        if let Some((ia, e, sigma)) = potter {
            self.innovation = [Real::NAN; MO];
            self.s = [Real::NAN; MO * MO];
            self.innovation[ia] = e;
            self.s[ia * p + ia] = sigma;
        } else if phi {
            self.sqrt.report(&obs, p, &mut self.innovation, &mut self.s);
        } else {
            self.innovation = [Real::NAN; MO];
            self.s = [Real::NAN; MO * MO];
        }
        self.updated = phi;
        self.k += 1;

        // ---- the backlash on the new estimate: zone(k+1), v̂(k+1) ----
        let o = self.output_o(m);
        let (o_prev, v_prev) = (self.o, self.v);
        self.set_backlash(m, o, o_prev, v_prev);
        Ok(phi)
    }

    /// The predicted factor the short way, where that is as accurate as the orthogonal
    /// one: with M = A_i L in the array's first n columns, the Cholesky factor of
    /// P- = M M' + Q, formed, into those columns. Refused (false, the array untouched)
    /// as soon as a pivot falls below 1e-8 of its diagonal entry: then forming P- has
    /// cost digits that matter (or would make it indefinite), and [`tria`] on [M, L_Q]
    /// takes over. Where every pivot passes, the two factors agree to rounding (both
    /// reproduce P- to within a few ulps of its norm), and the Cholesky's chain of n
    /// square roots and divisions is about half the reflections' (the step is short
    /// enough for that chain to be its cost).
    #[inline(always)]
    fn factor_predicted(&mut self, q: &[Real], n: usize, w: usize) -> bool {
        // P- (lower triangle) into cov_new
        for i in 0..n {
            for j in 0..=i {
                let mut s = q[i * n + j];
                for l in 0..n {
                    s += self.pre[i * w + l] * self.pre[j * w + l];
                }
                self.cov_new[i * n + j] = s;
            }
        }
        // Cholesky into root_new
        for j in 0..n {
            let mut d = self.cov_new[j * n + j];
            for k in 0..j {
                d -= self.root_new[j * n + k] * self.root_new[j * n + k];
            }
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(d > CANCELLATION_TOL * self.cov_new[j * n + j]) {
                return false;
            }
            let ljj = sqrt(d);
            let inv = 1.0 / ljj;
            self.root_new[j * n + j] = ljj;
            for i in j + 1..n {
                let mut v = self.cov_new[i * n + j];
                for k in 0..j {
                    v -= self.root_new[i * n + k] * self.root_new[j * n + k];
                }
                self.root_new[i * n + j] = v * inv;
            }
        }
        for i in 0..n {
            for j in 0..n {
                self.pre[i * w + j] = if j <= i { self.root_new[i * n + j] } else { 0.0 };
            }
        }
        true
    }

    /// The method.
    pub fn method(&self) -> SwitchedMethod {
        self.method
    }
    /// The dimensions (n1, n, p) the filter was made for.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.n1, self.n, self.p)
    }
    /// P(k), n x n row-major, borrowed (what [`FilterState::cov_into`] copies).
    pub fn cov(&self) -> &[Real] {
        &self.cov[..self.n * self.n]
    }
    /// The square factor L of P(k) = L L' that the filter carries, n x n row-major:
    /// lower triangular after a prediction (and at k = 0, the factor of P0), full after
    /// a measurement update of one output (Potter's form).
    pub fn cov_factor(&self) -> &[Real] {
        &self.root[..self.n * self.n]
    }
}

impl FilterState for Filter {
    fn k(&self) -> usize {
        self.k
    }
    fn x(&self) -> &[Real] {
        &self.x[..self.n]
    }
    fn cov_into(&self, out: &mut [Real]) {
        out.copy_from_slice(self.cov())
    }
    fn o(&self) -> Real {
        self.o
    }
    /// v̂(k) (for the KF: ô(k)).
    fn v(&self) -> Real {
        self.v
    }
    /// zone(k): 1, 2, 3, or [`NO_ZONE`] for the KF.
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

/// Runs a switched filter over N = `u.len()` steps into `out` (checked by the caller,
/// N > 0): the loop of [`crate::estimate_into`] for mkf, skf and kf.
pub(crate) fn run_into(m: &Model, method: SwitchedMethod, u: &[Real], y: &[Real], x0: &[Real], p0: &[Real],
                       out: EstimateOut<'_>) -> Result<(), Error> {
    let mut f = Filter::new(m, method, x0, p0)?;
    with_state_dim!(m.n(), |k| run_n(m, &mut f, u, y, out, k))
}

/// The loop of [`run_into`] for a given n (inlined once per n, see `Filter::step`).
///
/// It is `step::run_rows` specialised for speed, not a second version of it: the
/// same rows in the same order, but with n a constant it calls `step_n` directly and
/// copies x̂ and P with lengths known at compile time. Going through `run_rows` (a
/// closure over `step_n`, rows written through `FilterState` with n at run time)
/// measured about twice the instructions per step for mkf, skf and kf (callgrind,
/// `examples/time_filters.rs`), so this loop stays; keep the two in step.
#[inline(always)]
fn run_n(m: &Model, f: &mut Filter, u: &[Real], y: &[Real], mut out: EstimateOut<'_>, n: usize) -> Result<(), Error> {
    let p = m.p();
    for k in 0..u.len() {
        if k > 0 {
            f.step_n(m, u[k - 1], &y[k * p..(k + 1) * p], n).map_err(|e| at_step(e, k, p))?;
        }
        out.cov_row(k, n).copy_from_slice(&f.cov[..n * n]);
        out.write_row(k, &f.x[..n], f.zone, f.v, f.updated, &f.innovation[..p], &f.s[..p * p]);
    }
    Ok(())
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;
    use crate::model::tests::paper_sim;
    use crate::model::ModelSpec;
    use crate::Backlash;

    fn prior(n: usize, x: f64, p: f64) -> ([f64; MS], [f64; MS * MS]) {
        let mut x0 = [0.0; MS];
        let mut p0 = [0.0; MS * MS];
        for i in 0..n {
            x0[i] = x;
            p0[i * n + i] = p;
        }
        (x0, p0)
    }

    #[test]
    fn scalar_kalman_matches_hand_computation() {
        // L1 = 1/(1) static-ish: a11 = 0.5, L2 a22 = 0.5, identity backlash; kf on it,
        // one step worked by hand.
        let m = Model::new(&ModelSpec {
            n1: 1,
            n2: 1,
            p: 1,
            p1: 0,
            a11: &[0.5],
            b11: &[1.0],
            c1: &[1.0],
            backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.0, d2: 0.0, v0: 0.0 },
            a22: &[0.5],
            b22: &[1.0],
            cy1: &[],
            c2: &[1.0],
            offset: &[0.0],
            q: &[1.0, 0.0, 0.0, 1.0],
            r: &[1.0],
        })
        .unwrap();
        let mut f = Filter::new(&m, SwitchedMethod::Kf, &[0.0, 0.0], &[1.0, 0.0, 0.0, 1.0]).unwrap();
        assert!(f.step(&m, 2.0, &[3.0]).unwrap());
        // A = [[.5, 0], [1, .5]]; x- = [2, 0]; P- = A A' + I = [[1.25, .5], [.5, 2.25]]
        // S = 2.25 + 1 = 3.25; K = [.5, 2.25] / 3.25; e = 3
        let k = [0.5 / 3.25, 2.25 / 3.25];
        let want_x = [2.0 + 3.0 * k[0], 3.0 * k[1]];
        // P = P- - K S K' (equal to the Joseph form in exact arithmetic)
        let want_p = [1.25 - 0.25 / 3.25, 0.5 - 0.5 * 2.25 / 3.25, 0.5 - 0.5 * 2.25 / 3.25, 2.25 - 2.25 * 2.25 / 3.25];
        for i in 0..2 {
            assert!((f.x()[i] - want_x[i]).abs() < 1e-14);
        }
        for i in 0..4 {
            assert!((f.cov()[i] - want_p[i]).abs() < 1e-14);
        }
        assert!((f.innovation()[0] - 3.0).abs() < 1e-15);
        assert!((f.innovation_cov()[0] - 3.25).abs() < 1e-15);
        assert_eq!(f.zone(), NO_ZONE);
    }

    #[test]
    fn mkf_updates_only_in_memory_zone_and_nan_only_predicts() {
        let m = paper_sim();
        let (x0, p0) = prior(4, 0.5, 1e6);
        for method in [SwitchedMethod::Mkf, SwitchedMethod::Skf, SwitchedMethod::Kf] {
            let mut f = Filter::new(&m, method, &x0[..4], &p0[..16]).unwrap();
            for k in 0..200 {
                let u = 5.0 * (0.05 * k as f64).sin();
                let zone = f.zone();
                let y = if k % 7 == 3 { f64::NAN } else { 0.1 * (0.05 * k as f64).sin() };
                let updated = f.step(&m, u, &[y]).unwrap();
                let expect = !y.is_nan() && (method != SwitchedMethod::Mkf || zone == 2);
                assert_eq!(updated, expect, "method {method:?} step {k}");
                assert_eq!(f.innovation()[0].is_nan(), !expect);
            }
            assert!(f.cov().iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn rejects_bad_prior_and_data() {
        let m = paper_sim();
        let (x0, p0) = prior(4, 0.0, 1.0);
        assert!(matches!(Filter::new(&m, SwitchedMethod::Mkf, &x0[..3], &p0[..16]), Err(Error::Dimension { field: "x0", .. })));
        let mut bad = p0;
        bad[1] = 0.5;
        assert!(matches!(Filter::new(&m, SwitchedMethod::Mkf, &x0[..4], &bad[..16]), Err(Error::Invalid { field: "P0", .. })));
        let mut f = Filter::new(&m, SwitchedMethod::Mkf, &x0[..4], &p0[..16]).unwrap();
        let before = f.clone();
        assert!(matches!(f.step(&m, f64::NAN, &[0.0]), Err(Error::NonFinite { field: "u", .. })));
        assert!(matches!(f.step(&m, 0.0, &[0.0, 1.0]), Err(Error::Dimension { field: "y", .. })));
        assert_eq!(f.x(), before.x());
    }

    /// A model with the orders n1, n2 (one output), stable and with a backlash.
    fn chain(n1: usize, n2: usize) -> Model {
        let n = n1 + n2;
        let (mut a11, mut a22, mut q) = ([0.0; MS * MS], [0.0; MS * MS], [0.0; MS * MS]);
        for i in 0..n1 {
            a11[i * n1 + i] = 0.5;
        }
        for i in 0..n2 {
            a22[i * n2 + i] = 0.5;
        }
        for i in 0..n {
            q[i * n + i] = 0.01;
        }
        Model::new(&ModelSpec {
            n1,
            n2,
            p: 1,
            p1: 0,
            a11: &a11[..n1 * n1],
            b11: &[1.0; MS][..n1],
            c1: &[1.0; MS][..n1],
            backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.1, d2: 0.1, v0: 0.0 },
            a22: &a22[..n2 * n2],
            b22: &[1.0; MS][..n2],
            cy1: &[],
            c2: &[1.0; MS][..n2],
            offset: &[0.0],
            q: &q[..n * n],
            r: &[0.1],
        })
        .unwrap()
    }

    #[test]
    fn no_process_noise_and_an_exact_sensor_keep_p_positive_semidefinite() {
        // paper-xaxis with Q = 0, R = 1e-12 and P0 = 1e6 I: the Joseph form stopped with
        // a non-positive S at steps 37 (mkf), 6 (skf), 7 (kf). P = L L' >= 0 by
        // construction, and 20 000 steps run without error. The triangular form of L
        // has a nonzero diagonal (P definite) for the first 100 steps; later the x1 block's two directions decay like 0.688^k and 0.594^k,
        // their ratio passes 1e-16 near step 270 and the smaller one is below rounding
        // (a zero pivot; P's smallest eigenvalue is then below the double format's
        // resolution of the larger, 0.473^k, and later below its range, near step 900).
        let m = Model::new(&ModelSpec {
            n1: 2,
            n2: 2,
            p: 1,
            p1: 0,
            a11: &[0.0, 1.0, 0.4084, 0.0943],
            b11: &[0.1589, 0.2581],
            c1: &[1.0, 0.0],
            backlash: Backlash { m1: 1.0, m2: 0.9895, d1: 0.1119, d2: 0.1486, v0: 0.0 },
            a22: &[0.0, 1.0, 0.4981, 0.4771],
            b22: &[1.0, 0.63],
            cy1: &[],
            c2: &[1.0, 0.0],
            offset: &[0.0],
            q: &[0.0; 16],
            r: &[1e-12],
        })
        .unwrap();
        let (x0, p0) = prior(4, 0.5, 1e6);
        for method in [SwitchedMethod::Mkf, SwitchedMethod::Skf, SwitchedMethod::Kf] {
            let mut f = Filter::new(&m, method, &x0[..4], &p0[..16]).unwrap();
            // the true system, noise-free (Q = 0), measured exactly
            let (mut x, mut mem) = ([0.0f64; 4], (f64::NAN, 0.0));
            for k in 0..20_000usize {
                let square = if (k % 400) < 200 { 0.5 } else { -0.5 };
                let u = square + 0.573 * libm::sin(2.0 * core::f64::consts::PI * k as f64 / 40.0);
                let o = x[0];
                let o_prev = if mem.0.is_nan() { o } else { mem.0 };
                let (v, _) = m.backlash().step(o, o_prev, mem.1);
                x = [x[1] + 0.1589 * u, 0.4084 * x[0] + 0.0943 * x[1] + 0.2581 * u, x[3] + v,
                     0.4981 * x[2] + 0.4771 * x[3] + 0.63 * v];
                mem = (o, v);
                f.step(&m, u, &[x[2]]).unwrap_or_else(|e| panic!("{method:?} step {k}: {e}"));
                // the factor's own triangular form (P = L L' whatever L is): finite
                // always, with a nonzero diagonal early on
                let mut l = [0.0; 16];
                l.copy_from_slice(f.cov_factor());
                crate::linalg::tria(&mut l, 4, 4, 4, 4, 0.0, &mut [0usize; 4]);
                for i in 0..4 {
                    assert!(l[i * 4 + i].is_finite(), "{method:?} step {k}");
                    if k < 100 {
                        assert!(l[i * 4 + i] != 0.0, "{method:?} step {k}: a zero pivot");
                    }
                }
                assert!(f.cov().iter().all(|v| v.is_finite()));
            }
            // the exact sensor and no noise: the estimate has converged to the state
            if method != SwitchedMethod::Kf {
                assert!((f.x()[2] - x[2]).abs() < 1e-9, "{method:?}: {:?} vs {:?}", f.x(), x);
            }
        }
    }

    #[test]
    fn an_offset_is_taken_off_y_and_a_motor_row_measures_x1() {
        // paper-xaxis with a motor encoder (Cy1 = C1 = [1, 0], y_1 = x1_1 + c_1) before
        // the load row, offsets c = [2, -1]; R_11 = 1e-12, an exact motor sensor
        let spec = |offset: &'static [f64]| ModelSpec {
            n1: 2,
            n2: 2,
            p: 2,
            p1: 1,
            a11: &[0.0, 1.0, 0.4084, 0.0943],
            b11: &[0.1589, 0.2581],
            c1: &[1.0, 0.0],
            backlash: Backlash { m1: 1.0, m2: 0.9895, d1: 0.1119, d2: 0.1486, v0: 0.0 },
            a22: &[0.0, 1.0, 0.4981, 0.4771],
            b22: &[1.0, 0.63],
            cy1: &[1.0, 0.0],
            c2: &[1.0, 0.0],
            offset,
            q: &[1e-4, 0.0, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 1e-4],
            r: &[1e-12, 0.0, 0.0, 1e-3],
        };
        let (with_c, without) = (Model::new(&spec(&[2.0, -1.0])).unwrap(), Model::new(&spec(&[0.0, 0.0])).unwrap());
        let (x0, p0) = prior(4, 0.0, 1.0);
        for method in [SwitchedMethod::Mkf, SwitchedMethod::Skf, SwitchedMethod::Kf] {
            let mut f = Filter::new(&with_c, method, &x0[..4], &p0[..16]).unwrap();
            let mut g = Filter::new(&without, method, &x0[..4], &p0[..16]).unwrap();
            for k in 0..50 {
                let u = libm::sin(0.3 * k as f64);
                let y = [2.0 + 0.5 * libm::sin(0.2 * k as f64), -1.0 + 0.1 * k as f64];
                let updated = f.step(&with_c, u, &y).unwrap();
                g.step(&without, u, &[y[0] - 2.0, y[1] + 1.0]).unwrap();
                // (with c, y) is (without, y - c), to the bit: y - c is the one subtraction
                assert_eq!(f.x(), g.x(), "{method:?} step {k}");
                assert_eq!(f.cov(), g.cov(), "{method:?} step {k}");
                assert!(f.innovation().iter().zip(g.innovation()).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{method:?} step {k}");
                // the exact motor row pins x1_1 to y_1 - c_1 after every update
                if updated {
                    // (to within R_11 / P-_11 <= R_11 / Q_11 = 1e-8 of the innovation,
                    // which is below 2 here)
                    assert!((f.x()[0] - (y[0] - 2.0)).abs() < 1e-7, "{method:?} step {k}: {:?}", f.x());
                }
            }
        }
    }

    #[test]
    fn rejects_a_model_of_other_dimensions() {
        // a filter for n1 = 1, n2 = 2 stepped with a model of another n, or of the same
        // n split otherwise: the same error, and the filter unchanged
        let m = chain(1, 2);
        let (x0, p0) = prior(3, 0.0, 1.0);
        for method in [SwitchedMethod::Mkf, SwitchedMethod::Skf, SwitchedMethod::Kf] {
            let mut f = Filter::new(&m, method, &x0[..3], &p0[..9]).unwrap();
            for other in [chain(2, 1), chain(2, 2), chain(1, 1)] {
                let e = f.step(&other, 0.0, &[0.0]).unwrap_err();
                assert!(matches!(e, Error::Invalid { field: "model", reason: "has other dimensions than the filter" }));
                assert_eq!(f.k(), 0);
            }
            assert!(f.step(&m, 0.0, &[0.0]).is_ok());
        }
    }
}
