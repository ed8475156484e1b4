//! Recursive pseudo-linear least squares with key-term separation: the per-sample loop
//! of `sandlash.identify.recursive_pls` (whose module docstring derives the regression).
//!
//! With m1 = 1 and L2's first Markov parameter 1, and the backlash's key term v(k-1)
//! separated by its switching functions f1 (rising), f2 (memory), f3 (falling) of step
//! k-1 (and in the rising branch the key term o(k-1) of L1 once more),
//!
//! ```text
//! y(k) - f2 v̂(k-2) - f3 ô(k-1) = phi(k)' p,
//! phi(k) = [y(k-i), v̂(k-i) (i >= 2), f1 ô(k-1-i), f1 u(k-1-i), -f1, f3 ô(k-1), f3],
//! p = [a2 (n2), b2_2.. (n2 - 1), a1 (n1), b1 (n1), d1, m2 - 1, m2 d2],
//! ```
//!
//! and p is estimated by recursive least squares with forgetting lambda:
//!
//! ```text
//! e = target - phi' p,   g = P phi / (lambda + phi' P phi),
//! p <- p + g e,          P <- (P - g (P phi)') / lambda, symmetrised,
//! ```
//!
//! then projected onto d1 >= 0, m2 >= `m2_guard`, m2 d2 >= 0. ô(k) comes from L1's
//! difference equation with the latest parameters (an auxiliary model), v̂(k) and the
//! zone from the backlash ([`Backlash::step`], with m1 = 1 and the latest d1, m2, d2)
//! on ô. A pass starts the internal signals from rest and keeps p and P.
//!
//! Nothing here allocates: the signals at the lags the regression reads are kept in
//! fixed-size shift registers, and the caller owns the history buffer.

use crate::backlash::Backlash;
use crate::error::Error;
use crate::linalg::sqrt;
use crate::MAX_STATES;

/// The largest number of regression parameters, 2 n1 + 2 n2 + 2 with n1 + n2 at most
/// [`MAX_STATES`].
pub const MAX_REGRESSORS: usize = 2 * MAX_STATES + 2;

const MR: usize = MAX_REGRESSORS;
// lags kept of o and v: o(j - i) for i <= n1, v(j - i) for i <= n2 - 1
const LAGS: usize = MAX_STATES + 1;

/// The orders and the tuning of a [`RecursivePls`].
#[derive(Debug, Clone, Copy)]
pub struct RecursiveConfig {
    /// Order of L1, >= 1.
    pub n1: usize,
    /// Order of L2, >= 1 (n1 + n2 <= [`MAX_STATES`]).
    pub n2: usize,
    /// Forgetting factor lambda, in (0, 1].
    pub forgetting: f64,
    /// The recursion guard of m2: after every update m2 >= `m2_guard` (> 0), and the
    /// backlash of the auxiliary model runs with at least it. A guard of the recursion,
    /// not a model floor: it keeps the regression's estimate of m2 away from 0, where
    /// the backlash's falling threshold v / m2 is undefined.
    pub m2_guard: f64,
}

/// The recursion's state: the parameter vector p and its covariance P.
#[derive(Debug, Clone)]
pub struct RecursivePls {
    cfg: RecursiveConfig,
    size: usize,
    p: [f64; MR],
    cov: [f64; MR * MR],
}

/// `max(a, b)` as Python's builtin computes it (the first argument unless the second
/// is larger), so that the projections match the reference loop to the bit.
#[inline(always)]
fn py_max(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

impl RecursivePls {
    /// The number of regression parameters of orders (n1, n2): 2 n1 + 2 n2 + 2.
    pub fn size_of(n1: usize, n2: usize) -> usize {
        2 * n1 + 2 * n2 + 2
    }

    /// Starts from the parameters `p_start` (in the order of the module docstring) with
    /// the covariance `p0` I.
    pub fn new(cfg: RecursiveConfig, p_start: &[f64], p0: f64) -> Result<RecursivePls, Error> {
        if cfg.n1 == 0 {
            return Err(Error::Invalid { field: "n1", reason: "must be at least 1" });
        }
        if cfg.n2 == 0 {
            return Err(Error::Invalid { field: "n2", reason: "must be at least 1" });
        }
        if cfg.n1 + cfg.n2 > MAX_STATES {
            return Err(Error::TooLarge { field: "n1 + n2", max: MAX_STATES, got: cfg.n1 + cfg.n2 });
        }
        if !(cfg.forgetting > 0.0 && cfg.forgetting <= 1.0) {
            return Err(Error::Invalid { field: "forgetting", reason: "must be in (0, 1]" });
        }
        if !(cfg.m2_guard > 0.0 && cfg.m2_guard.is_finite()) {
            return Err(Error::Invalid { field: "m2_guard", reason: "must be a finite number > 0" });
        }
        if !(p0.is_finite() && p0 > 0.0) {
            return Err(Error::Invalid { field: "p0", reason: "must be a finite number > 0" });
        }
        let size = Self::size_of(cfg.n1, cfg.n2);
        if p_start.len() != size {
            return Err(Error::Dimension { field: "p", expected: size, got: p_start.len() });
        }
        if let Some(index) = p_start.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { field: "p", index });
        }
        let mut r = RecursivePls { cfg, size, p: [0.0; MR], cov: [0.0; MR * MR] };
        r.p[..size].copy_from_slice(p_start);
        // P = p0 I
        for i in 0..size {
            for j in 0..size {
                r.cov[i * size + j] = p0 * if i == j { 1.0 } else { 0.0 };
            }
        }
        Ok(r)
    }

    /// The current parameters p.
    pub fn params(&self) -> &[f64] {
        &self.p[..self.size]
    }

    /// The current covariance P, size x size.
    pub fn cov(&self) -> &[f64] {
        &self.cov[..self.size * self.size]
    }

    /// One pass over the record `u`, `y` (N each; u finite, y NaN where missing): the
    /// internal signals start from rest, p and P carry over. After each update at k,
    /// row k of `history` (N x size) receives p and `updated[k]` is set to true; the
    /// other rows are left as they are (the first samples, whose regressors reach
    /// before the record, and those whose y or regressors are missing). Returns the RMS
    /// of the a-priori residuals e.
    pub fn pass(&mut self, u: &[f64], y: &[f64], history: &mut [f64], updated: &mut [bool]) -> Result<f64, Error> {
        let (n1, n2, size) = (self.cfg.n1, self.cfg.n2, self.size);
        let (lambda, guard) = (self.cfg.forgetting, self.cfg.m2_guard);
        let big_n = u.len();
        if y.len() != big_n {
            return Err(Error::Dimension { field: "y", expected: big_n, got: y.len() });
        }
        if history.len() != big_n * size {
            return Err(Error::Dimension { field: "history", expected: big_n * size, got: history.len() });
        }
        if updated.len() != big_n {
            return Err(Error::Dimension { field: "updated", expected: big_n, got: updated.len() });
        }
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { field: "u", index });
        }
        if let Some(index) = y.iter().position(|v| v.is_infinite()) {
            return Err(Error::NonFinite { field: "y", index });
        }
        let i_a1 = 2 * n2 - 1;
        let i_b1 = i_a1 + n1;
        let i_d1 = size - 3;
        // the first k whose regressors lie inside the record
        let start = n2.max(n1 + 1) + 1;
        let p = &mut self.p;
        let cov = &mut self.cov;
        // o_lag[i] = ô(j - i), v_lag[i] = v̂(j - i) at step k = j + 1 (zero before the record)
        let mut o_lag = [0.0; LAGS];
        let mut v_lag = [0.0; LAGS];
        let mut phi = [0.0; MR];
        let mut pphi = [0.0; MR];
        let (mut sq, mut count) = (0.0, 0usize);
        for k in 1..big_n {
            let j = k - 1;
            for i in (1..LAGS).rev() {
                o_lag[i] = o_lag[i - 1];
                v_lag[i] = v_lag[i - 1];
            }
            // ô(k-1) from L1's difference equation with the latest parameters
            let mut oj = 0.0;
            for i in 1..=n1 {
                if j >= i {
                    oj += p[i_a1 + i - 1] * o_lag[i] + p[i_b1 + i - 1] * u[j - i];
                }
            }
            // the backlash at k-1 with the latest d1, m2, d2 (projected)
            let d1 = py_max(p[i_d1], 0.0);
            let m2 = py_max(1.0 + p[i_d1 + 1], guard);
            let d2 = py_max(p[i_d1 + 2], 0.0) / m2;
            let vprev = if j >= 1 { v_lag[1] } else { 0.0 };
            let oprev = if j >= 1 { o_lag[1] } else { oj };
            let (vj, zone) = Backlash { m1: 1.0, m2, d1, d2, v0: 0.0 }.step(oj, oprev, vprev);
            o_lag[0] = oj;
            v_lag[0] = vj;
            if k < start || !y[k].is_finite() || !y[k - n2..k].iter().all(|v| v.is_finite()) {
                continue;
            }
            let zone = zone as u8;
            let (f1, f2, f3) = ((zone == 1) as u8 as f64, (zone == 2) as u8 as f64, (zone == 3) as u8 as f64);
            // phi(k)
            for i in 0..n2 {
                phi[i] = y[k - 1 - i];
            }
            for i in 2..=n2 {
                // v̂(k - i) = v̂(j + 1 - i)
                phi[n2 + i - 2] = v_lag[i - 1];
            }
            for i in 1..=n1 {
                phi[i_a1 + i - 1] = f1 * o_lag[i];
                phi[i_b1 + i - 1] = f1 * u[j - i];
            }
            phi[i_d1] = -f1;
            phi[i_d1 + 1] = f3 * oj;
            phi[i_d1 + 2] = f3;
            // e = y(k) - f2 v̂(k-2) - f3 ô(k-1) - phi' p
            let target = y[k] - f2 * vprev - f3 * oj;
            let mut fit = 0.0;
            for i in 0..size {
                fit += phi[i] * p[i];
            }
            let e = target - fit;
            // P phi and lambda + phi' P phi
            for i in 0..size {
                let mut s = 0.0;
                for l in 0..size {
                    s += cov[i * size + l] * phi[l];
                }
                pphi[i] = s;
            }
            let mut quad = 0.0;
            for i in 0..size {
                quad += phi[i] * pphi[i];
            }
            let denom = lambda + quad;
            // g = P phi / denom; p <- p + g e; P <- (P - g (P phi)') / lambda
            for i in 0..size {
                let g = pphi[i] / denom;
                p[i] += g * e;
                for l in 0..size {
                    cov[i * size + l] = (cov[i * size + l] - g * pphi[l]) / lambda;
                }
            }
            // P <- (P + P') / 2
            for i in 0..size {
                for l in i + 1..size {
                    let s = 0.5 * (cov[i * size + l] + cov[l * size + i]);
                    cov[i * size + l] = s;
                    cov[l * size + i] = s;
                }
            }
            // the projections: d1 >= 0, m2 >= the guard, m2 d2 >= 0
            p[i_d1] = py_max(p[i_d1], 0.0);
            p[i_d1 + 1] = py_max(p[i_d1 + 1], guard - 1.0);
            p[i_d1 + 2] = py_max(p[i_d1 + 2], 0.0);
            sq += e * e;
            count += 1;
            history[k * size..(k + 1) * size].copy_from_slice(&p[..size]);
            updated[k] = true;
        }
        Ok(sqrt(sq / count.max(1) as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_noise_free_first_order_system() {
        // n1 = n2 = 1: o(k) = a1 o(k-1) + b1 u(k-1), y(k) = a2 y(k-1) + v(k-1), with a
        // backlash (m1 = 1, m2 = 0.9, d1 = 0.1, d2 = 0.05); the truth as start stays put
        let (a1, b1, a2) = (0.5, 1.0, 0.6);
        let bl = Backlash { m1: 1.0, m2: 0.9, d1: 0.1, d2: 0.05, v0: 0.0 };
        let big_n = 400;
        let u: [f64; 400] = core::array::from_fn(|k| if (k / 25) % 2 == 0 { 1.0 } else { -1.0 });
        let mut y = [0.0; 400];
        let (mut o, mut v) = ([0.0; 400], [0.0; 400]);
        for k in 0..big_n {
            if k >= 1 {
                o[k - 1] = if k >= 2 { a1 * o[k - 2] + b1 * u[k - 2] } else { 0.0 };
                let (op, vp) = if k >= 2 { (o[k - 2], v[k - 2]) } else { (o[0], 0.0) };
                v[k - 1] = bl.step(o[k - 1], op, vp).0;
                y[k] = a2 * y[k - 1] + v[k - 1];
            }
        }
        let truth = [a2, a1, b1, bl.d1, bl.m2 - 1.0, bl.m2 * bl.d2];
        let cfg = RecursiveConfig { n1: 1, n2: 1, forgetting: 1.0, m2_guard: 0.05 };
        let mut r = RecursivePls::new(cfg, &truth, 1e-6).unwrap();
        let mut hist = [f64::NAN; 400 * 6];
        let mut upd = [false; 400];
        let rms = r.pass(&u, &y, &mut hist, &mut upd).unwrap();
        assert!(!upd[0] && upd[399]);
        assert!(rms < 1e-12, "rms {rms}");
        for (a, b) in r.params().iter().zip(&truth) {
            assert!((a - b).abs() < 1e-9);
        }
        // the first rows (regressors before the record) are left alone
        assert!(hist[..6].iter().all(|v| v.is_nan()));
        assert!(matches!(RecursivePls::new(cfg, &truth[..5], 1.0), Err(Error::Dimension { .. })));
        let bad = RecursiveConfig { forgetting: 0.0, ..cfg };
        assert!(matches!(RecursivePls::new(bad, &truth, 1.0), Err(Error::Invalid { field: "forgetting", .. })));
    }
}
