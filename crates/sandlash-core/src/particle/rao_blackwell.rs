//! The Rao-Blackwellised particle filter (`rbpf`): particles over x1 and the backlash
//! memory (n1 normal numbers each per step), and for x2 a Kalman filter on each whose
//! covariance P2 is one matrix shared by all particles; see the module above for why.
//! That shared Kalman part is this method's own state (`RaoBlackwell`), which
//! nothing else holds; P2's measurement update is the crate's one Kalman update
//! ([`crate::kalman`]), whose gain then corrects every particle's mean m2 (the cloud
//! carries [x1; m2]).
//!
//! Outputs on both sides. The measurement is y = [Cy1 x1; C2 x2] + c + e, e ~ N(0, R).
//! Given a particle, x1(k+1) is known, so its L1-side rows are no measurement of x2 but
//! a known part of the predicted output: y - c - [Cy1 x1; 0] = H x2 + e with
//! H = [0; C2] (p x n2, zero rows for the p1 L1-side outputs; `Model::c_x2`). The
//! particle's Kalman part is then the linear update of x2 with H, and its weight the
//! predictive density of that measurement:
//!
//! ```text
//! e_i = y - c - [Cy1 x1_i; C2 m2_i(k+1|k)],   S = H P2(k+1|k) H' + R,
//! w_i <- w_i N(e_i; 0, S),   K = P2(k+1|k) H' S^-1,   m2_i += K e_i,
//! P2(k+1) = (I - K H) P2(k+1|k) (I - K H)' + K R K'
//! ```
//!
//! so the L1 rows enter both: the weights through e_i (their residual Cy1 x1_i differs
//! from particle to particle) and S (whose L1 block is R_11), and the Kalman part
//! through S^-1 (with R block-diagonal the gain's L1 columns vanish and the update of
//! x2 is the L2 rows' alone; a correlated R lets the L1 residual correct x2 too). P2,
//! S and K stay shared by all particles, as H and R do not depend on the particle.
//! With p1 = 0, H = C2 and this is the paper's case.

use super::{particle_backlash, predict_x1, weigh, whitening, MethodStep, Shared, Weighed, MO, MS};
use crate::error::Error;
use crate::kalman::{KalmanScratch, Measurement, Observed};
use crate::linalg::congruence_plus;
use crate::model::Model;

/// The rbpf's own part of the filter, the part of its x2 filters that all particles
/// share: the covariance P2 (and its prediction), the noise L22 L22' left once z1 is
/// known, and the update's scratch (whose gain K and innovation covariance the
/// particles read).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub(super) struct RaoBlackwell {
    // L22 L22', the x2 noise left once z1 is known
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    g22: [f64; MS * MS],
    // the covariance of x2 given a particle, the same for every particle
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    p2: [f64; MS * MS],
    // scratch for the shared matrices of one step
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    p2_pred: [f64; MS * MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    tmp: [f64; MS * MS],
    kalman: KalmanScratch,
}

impl RaoBlackwell {
    /// How many standard normal coordinates of the prior each particle draws at
    /// k = 0: n1, so x1(0) = x0_1 + L0_11 z, and the particle's Kalman filter starts
    /// at the conditional mean m2(0) = x0_2 + L0_21 z of x2(0) given it.
    pub(super) fn drawn(m: &Model) -> usize {
        m.n1()
    }

    /// The method's part for the cloud `shared` (drawn with [`Self::drawn`]) and the
    /// prior factor `l0` (n x n): G22 = L22 L22' and P2(0) = L0_22 L0_22', the
    /// covariance of x2(0) given x1(0).
    pub(super) fn new(shared: &Shared, l0: &[f64]) -> RaoBlackwell {
        let (n1, n2) = (shared.n1, shared.n2);
        let n = n1 + n2;
        let l22 = &shared.noise.l22;
        let mut rb = RaoBlackwell {
            g22: [0.0; MS * MS],
            p2: [0.0; MS * MS],
            p2_pred: [0.0; MS * MS],
            tmp: [0.0; MS * MS],
            kalman: KalmanScratch::new(),
        };
        // G22 = L22 L22'
        for i in 0..n2 {
            for j in 0..n2 {
                let mut s = 0.0;
                for l in 0..n2 {
                    s += l22[i * n2 + l] * l22[j * n2 + l];
                }
                rb.g22[i * n2 + j] = s;
            }
        }
        // P2(0) = L0_22 L0_22', the covariance of x2(0) given x1(0)
        for i in 0..n2 {
            for j in 0..n2 {
                let mut s = 0.0;
                for l in 0..n2 {
                    s += l0[(n1 + i) * n + n1 + l] * l0[(n1 + j) * n + n1 + l];
                }
                rb.p2[i * n2 + j] = s;
            }
        }
        rb
    }

    /// P2, n2 x n2.
    pub(super) fn cov(&self, n2: usize) -> &[f64] {
        &self.p2[..n2 * n2]
    }
}

impl MethodStep for RaoBlackwell {
    fn name(&self) -> &'static str {
        "rbpf"
    }

    /// The rbpf's part of a step: P2 predicted and updated once for all particles
    /// (which fixes the gain and the likelihood's covariance C2 P2(k+1|k) C2' + R),
    /// then every particle moved to k+1, weighed by its predictive likelihood, its mean
    /// m2 corrected, and its backlash run.
    #[inline(always)]
    fn weigh(&mut self, s: &mut Shared, m: &Model, u: f64, y: &[f64], obs: &Observed, n1: usize, n2: usize)
             -> Result<Weighed, Error> {
        let (p, mo) = (s.p, obs.len());
        // P2(k+1|k) = A22 P2(k) A22' + L22 L22'
        congruence_plus(&m.a22[..n2 * n2], &self.p2[..n2 * n2], &self.g22[..n2 * n2], n2, &mut self.tmp[..n2 * n2],
                        &mut self.p2_pred[..n2 * n2]);
        // S_o = Ho P2(k+1|k) Ho' + R_oo, the likelihood's covariance
        let mut s_o = [0.0; MO * MO];
        // W = L^-1 for S_o = L L', so that e' S_o^-1 e = |W e|^2
        let mut winv = [0.0; MO * MO];
        if mo > 0 {
            // K = P2(k+1|k) Ho' S_o^-1 and P2(k+1) in Joseph form, shared by all (H =
            // [0; C2]: the L1-side rows have no x2 columns, see the module's notes)
            let meas = Measurement { c: &m.c_x2[..p * n2], cols: n2, r: m.r(), p };
            self.kalman.compute_gain(&meas, obs, &self.p2_pred[..n2 * n2], n2, n2, s.k + 1)?;
            self.kalman.joseph(&meas, obs, &self.p2_pred[..n2 * n2], &mut self.p2[..n2 * n2], n2, n2);
            s_o[..mo * mo].copy_from_slice(self.kalman.innovation_cov());
            winv = whitening(self.kalman.cholesky(), mo);
        } else {
            // no measurement: P2(k+1) = P2(k+1|k)
            self.p2[..n2 * n2].copy_from_slice(&self.p2_pred[..n2 * n2]);
        }
        // (one copy for a single observed output, the common case, so its loops unroll)
        let idx = obs.padded();
        let gain = self.kalman.gain();
        let (lmax, se, see) = match mo {
            1 => propagate(s, gain, m, u, y, idx, 1, &winv, n1, n2),
            _ => propagate(s, gain, m, u, y, idx, mo, &winv, n1, n2),
        };
        Ok(Weighed { lmax, se, see, s_o })
    }

    /// P_22 += P2: the x2 block of a Gaussian mixture with a common covariance.
    #[inline(always)]
    fn add_to_cov(&self, cov: &mut [f64; MS * MS], n1: usize, n2: usize) {
        let d = n1 + n2;
        for r in 0..n2 {
            for c in r..n2 {
                cov[(n1 + r) * d + n1 + c] += self.p2[r * n2 + c];
            }
        }
    }
}

/// Moves every particle from k to k+1 (x1 with its noise, m2(k+1|k) with the part
/// L21 z1 of the x2 noise that z1 fixes), multiplies its weight by the predictive
/// likelihood of the `mo` observed components `obs` of y(k+1), corrects m2 with the
/// shared gain `gain` (n2 x mo, row stride MO), and runs its backlash at k+1. Returns
/// the largest log-weight and the sums of w_i e_i and w_i e_i e_i' (lower triangle).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn propagate(s: &mut Shared, gain: &[f64], m: &Model, u: f64, y: &[f64], obs: &[usize; MO], mo: usize,
             winv: &[f64; MO * MO], n1: usize, n2: usize) -> (f64, [f64; MO], [f64; MO * MO]) {
    let d = n1 + n2;
    let bl = m.backlash;
    let (a22, b22, c1) = (&m.a22, &m.b22, &m.c1);
    let (l11, l21) = (&s.noise.l11, &s.noise.l21);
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
        for j in 0..n1 {
            z[j] = zig.normal(rng);
        }
        // x1(k+1) = A11 x1(k) + B11 u(k) + L11 z1
        let x1n = predict_x1(m, l11, &xi[..n1], u, &z, n1);
        // m2(k+1|k) = A22 m2(k) + B22 v(k) + L21 z1 (L22 z2 lives in P2)
        let mut x2n = [0.0; MS];
        for r in 0..n2 {
            let mut s = b22[r] * vi;
            for c in 0..n2 {
                s += a22[r * n2 + c] * xi[n1 + c];
            }
            for c in 0..n1 {
                s += l21[r * n1 + c] * z[c];
            }
            x2n[r] = s;
        }
        if mo > 0 {
            let e = weigh(m, y, obs, mo, winv, &x1n, &x2n, n1, n2, &mut logw[i], w[i], &mut lmax, &mut se, &mut see);
            // m2(k+1) = m2(k+1|k) + K e
            for r in 0..n2 {
                let mut s = 0.0;
                for a in 0..mo {
                    s += gain[r * MO + a] * e[a];
                }
                x2n[r] += s;
            }
        }
        xi[..n1].copy_from_slice(&x1n[..n1]);
        xi[n1..].copy_from_slice(&x2n[..n2]);
        particle_backlash(&bl, c1, &x1n, n1, &mut os[i], &mut vs[i], &mut zs[i]);
    }
    (lmax, se, see)
}
