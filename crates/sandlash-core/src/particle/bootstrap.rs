//! The bootstrap particle filter (`pf`): every particle carries the whole state
//! x = [x1; x2] and its backlash memory, runs the noisy system of notes §4 with n
//! normal numbers of its own per step, and is weighted by N(y; C x + c, R) over the
//! whole state (the L1-side rows over x1, the L2-side rows over x2).
//!
//! The method has no state of its own: its part of a step is this module's
//! `MethodStep` implementation over the shared cloud of the module above.

use super::{particle_backlash, predict_x1, weigh, whitening, MethodStep, Shared, Weighed, MO, MS};
use crate::error::Error;
use crate::kalman::Observed;
use crate::linalg::cholesky;
use crate::model::Model;

/// The pf's own part of the filter: nothing (the cloud carries x = [x1; x2]).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub(super) struct Bootstrap;

impl Bootstrap {
    /// How many standard normal coordinates of the prior each particle draws at
    /// k = 0: all n (the cloud carries x = [x1; x2]).
    pub(super) fn drawn(m: &Model) -> usize {
        m.n()
    }
}

impl MethodStep for Bootstrap {
    fn name(&self) -> &'static str {
        "pf"
    }

    /// The pf's part of a step: the likelihood's covariance R_oo and its whitening,
    /// then every particle moved to k+1, weighed, and its backlash run.
    #[inline(always)]
    fn weigh(&mut self, s: &mut Shared, m: &Model, u: f64, y: &[f64], obs: &Observed, n1: usize, n2: usize)
             -> Result<Weighed, Error> {
        let p = s.p;
        let (idx, mo) = (obs.padded(), obs.len());
        // S_o = R_oo: the likelihood's covariance on the observed components
        let mut s_o = [0.0; MO * MO];
        // W = L^-1 for S_o = L L', so that e' S_o^-1 e = |W e|^2
        let mut winv = [0.0; MO * MO];
        if mo > 0 {
            for a in 0..mo {
                for b in 0..=a {
                    s_o[a * mo + b] = m.r[idx[a] * p + idx[b]];
                }
            }
            for a in 0..mo {
                for b in a + 1..mo {
                    s_o[a * mo + b] = s_o[b * mo + a];
                }
            }
            let mut chol = [0.0; MO * MO];
            if !cholesky(&s_o[..mo * mo], mo, &mut chol[..mo * mo]) {
                return Err(Error::NotPositiveDefinite { what: "innovation covariance S", step: s.k + 1 });
            }
            winv = whitening(&chol, mo);
        }
        // (one copy for a single observed output, the common case, so its loops unroll)
        let (lmax, se, see) = match mo {
            1 => propagate(s, m, u, y, idx, 1, &winv, n1, n2),
            _ => propagate(s, m, u, y, idx, mo, &winv, n1, n2),
        };
        Ok(Weighed { lmax, se, see, s_o })
    }
}

/// Moves every particle from k to k+1 (x1 and x2 with their process noise),
/// multiplies its weight by the likelihood of the `mo` observed components `obs`
/// of y(k+1), and runs its backlash at k+1. Returns the largest log-weight and the
/// sums of w_i e_i and w_i e_i e_i' (lower triangle).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn propagate(s: &mut Shared, m: &Model, u: f64, y: &[f64], obs: &[usize; MO], mo: usize, winv: &[f64; MO * MO],
             n1: usize, n2: usize) -> (f64, [f64; MO], [f64; MO * MO]) {
    let d = n1 + n2;
    let bl = m.backlash;
    let (a22, b22, c1) = (&m.a22, &m.b22, &m.c1);
    let (l11, l21, l22) = (&s.noise.l11, &s.noise.l21, &s.noise.l22);
    let cl = &mut s.cloud;
    let count = cl.count;
    let rng = &mut cl.rng;
    let zig = &cl.zig;
    let xs = &mut cl.xs[..count * d];
    let os = &mut cl.os[..count];
    let vs = &mut cl.vs[..count];
    let zs = &mut cl.zs[..count];
    let w = &cl.w[..count];
    let logw = &mut cl.logw[..count];
    let mut lmax = f64::NEG_INFINITY;
    // weighted (with the weights at k) sums of e and e e' for the innovation
    let mut se = [0.0; MO];
    let mut see = [0.0; MO * MO];
    for i in 0..count {
        let xi = &mut xs[i * d..(i + 1) * d];
        let vi = vs[i];
        let mut z = [0.0; MS];
        for j in 0..d {
            z[j] = zig.normal(rng);
        }
        // x1(k+1) = A11 x1(k) + B11 u(k) + L11 z1
        let x1n = predict_x1(m, l11, &xi[..n1], u, &z, n1);
        // x2(k+1) = A22 x2(k) + B22 v(k) + L21 z1 + L22 z2
        let mut x2n = [0.0; MS];
        for r in 0..n2 {
            let mut s = b22[r] * vi;
            for c in 0..n2 {
                s += a22[r * n2 + c] * xi[n1 + c];
            }
            for c in 0..n1 {
                s += l21[r * n1 + c] * z[c];
            }
            for c in 0..=r {
                s += l22[r * n2 + c] * z[n1 + c];
            }
            x2n[r] = s;
        }
        if mo > 0 {
            weigh(m, y, obs, mo, winv, &x1n, &x2n, n1, n2, &mut logw[i], w[i], &mut lmax, &mut se, &mut see);
        }
        xi[..n1].copy_from_slice(&x1n[..n1]);
        xi[n1..].copy_from_slice(&x2n[..n2]);
        particle_backlash(&bl, c1, &x1n, n1, &mut os[i], &mut vs[i], &mut zs[i]);
    }
    (lmax, se, see)
}
