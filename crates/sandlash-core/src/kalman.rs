//! The one Kalman measurement update of the crate, and the one selection of the
//! observed (not missing) outputs.
//!
//! Every filter that conditions a Gaussian on a linear measurement y = C z + r,
//! r ~ N(0, R), does it here: the switched Kalman filters ([`crate::filter`]) on
//! x = [x1; x2], the unscented engine ([`crate::unscented`], and so the tracker) on its
//! augmented state z = [x; v(k-1); o(k-1); theta], and the Rao-Blackwellised particle
// (a link only where the particle filters are built, with `std`)
#![cfg_attr(feature = "std", doc = " filter ([`crate::particle`]) on x2 alone. Only the observed components of y enter:")]
#![cfg_attr(not(feature = "std"), doc = " filter (`particle`, with `std`) on x2 alone. Only the observed components of y enter:")]
//! [`Observed`] lists them, and the update uses C_o (their rows of C) and R_oo.
//!
//! The covariance update is the Joseph form, multiplied out in its factored order
//! without forming I - K C_o, so that it costs O(n^2 mo) instead of O(n^3):
//!
//! ```text
//! S = C_o P- C_o' + R_oo,   K = P- C_o' S^-1   (K' = S^-1 (C_o P-), by Cholesky)
//! x = x- + K (y_o - C_o x-)
//! T = (I - K C_o) P- = P- - K (C_o P-)
//! P = T (I - K C_o)' + K R_oo K' = T - (T C_o') K' + (K R_oo) K'
//! ```
//!
//! The order of the floating-point operations is part of the contract: it is the order
//! the switched filters have always used, so their numbers do not change.
//!
//! The state has `dim` entries and its covariances are stored row-major with row
//! stride `stride` (>= `dim`); C has p rows and acts on the first `cols` entries of the
//! state (`cols` <= `dim`, row stride `cols`). Nothing here allocates: the caller owns a
//! [`KalmanScratch`].

use crate::real::Real;
use crate::error::Error;
use crate::linalg::{cholesky, cholesky_solve, tria};
use crate::{MAX_OUTPUTS, MAX_PARAMS, MAX_STATES};

/// The largest state a measurement update handles: the unscented engine's augmented
/// state [x; v(k-1); o(k-1); theta].
pub const MAX_UPDATE_STATES: usize = MAX_STATES + 2 + MAX_PARAMS;

const ML: usize = MAX_UPDATE_STATES;
const MO: usize = MAX_OUTPUTS;

/// The components of a measurement that are observed (not NaN), in increasing order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observed {
    idx: [usize; MO],
    len: usize,
}

impl Observed {
    /// The indices of the entries of `y` that are not NaN (a NaN entry is a missing
    /// measurement). Only the first [`MAX_OUTPUTS`] entries are looked at: the step
    /// checks ([`crate::filter::Filter::step`] and the others) refuse a longer `y`.
    #[inline(always)]
    pub fn of(y: &[Real]) -> Observed {
        let mut idx = [0usize; MO];
        let mut len = 0;
        for (i, v) in y.iter().take(MO).enumerate() {
            if !v.is_nan() {
                idx[len] = i;
                len += 1;
            }
        }
        Observed { idx, len }
    }
    /// The observed indices.
    #[inline(always)]
    pub fn indices(&self) -> &[usize] {
        &self.idx[..self.len]
    }
    /// The number of observed components, mo.
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether nothing is observed.
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The indices in a fixed-size array (the first [`Self::len`] are meaningful), for
    /// loops whose length the caller makes a constant.
    #[inline(always)]
    pub fn padded(&self) -> &[usize; MO] {
        &self.idx
    }
}

/// A linear measurement y = C z + r, r ~ N(0, R), of a state z: C has `p` rows and acts
/// on the first `cols` entries of z (row-major, row stride `cols`); R is p x p.
#[derive(Debug, Clone, Copy)]
pub struct Measurement<'a> {
    /// C, p x cols.
    pub c: &'a [Real],
    /// The number of leading state entries C acts on (its columns).
    pub cols: usize,
    /// R, p x p.
    pub r: &'a [Real],
    /// The number of outputs p.
    pub p: usize,
}

/// Caller-owned scratch of a measurement update, and what the update leaves behind for
/// its caller to read: the innovation covariance S_oo, its Cholesky factor, the gain K
/// and the innovation e.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct KalmanScratch {
    // C_o P-, mo x dim (row stride ML)
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    cp: [Real; MO * ML],
    // S_oo, mo x mo (compact)
    s: [Real; MO * MO],
    // its lower Cholesky factor, mo x mo
    chol: [Real; MO * MO],
    // K, dim x mo (row stride MO)
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    gain: [Real; ML * MO],
    // T C_o' and K R_oo, dim x mo (row stride MO)
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    tc: [Real; ML * MO],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    kr: [Real; ML * MO],
    // e = y_o - C_o x-
    e: [Real; MO],
    mo: usize,
}

impl Default for KalmanScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl KalmanScratch {
    /// Zeroed scratch.
    pub const fn new() -> KalmanScratch {
        KalmanScratch {
            cp: [0.0; MO * ML],
            s: [0.0; MO * MO],
            chol: [0.0; MO * MO],
            gain: [0.0; ML * MO],
            tc: [0.0; ML * MO],
            kr: [0.0; ML * MO],
            e: [0.0; MO],
            mo: 0,
        }
    }

    /// The gain of the update with the observed components `obs` of the measurement
    /// `meas`, from the predicted covariance `pp` (dim x dim, row stride `stride`):
    /// C_o P-, S_oo, its Cholesky factor and K. Fails with
    /// [`Error::NotPositiveDefinite`] (reported at `step`) when S_oo is not positive
    /// definite; nothing of the caller's is touched either way. `obs` must not be empty.
    #[inline(always)]
    pub fn compute_gain(&mut self, meas: &Measurement<'_>, obs: &Observed, pp: &[Real], dim: usize, stride: usize,
                        step: usize) -> Result<(), Error> {
        let (c, r, p, nc) = (meas.c, meas.r, meas.p, meas.cols);
        let obs = obs.indices();
        let mo = obs.len();
        self.mo = mo;
        // CP = C_o P(k+1|k), mo x dim
        for (a, &ia) in obs.iter().enumerate() {
            for j in 0..dim {
                let mut s = 0.0;
                for l in 0..nc {
                    s += c[ia * nc + l] * pp[l * stride + j];
                }
                self.cp[a * ML + j] = s;
            }
        }
        // S = C_o P(k+1|k) C_o' + R_oo
        for (a, &ia) in obs.iter().enumerate() {
            for (b, &ib) in obs.iter().enumerate().skip(a) {
                let mut s = 0.0;
                for l in 0..nc {
                    s += self.cp[a * ML + l] * c[ib * nc + l];
                }
                let v = s + r[ia * p + ib];
                self.s[a * mo + b] = v;
                self.s[b * mo + a] = v;
            }
        }
        if !cholesky(&self.s[..mo * mo], mo, &mut self.chol[..mo * mo]) {
            return Err(Error::NotPositiveDefinite { what: "innovation covariance S", step });
        }
        // K = P C_o' S^-1, computed as K' = S^-1 (C_o P) column by column: row j of K
        // is column j of C_o P, solved in place
        for j in 0..dim {
            let row = &mut self.gain[j * MO..j * MO + mo];
            for a in 0..mo {
                row[a] = self.cp[a * ML + j];
            }
            cholesky_solve(&self.chol[..mo * mo], mo, row);
        }
        Ok(())
    }

    /// The innovation e = y_o - C_o x- of the predicted mean `xp` (kept for
    /// [`Self::correct`] and [`Self::report`]).
    #[inline(always)]
    pub fn compute_innovation(&mut self, meas: &Measurement<'_>, obs: &Observed, y: &[Real], xp: &[Real]) {
        let (c, nc) = (meas.c, meas.cols);
        for (a, &ia) in obs.indices().iter().enumerate() {
            let mut s = 0.0;
            for l in 0..nc {
                s += c[ia * nc + l] * xp[l];
            }
            self.e[a] = y[ia] - s;
        }
    }

    /// The corrected mean x = x- + K e into `x` (dim entries).
    #[inline(always)]
    pub fn correct(&self, xp: &[Real], x: &mut [Real], dim: usize) {
        let mo = self.mo;
        for i in 0..dim {
            let mut s = 0.0;
            for a in 0..mo {
                s += self.gain[i * MO + a] * self.e[a];
            }
            x[i] = xp[i] + s;
        }
    }

    /// The Joseph-form covariance P = (I - K C_o) P- (I - K C_o)' + K R_oo K' of the
    /// predicted `pp` into `p_out` (both dim x dim, row stride `stride`; exactly
    /// symmetric). Call after [`Self::compute_gain`].
    #[inline(always)]
    pub fn joseph(&mut self, meas: &Measurement<'_>, obs: &Observed, pp: &[Real], p_out: &mut [Real], dim: usize,
                  stride: usize) {
        let (c, r, p, nc) = (meas.c, meas.r, meas.p, meas.cols);
        let obs = obs.indices();
        let mo = obs.len();
        // T = (I - K C_o) P(k+1|k) = P(k+1|k) - K (C_o P(k+1|k)), into p_out
        for i in 0..dim {
            for j in 0..dim {
                let mut s = pp[i * stride + j];
                for a in 0..mo {
                    s -= self.gain[i * MO + a] * self.cp[a * ML + j];
                }
                p_out[i * stride + j] = s;
            }
        }
        // TC = T C_o' (dim x mo), and KR = K R_oo (dim x mo)
        for i in 0..dim {
            for (a, &ia) in obs.iter().enumerate() {
                let mut s = 0.0;
                for l in 0..nc {
                    s += p_out[i * stride + l] * c[ia * nc + l];
                }
                self.tc[i * MO + a] = s;
                let mut kr = 0.0;
                for (b, &ib) in obs.iter().enumerate() {
                    kr += self.gain[i * MO + b] * r[ib * p + ia];
                }
                self.kr[i * MO + a] = kr;
            }
        }
        // P = T (I - K C_o)' + K R K' = T - TC K' + KR K', the upper triangle computed
        // and mirrored. In place over T: entry (i, j >= i) reads T_ij before writing it,
        // and the mirrored write (j, i) lands where no later entry reads T.
        for i in 0..dim {
            for j in i..dim {
                let mut s = p_out[i * stride + j];
                for a in 0..mo {
                    s += (self.kr[i * MO + a] - self.tc[i * MO + a]) * self.gain[j * MO + a];
                }
                p_out[i * stride + j] = s;
                p_out[j * stride + i] = s;
            }
        }
    }

    /// The whole update of a Gaussian (x-, P-) with the observed components `obs` of
    /// `y`: [`Self::compute_gain`], [`Self::compute_innovation`], [`Self::correct`] into
    /// `x` and [`Self::joseph`] into `p_out`. On error nothing of the caller's is
    /// touched.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn update(&mut self, meas: &Measurement<'_>, obs: &Observed, y: &[Real], xp: &[Real], pp: &[Real], x: &mut [Real],
                  p_out: &mut [Real], dim: usize, stride: usize, step: usize) -> Result<(), Error> {
        self.compute_gain(meas, obs, pp, dim, stride, step)?;
        self.compute_innovation(meas, obs, y, xp);
        self.correct(xp, x, dim);
        self.joseph(meas, obs, pp, p_out, dim, stride);
        Ok(())
    }

    /// The number of observed components of the last update.
    #[inline(always)]
    pub fn observed(&self) -> usize {
        self.mo
    }
    /// S_oo of the last update, mo x mo.
    #[inline(always)]
    pub fn innovation_cov(&self) -> &[Real] {
        &self.s[..self.mo * self.mo]
    }
    /// The lower Cholesky factor of S_oo, mo x mo.
    #[inline(always)]
    pub fn cholesky(&self) -> &[Real] {
        &self.chol[..self.mo * self.mo]
    }
    /// The gain K, dim rows of row stride [`MAX_OUTPUTS`] (entry (i, a) at
    /// `i * MAX_OUTPUTS + a`, a < mo).
    #[inline(always)]
    pub fn gain(&self) -> &[Real] {
        &self.gain
    }
    /// The innovation e of the last [`Self::compute_innovation`], mo entries.
    #[inline(always)]
    pub fn innovation(&self) -> &[Real] {
        &self.e[..self.mo]
    }

    /// The innovation and S on the full output vector (p and p x p), NaN where a
    /// component was not observed.
    #[inline(always)]
    pub fn report(&self, obs: &Observed, p: usize, innovation: &mut [Real; MO], s: &mut [Real; MO * MO]) {
        let mo = self.mo;
        *innovation = [Real::NAN; MO];
        *s = [Real::NAN; MO * MO];
        for (a, &ia) in obs.indices().iter().enumerate() {
            innovation[ia] = self.e[a];
            for (b, &ib) in obs.indices().iter().enumerate() {
                s[ia * p + ib] = self.s[a * mo + b];
            }
        }
    }
}

/// The square-root form of the same measurement update, for a Gaussian whose covariance
/// is carried as a factor, P- = L- L-' (L- lower triangular): one orthogonal
/// triangularisation of the array
///
/// ```text
/// [ L_R   C_o L- ]        [ L_S   0  ]
/// [ 0     L-     ]  H  =  [ G     L  ]      (H orthogonal, linalg::tria)
/// ```
///
/// gives L_S L_S' = C_o P- C_o' + R_oo = S, G = P- C_o' L_S^-T (so K = G L_S^-1) and the
/// posterior factor L with L L' = P- - K S K' = P. P is never formed, so it stays
/// positive semidefinite (definite where P- is) for every R > 0, however small;
/// the mean is x = x- + G (L_S^-1 e).
///
/// The scratch is sized at compile time: `SA` = [`MAX_OUTPUTS`] + the largest state
/// the update serves, `SA2` = `SA` * `SA` (two parameters because stable Rust cannot
/// compute an array length from a generic one). [`SqrtUpdate`] serves the unscented
/// engine's augmented state ([`MAX_UPDATE_STATES`]); the switched filters use one sized
/// for [`MAX_STATES`] (`crate::filter`).
#[derive(Debug, Clone)]
pub struct SqrtUpdateN<const SA: usize, const SA2: usize> {
    // the array, (mo + dim) x (mo + dim), row stride SA
    arr: [Real; SA2],
    pool: [usize; SA],
    // e = y_o - C_o x-, then L_S^-1 e
    e: [Real; MO],
    // the factor of R_oo
    lr: [Real; MO * MO],
    mo: usize,
}

/// The square-root update sized for the unscented engine's augmented state.
pub type SqrtUpdate = SqrtUpdateN<{ MO + ML }, { (MO + ML) * (MO + ML) }>;

impl<const SA: usize, const SA2: usize> Default for SqrtUpdateN<SA, SA2> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const SA: usize, const SA2: usize> SqrtUpdateN<SA, SA2> {
    const SQUARE: () = assert!(SA2 == SA * SA && SA >= MO, "SA2 must be SA * SA, SA at least MAX_OUTPUTS");

    /// Zeroed scratch.
    pub const fn new() -> Self {
        let () = Self::SQUARE;
        SqrtUpdateN { arr: [0.0; SA2], pool: [0; SA], e: [0.0; MO], lr: [0.0; MO * MO], mo: 0 }
    }

    /// The update of (x-, L-) = (`xp`, `l`: dim x dim lower triangular, row stride
    /// `stride`) with the observed components `obs` (not empty) of `y`: the posterior
    /// mean into `x` and its factor into `l` in place (lower triangular). `r_factor` is the Cholesky factor of the whole R (used when
    /// every output is observed). Rows `trunc_from..dim` of the posterior factor whose
    /// remaining squared norm is at most `tol` are taken as dependent (see
    /// [`crate::linalg::tria`]). Fails with [`Error::NotPositiveDefinite`] (reported at
    /// `step`) only when R_oo has no Cholesky factor; nothing of the caller's is
    /// touched then.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn update(&mut self, meas: &Measurement<'_>, r_factor: &[Real], obs: &Observed, y: &[Real], xp: &[Real],
                  l: &mut [Real], x: &mut [Real], dim: usize, stride: usize, trunc_from: usize, tol: Real, step: usize)
                  -> Result<(), Error> {
        let (c, r, p, nc) = (meas.c, meas.r, meas.p, meas.cols);
        let idx = obs.indices();
        let mo = idx.len();
        self.mo = mo;
        // L_R: of R itself when every output is observed, else of R_oo
        if mo == p {
            self.lr[..p * p].copy_from_slice(&r_factor[..p * p]);
        } else {
            let mut roo = [0.0; MO * MO];
            for (a, &ia) in idx.iter().enumerate() {
                for (b, &ib) in idx.iter().enumerate() {
                    roo[a * mo + b] = r[ia * p + ib];
                }
            }
            if !cholesky(&roo[..mo * mo], mo, &mut self.lr[..mo * mo]) {
                return Err(Error::NotPositiveDefinite { what: "measurement covariance R_oo", step });
            }
        }
        let d = mo + dim;
        let arr = &mut self.arr;
        // the rows of the measurement: [L_R, C_o L-]; L- is lower triangular, so
        // (C_o L-)_aj sums over l >= j only
        for (a, &ia) in idx.iter().enumerate() {
            let row = &mut arr[a * SA..a * SA + d];
            for b in 0..mo {
                row[b] = if b <= a { self.lr[a * mo + b] } else { 0.0 };
            }
            for j in 0..dim {
                let mut s = 0.0;
                for q in j..nc {
                    s += c[ia * nc + q] * l[q * stride + j];
                }
                row[mo + j] = s;
            }
        }
        // the rows of the state: [0, L-]
        for i in 0..dim {
            let row = &mut arr[(mo + i) * SA..(mo + i) * SA + d];
            for b in 0..mo {
                row[b] = 0.0;
            }
            for j in 0..dim {
                row[mo + j] = if j <= i { l[i * stride + j] } else { 0.0 };
            }
        }
        tria(&mut arr[..], d, d, SA, mo + trunc_from, tol, &mut self.pool);
        // the innovation, whitened: z = L_S^-1 (y_o - C_o x-)
        for (a, &ia) in idx.iter().enumerate() {
            let mut s = 0.0;
            for q in 0..nc {
                s += c[ia * nc + q] * xp[q];
            }
            self.e[a] = y[ia] - s;
        }
        let mut z = [0.0; MO];
        for a in 0..mo {
            let mut s = self.e[a];
            for b in 0..a {
                s -= arr[a * SA + b] * z[b];
            }
            // L_S's diagonal is at least that of L_R: positive
            z[a] = s / arr[a * SA + a];
        }
        // x = x- + G z, and the posterior factor
        for i in 0..dim {
            let row = &arr[(mo + i) * SA..(mo + i) * SA + d];
            let mut s = 0.0;
            for a in 0..mo {
                s += row[a] * z[a];
            }
            x[i] = xp[i] + s;
            for j in 0..dim {
                l[i * stride + j] = row[mo + j];
            }
        }
        Ok(())
    }

    /// The number of observed components of the last update.
    #[inline(always)]
    pub fn observed(&self) -> usize {
        self.mo
    }

    /// The innovation e and S = L_S L_S' of the last update on the full output vector
    /// (p and p x p), NaN where a component was not observed.
    #[inline(always)]
    pub fn report(&self, obs: &Observed, p: usize, innovation: &mut [Real; MO], s: &mut [Real; MO * MO]) {
        let mo = self.mo;
        *innovation = [Real::NAN; MO];
        *s = [Real::NAN; MO * MO];
        let idx = obs.indices();
        for a in 0..mo {
            innovation[idx[a]] = self.e[a];
            for b in 0..=a {
                let mut v = 0.0;
                for l in 0..=b {
                    v += self.arr[a * SA + l] * self.arr[b * SA + l];
                }
                s[idx[a] * p + idx[b]] = v;
                s[idx[b] * p + idx[a]] = v;
            }
        }
    }
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;

    #[test]
    fn observed_skips_nan() {
        let o = Observed::of(&[1.0, f64::NAN, 3.0]);
        assert_eq!(o.indices(), &[0, 2]);
        assert_eq!(o.len(), 2);
        assert!(Observed::of(&[f64::NAN]).is_empty());
    }

    #[test]
    fn update_of_a_padded_state_equals_the_compact_one() {
        // a 2-state Gaussian measured by its first entry, stored compactly and with
        // row stride 3: the same numbers
        let meas = Measurement { c: &[1.0, 0.0], cols: 2, r: &[0.5], p: 1 };
        let obs = Observed::of(&[2.0]);
        let pp = [2.0, 0.5, 0.5, 1.0];
        let mut a = KalmanScratch::new();
        let (mut x, mut p) = ([0.0; 2], [0.0; 4]);
        a.update(&meas, &obs, &[2.0], &[0.0, 0.0], &pp, &mut x, &mut p, 2, 2, 1).unwrap();
        let padded = [2.0, 0.5, 9.0, 0.5, 1.0, 9.0, 9.0, 9.0, 9.0];
        let mut b = KalmanScratch::new();
        let (mut xb, mut pb) = ([0.0; 2], [7.0; 9]);
        b.update(&meas, &obs, &[2.0], &[0.0, 0.0], &padded, &mut xb, &mut pb, 2, 3, 1).unwrap();
        assert_eq!(x, xb);
        assert_eq!([pb[0], pb[1], pb[3], pb[4]], p);
        // the scalar Kalman update by hand: S = 2.5, K = [0.8, 0.2]
        assert_eq!(a.innovation_cov(), &[2.5]);
        assert!((x[0] - 1.6).abs() < 1e-15 && (x[1] - 0.4).abs() < 1e-15);
        assert!((p[0] - (2.0 - 0.8 * 2.0)).abs() < 1e-15);
        // a non-positive S is an error
        let bad = Measurement { c: &[1.0, 0.0], cols: 2, r: &[-5.0], p: 1 };
        let err = a.update(&bad, &obs, &[2.0], &[0.0, 0.0], &pp, &mut x, &mut p, 2, 2, 4).unwrap_err();
        assert_eq!(err, Error::NotPositiveDefinite { what: "innovation covariance S", step: 4 });
    }
}
