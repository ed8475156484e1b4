//! The paper's filters on the switched model: the modified Kalman filter (MKF, eqs.
//! (13)-(14), notes §5), the same switched model updated at every step (SKF), and the
//! conventional KF on the cascade with the backlash as identity (notes §6).

use crate::backlash::Zone;
use crate::error::Error;
use crate::linalg::{cholesky, cholesky_solve, congruence_plus, relative_asymmetry};
use crate::model::Model;
use crate::{MAX_OUTPUTS, MAX_STATES};

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;

/// Which filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The paper's MKF: switched model, update gated by Phi = 1 only in the memory zone,
    /// exactly as eq. (14) is printed.
    Mkf,
    /// Switched model, update at every step.
    Skf,
    /// Conventional KF on the linear cascade with v = o.
    Kf,
    /// Unscented KF on the state augmented with the backlash memory
    /// ([`crate::unscented::UnscentedFilter`]).
    Ukf,
}

impl Method {
    /// Parses "mkf", "skf" or "kf".
    pub fn from_name(name: &str) -> Option<Method> {
        match name {
            "mkf" => Some(Method::Mkf),
            "skf" => Some(Method::Skf),
            "kf" => Some(Method::Kf),
            "ukf" => Some(Method::Ukf),
            _ => None,
        }
    }
}

/// The checks every filter's step makes on its arguments before touching its state:
/// the model has the filter's dimensions (n1, n2, p), `y` has p entries that are finite
/// or NaN (missing), and `u` is finite (`k` is reported as its index).
pub(crate) fn check_step(m: &Model, n1: usize, n2: usize, p: usize, k: usize, u: f64, y: &[f64]) -> Result<(), Error> {
    if m.n1() != n1 || m.n2() != n2 || m.p() != p {
        return Err(Error::Invalid { field: "model", reason: "has other dimensions than the filter" });
    }
    if y.len() != p {
        return Err(Error::Dimension { field: "y", expected: p, got: y.len() });
    }
    if !u.is_finite() {
        return Err(Error::NonFinite { field: "u", index: k });
    }
    if let Some(index) = y.iter().position(|v| v.is_infinite()) {
        return Err(Error::NonFinite { field: "y", index });
    }
    Ok(())
}

/// The zone code reported by the conventional KF, whose model has no backlash.
pub const NO_ZONE: u8 = 0;

/// The state of a running filter, and nothing else: the estimate x̂(k), P(k), the
/// backlash memory (ô(k), v̂(k), zone(k)) and the last step's innovation, plus scratch
/// space so that [`Filter::step`] allocates nothing.
#[derive(Debug, Clone)]
pub struct Filter {
    method: Method,
    n: usize,
    p: usize,
    k: usize,
    x: [f64; MS],
    cov: [f64; MS * MS],
    o: f64,
    v: f64,
    zone: u8,
    updated: bool,
    innovation: [f64; MO],
    s: [f64; MO * MO],
    // scratch
    xp: [f64; MS],
    pp: [f64; MS * MS],
    tmp: [f64; MS * MS],
    imkc: [f64; MS * MS],
    gain: [f64; MS * MO],
    cp: [f64; MO * MS],
    so: [f64; MO * MO],
    chol: [f64; MO * MO],
}

impl Filter {
    /// Starts a filter at k = 0 from the prior x̂(0) = `x0`, P(0) = `p0` (n x n).
    /// y(0) is not used (notes §5); zone(0) and v̂(0) come from the backlash on
    /// ô(0) = C1 x̂1(0) with ô(-1) = ô(0), v̂(-1) = v0.
    pub fn new(m: &Model, method: Method, x0: &[f64], p0: &[f64]) -> Result<Filter, Error> {
        if method == Method::Ukf {
            return Err(Error::Invalid { field: "method", reason: "ukf is not a switched Kalman filter: use UnscentedFilter" });
        }
        let (n, p) = (m.n(), m.p());
        if x0.len() != n {
            return Err(Error::Dimension { field: "x0", expected: n, got: x0.len() });
        }
        if p0.len() != n * n {
            return Err(Error::Dimension { field: "P0", expected: n * n, got: p0.len() });
        }
        if let Some(index) = x0.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { field: "x0", index });
        }
        if let Some(index) = p0.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { field: "P0", index });
        }
        if relative_asymmetry(p0, n) > 1e-12 {
            return Err(Error::Invalid { field: "P0", reason: "must be symmetric" });
        }
        if (0..n).any(|i| p0[i * n + i] < 0.0) {
            return Err(Error::Invalid { field: "P0", reason: "must have a non-negative diagonal" });
        }
        let mut f = Filter {
            method,
            n,
            p,
            k: 0,
            x: [0.0; MS],
            cov: [0.0; MS * MS],
            o: 0.0,
            v: 0.0,
            zone: NO_ZONE,
            updated: false,
            innovation: [f64::NAN; MO],
            s: [f64::NAN; MO * MO],
            xp: [0.0; MS],
            pp: [0.0; MS * MS],
            tmp: [0.0; MS * MS],
            imkc: [0.0; MS * MS],
            gain: [0.0; MS * MO],
            cp: [0.0; MO * MS],
            so: [0.0; MO * MO],
            chol: [0.0; MO * MO],
        };
        f.x[..n].copy_from_slice(x0);
        f.cov[..n * n].copy_from_slice(p0);
        let o = f.output_o(m);
        f.set_backlash(m, o, o, m.backlash().v0);
        Ok(f)
    }

    /// ô = C1 x̂1 of the current estimate.
    #[inline(always)]
    fn output_o(&self, m: &Model) -> f64 {
        let mut o = 0.0;
        for j in 0..m.n1() {
            o += m.c1[j] * self.x[j];
        }
        o
    }

    /// The backlash of notes §2 on the filter's own ô (for the KF: v = o, no zone).
    #[inline(always)]
    fn set_backlash(&mut self, m: &Model, o: f64, o_prev: f64, v_prev: f64) {
        self.o = o;
        if self.method == Method::Kf {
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
    /// measurement update was applied. On error the filter is left unchanged.
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        with_state_dim!(self.n, |n| self.step_n(m, u, y, n))
    }

    #[inline(always)]
    fn step_n(&mut self, m: &Model, u: f64, y: &[f64], n: usize) -> Result<bool, Error> {
        let p = self.p;
        if m.n() != n {
            return Err(Error::Invalid { field: "model", reason: "has other dimensions than the filter" });
        }
        check_step(m, m.n1(), n - m.n1(), p, self.k, u, y)?;

        // ---- predict, eq. (13), with i = zone(k) ----
        let (a, eta, eta_scale): (&[f64], &[f64], f64) = match self.method {
            Method::Kf => (m.a_kf(), m.eta1(), 0.0),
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
        // P(k+1|k) = A_i P(k) A_i' + Q
        congruence_plus(a, &self.cov[..n * n], m.q(), n, &mut self.tmp[..n * n], &mut self.pp[..n * n]);

        // ---- gate, eq. (14): Phi = 1 only in the memory zone for the MKF ----
        let mut obs = [0usize; MO];
        let mut mo = 0;
        for i in 0..p {
            if !y[i].is_nan() {
                obs[mo] = i;
                mo += 1;
            }
        }
        let phi = mo > 0 && (self.method != Method::Mkf || self.zone == Zone::Memory as u8);

        if phi {
            self.update(m, y, &obs[..mo], n)?;
            self.cov[..n * n].copy_from_slice(&self.tmp[..n * n]);
        } else {
            self.x[..n].copy_from_slice(&self.xp[..n]);
            self.cov[..n * n].copy_from_slice(&self.pp[..n * n]);
            self.innovation = [f64::NAN; MO];
            self.s = [f64::NAN; MO * MO];
        }
        self.updated = phi;
        self.k += 1;

        // ---- the backlash on the new estimate: zone(k+1), v̂(k+1) ----
        let o = self.output_o(m);
        let (o_prev, v_prev) = (self.o, self.v);
        self.set_backlash(m, o, o_prev, v_prev);
        Ok(phi)
    }

    /// Measurement update with the observed components `obs` of y. Writes x̂(k+1)
    /// into `x`, the innovation and S, and P(k+1) into `tmp` (the caller copies it).
    #[inline(always)]
    fn update(&mut self, m: &Model, y: &[f64], obs: &[usize], n: usize) -> Result<(), Error> {
        let (p, mo) = (self.p, obs.len());
        let c = m.c();
        let r = m.r();
        // CP = C_o P(k+1|k), mo x n
        for (a, &ia) in obs.iter().enumerate() {
            for j in 0..n {
                let mut s = 0.0;
                for l in 0..n {
                    s += c[ia * n + l] * self.pp[l * n + j];
                }
                self.cp[a * n + j] = s;
            }
        }
        // S = C_o P(k+1|k) C_o' + R_oo
        for (a, &ia) in obs.iter().enumerate() {
            for (b, &ib) in obs.iter().enumerate().skip(a) {
                let mut s = 0.0;
                for l in 0..n {
                    s += self.cp[a * n + l] * c[ib * n + l];
                }
                let v = s + r[ia * p + ib];
                self.so[a * mo + b] = v;
                self.so[b * mo + a] = v;
            }
        }
        if !cholesky(&self.so[..mo * mo], mo, &mut self.chol[..mo * mo]) {
            return Err(Error::NotPositiveDefinite { what: "innovation covariance S", step: self.k + 1 });
        }
        // K = P C_o' S^-1, computed as K' = S^-1 (C_o P) column by column
        let mut col = [0.0; MO];
        for j in 0..n {
            for a in 0..mo {
                col[a] = self.cp[a * n + j];
            }
            cholesky_solve(&self.chol[..mo * mo], mo, &mut col[..mo]);
            for a in 0..mo {
                self.gain[j * mo + a] = col[a];
            }
        }
        // e = y_o - C_o x̂(k+1|k)
        let mut e = [0.0; MO];
        for (a, &ia) in obs.iter().enumerate() {
            let mut s = 0.0;
            for l in 0..n {
                s += c[ia * n + l] * self.xp[l];
            }
            e[a] = y[ia] - s;
        }
        // x̂(k+1) = x̂(k+1|k) + K e
        for i in 0..n {
            let mut s = 0.0;
            for a in 0..mo {
                s += self.gain[i * mo + a] * e[a];
            }
            self.x[i] = self.xp[i] + s;
        }
        // Joseph form P = (I - K C_o) P(k+1|k) (I - K C_o)' + K R_oo K', multiplied out
        // in its factored order without forming I - K C_o (O(n^2 mo) instead of O(n^3)):
        // T = (I - K C_o) P(k+1|k) = P(k+1|k) - K (C_o P(k+1|k))
        for i in 0..n {
            for j in 0..n {
                let mut s = self.pp[i * n + j];
                for a in 0..mo {
                    s -= self.gain[i * mo + a] * self.cp[a * n + j];
                }
                self.cov[i * n + j] = s;
            }
        }
        // TC = T C_o' (n x mo), and KR = K R_oo (n x mo)
        for i in 0..n {
            for (a, &ia) in obs.iter().enumerate() {
                let mut s = 0.0;
                for l in 0..n {
                    s += self.cov[i * n + l] * c[ia * n + l];
                }
                self.imkc[i * MO + a] = s;
                let mut kr = 0.0;
                for (b, &ib) in obs.iter().enumerate() {
                    kr += self.gain[i * mo + b] * r[ib * p + ia];
                }
                self.imkc[MS * MO + i * MO + a] = kr;
            }
        }
        // P = T (I - K C_o)' + K R K' = T - TC K' + KR K', upper triangle mirrored
        for i in 0..n {
            for j in i..n {
                let mut s = self.cov[i * n + j];
                for a in 0..mo {
                    s += (self.imkc[MS * MO + i * MO + a] - self.imkc[i * MO + a]) * self.gain[j * mo + a];
                }
                self.tmp[i * n + j] = s;
                self.tmp[j * n + i] = s;
            }
        }
        // innovation and S on the full output vector, NaN where not observed
        self.innovation = [f64::NAN; MO];
        self.s = [f64::NAN; MO * MO];
        for (a, &ia) in obs.iter().enumerate() {
            self.innovation[ia] = e[a];
            for (b, &ib) in obs.iter().enumerate() {
                self.s[ia * p + ib] = self.so[a * mo + b];
            }
        }
        Ok(())
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }
    /// The time index k of the current estimate.
    pub fn k(&self) -> usize {
        self.k
    }
    /// x̂(k), n entries.
    pub fn x(&self) -> &[f64] {
        &self.x[..self.n]
    }
    /// P(k), n x n row-major.
    pub fn cov(&self) -> &[f64] {
        &self.cov[..self.n * self.n]
    }
    /// ô(k) = C1 x̂1(k).
    pub fn o(&self) -> f64 {
        self.o
    }
    /// v̂(k) (for the KF: ô(k)).
    pub fn v(&self) -> f64 {
        self.v
    }
    /// zone(k): 1, 2, 3, or [`NO_ZONE`] for the KF.
    pub fn zone(&self) -> u8 {
        self.zone
    }
    /// Whether the last step applied the measurement update.
    pub fn updated(&self) -> bool {
        self.updated
    }
    /// The last step's innovation y - C x̂(k|k-1), p entries, NaN where not applied.
    pub fn innovation(&self) -> &[f64] {
        &self.innovation[..self.p]
    }
    /// The last step's innovation covariance S, p x p, NaN where not applied.
    pub fn innovation_cov(&self) -> &[f64] {
        &self.s[..self.p * self.p]
    }
}

/// Any of the deterministic filters behind one type, for streaming use: the switched
/// Kalman filters ([`Filter`]) or the augmented unscented filter.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // both are fixed-size buffers; no_std has no Box
pub enum Estimator {
    /// mkf, skf or kf.
    Switched(Filter),
    /// ukf.
    Unscented(crate::unscented::UnscentedFilter),
}

impl Estimator {
    /// Starts the filter of `method` from the prior.
    pub fn new(m: &Model, method: Method, x0: &[f64], p0: &[f64]) -> Result<Estimator, Error> {
        Ok(match method {
            Method::Ukf => Estimator::Unscented(crate::unscented::UnscentedFilter::new(m, x0, p0)?),
            _ => Estimator::Switched(Filter::new(m, method, x0, p0)?),
        })
    }
    /// One step with u(k) and y(k+1); see [`Filter::step`].
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        match self {
            Estimator::Switched(f) => f.step(m, u, y),
            Estimator::Unscented(f) => f.step(m, u, y),
        }
    }
    /// The time index k.
    pub fn k(&self) -> usize {
        match self {
            Estimator::Switched(f) => f.k(),
            Estimator::Unscented(f) => f.k(),
        }
    }
    /// x̂(k).
    pub fn x(&self) -> &[f64] {
        match self {
            Estimator::Switched(f) => f.x(),
            Estimator::Unscented(f) => f.x(),
        }
    }
    /// P(k) (n x n) into `out`.
    pub fn cov_into(&self, out: &mut [f64]) {
        match self {
            Estimator::Switched(f) => out.copy_from_slice(f.cov()),
            Estimator::Unscented(f) => f.cov_into(out),
        }
    }
    /// ô(k).
    pub fn o(&self) -> f64 {
        match self {
            Estimator::Switched(f) => f.o(),
            Estimator::Unscented(f) => f.o(),
        }
    }
    /// v̂(k).
    pub fn v(&self) -> f64 {
        match self {
            Estimator::Switched(f) => f.v(),
            Estimator::Unscented(f) => f.v(),
        }
    }
    /// zone(k).
    pub fn zone(&self) -> u8 {
        match self {
            Estimator::Switched(f) => f.zone(),
            Estimator::Unscented(f) => f.zone(),
        }
    }
    /// Whether the last step updated.
    pub fn updated(&self) -> bool {
        match self {
            Estimator::Switched(f) => f.updated(),
            Estimator::Unscented(f) => f.updated(),
        }
    }
    /// The last innovation.
    pub fn innovation(&self) -> &[f64] {
        match self {
            Estimator::Switched(f) => f.innovation(),
            Estimator::Unscented(f) => f.innovation(),
        }
    }
    /// Its covariance.
    pub fn innovation_cov(&self) -> &[f64] {
        match self {
            Estimator::Switched(f) => f.innovation_cov(),
            Estimator::Unscented(f) => f.innovation_cov(),
        }
    }
}

/// Caller-owned output buffers of [`estimate_into`], N rows each.
pub struct EstimateOut<'a> {
    /// x̂(k), N x n.
    pub x: &'a mut [f64],
    /// P(k), N x n x n.
    pub p: &'a mut [f64],
    /// zone(k), N.
    pub zone: &'a mut [u8],
    /// v̂(k), N.
    pub v: &'a mut [f64],
    /// 1 where the update was applied at k, N.
    pub updated: &'a mut [u8],
    /// The innovation at k, N x p (NaN where not applied).
    pub innovation: &'a mut [f64],
    /// Its covariance S at k, N x p x p (NaN where not applied).
    pub innovation_cov: &'a mut [f64],
}

impl EstimateOut<'_> {
    /// Checks every buffer (and `y`, `y_len` entries) against N steps, n states, p outputs.
    pub(crate) fn check(&self, y_len: usize, big_n: usize, n: usize, p: usize) -> Result<(), Error> {
        let checks = [
            ("y", y_len, big_n * p),
            ("out.x", self.x.len(), big_n * n),
            ("out.p", self.p.len(), big_n * n * n),
            ("out.zone", self.zone.len(), big_n),
            ("out.v", self.v.len(), big_n),
            ("out.updated", self.updated.len(), big_n),
            ("out.innovation", self.innovation.len(), big_n * p),
            ("out.innovation_cov", self.innovation_cov.len(), big_n * p * p),
        ];
        for (field, got, expected) in checks {
            if got != expected {
                return Err(Error::Dimension { field, expected, got });
            }
        }
        Ok(())
    }

    /// Row k of P(k) (n x n), for the caller to fill.
    #[inline(always)]
    pub(crate) fn cov_row(&mut self, k: usize, n: usize) -> &mut [f64] {
        &mut self.p[k * n * n..(k + 1) * n * n]
    }

    /// Writes row k of everything but P.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn write_row(&mut self, k: usize, x: &[f64], zone: u8, v: f64, updated: bool, innovation: &[f64],
                            innovation_cov: &[f64]) {
        let (n, p, pp) = (x.len(), innovation.len(), innovation_cov.len());
        self.x[k * n..(k + 1) * n].copy_from_slice(x);
        self.zone[k] = zone;
        self.v[k] = v;
        self.updated[k] = updated as u8;
        self.innovation[k * p..(k + 1) * p].copy_from_slice(innovation);
        self.innovation_cov[k * pp..(k + 1) * pp].copy_from_slice(innovation_cov);
    }
}

/// A step error from a batch run, with the flat index into the caller's whole `u` or `y`
/// (the step itself only knows the entry within y(k)): the step from k - 1 to k.
pub(crate) fn at_step(e: Error, k: usize, p: usize) -> Error {
    match e {
        Error::NonFinite { field: "u", .. } => Error::NonFinite { field: "u", index: k - 1 },
        Error::NonFinite { field: "y", index } => Error::NonFinite { field: "y", index: k * p + index },
        other => other,
    }
}

/// Runs a filter over N = `u.len()` steps: row 0 is the prior, row k+1 follows from
/// u(k) and y(k+1) (`y` is N x p, row 0 unused). Equal, step for step, to driving a
/// [`Filter`] by hand.
#[allow(clippy::too_many_arguments)]
pub fn estimate_into(m: &Model, method: Method, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64], out: EstimateOut<'_>) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p(), u.len());
    out.check(y.len(), big_n, n, p)?;
    if big_n == 0 {
        return Ok(());
    }
    if method == Method::Ukf {
        return run_unscented(m, u, y, x0, p0, out);
    }
    let mut f = Filter::new(m, method, x0, p0)?;
    with_state_dim!(n, |k| run_n(m, &mut f, u, y, out, k))
}

/// [`estimate_into`] for the unscented filter.
fn run_unscented(m: &Model, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64], mut out: EstimateOut<'_>) -> Result<(), Error> {
    let (n, p) = (m.n(), m.p());
    let mut f = crate::unscented::UnscentedFilter::new(m, x0, p0)?;
    for k in 0..u.len() {
        if k > 0 {
            f.step(m, u[k - 1], &y[k * p..(k + 1) * p]).map_err(|e| at_step(e, k, p))?;
        }
        f.cov_into(out.cov_row(k, n));
        out.write_row(k, f.x(), f.zone(), f.v(), f.updated(), f.innovation(), f.innovation_cov());
    }
    Ok(())
}

/// The loop of [`estimate_into`] for a given n (inlined once per n, see `Filter::step`).
#[inline(always)]
fn run_n(m: &Model, f: &mut Filter, u: &[f64], y: &[f64], mut out: EstimateOut<'_>, n: usize) -> Result<(), Error> {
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

#[cfg(test)]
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
            a11: &[0.5],
            b11: &[1.0],
            c1: &[1.0],
            backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.0, d2: 0.0, v0: 0.0 },
            a22: &[0.5],
            b22: &[1.0],
            c2: &[1.0],
            q: &[1.0, 0.0, 0.0, 1.0],
            r: &[1.0],
        })
        .unwrap();
        let mut f = Filter::new(&m, Method::Kf, &[0.0, 0.0], &[1.0, 0.0, 0.0, 1.0]).unwrap();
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
        for method in [Method::Mkf, Method::Skf, Method::Kf] {
            let mut f = Filter::new(&m, method, &x0[..4], &p0[..16]).unwrap();
            for k in 0..200 {
                let u = 5.0 * (0.05 * k as f64).sin();
                let zone = f.zone();
                let y = if k % 7 == 3 { f64::NAN } else { 0.1 * (0.05 * k as f64).sin() };
                let updated = f.step(&m, u, &[y]).unwrap();
                let expect = !y.is_nan() && (method != Method::Mkf || zone == 2);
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
        assert!(matches!(Filter::new(&m, Method::Mkf, &x0[..3], &p0[..16]), Err(Error::Dimension { field: "x0", .. })));
        let mut bad = p0;
        bad[1] = 0.5;
        assert!(matches!(Filter::new(&m, Method::Mkf, &x0[..4], &bad[..16]), Err(Error::Invalid { field: "P0", .. })));
        let mut f = Filter::new(&m, Method::Mkf, &x0[..4], &p0[..16]).unwrap();
        let before = f.clone();
        assert!(matches!(f.step(&m, f64::NAN, &[0.0]), Err(Error::NonFinite { field: "u", .. })));
        assert!(matches!(f.step(&m, 0.0, &[0.0, 1.0]), Err(Error::Dimension { field: "y", .. })));
        assert_eq!(f.x(), before.x());
    }
}
