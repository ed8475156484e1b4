//! Particle filters on the exact sandwich model (notes §2 and §4): the bootstrap
//! filter (`pf`) and a Rao-Blackwellised one (`rbpf`).
//!
//! Both run the noisy system of notes §4 on every particle, in the order of the
//! simulation there: from x(k) and the backlash memory (o(k-1), v(k-1)) the backlash
//! gives zone(k), v(k); then x1(k+1) = A11 x1(k) + B11 u(k) + w1(k) and
//! x2(k+1) = A22 x2(k) + B22 v(k) + w2(k), with w = L z, L L' = Q lower triangular and
//! z standard normal. The weight of a particle is multiplied by the likelihood of
//! y(k+1) (computed in logarithms and normalised after subtracting the largest).
//!
//! * `pf` carries x = [x1; x2] on each particle and weights by N(y; C2 x2, R).
//! * `rbpf` carries x1 and the memory on each particle, and for x2, which is linear
//!   and Gaussian given the particle's sequence of v and of z1, a Kalman filter
//!   (mean m2, covariance P2). With L lower triangular, w1 = L11 z1 and
//!   w2 = L21 z1 + L22 z2, so given z1 the x2 noise is L21 z1 (known) plus L22 z2
//!   (Gaussian). The covariance recursion P2 <- A22 P2 A22' + L22 L22', and its
//!   update with C2 and R, involve neither v nor z1, and every particle starts from
//!   the same P2(0): P2 is therefore one matrix shared by all particles (and so are
//!   the gain K and the innovation covariance), and only m2 is carried per particle.
//!   The weight is the predictive likelihood N(y; C2 m2(k+1|k), C2 P2(k+1|k) C2' + R).
//!
//! Particles are resampled (systematic resampling) after the weight update whenever
//! the effective sample size ESS = 1 / sum w_i^2 falls below `ess_threshold` times
//! the number of particles. The estimate reported at each step is computed from the
//! weighted cloud before resampling.
//!
//! The particle buffers are allocated once, at construction (which needs `std`);
//! [`ParticleFilter::step`] allocates nothing (resampling writes into a second set of
//! buffers and swaps them). Random numbers come from the filter's own [`Rng`], seeded
//! explicitly (normal numbers from a [`Ziggurat`]), so a run repeats bit for bit.
//!
//! The order of the draws, which fixes every number a seed gives: at construction, for
//! each particle in turn, n normal numbers (rbpf: n1); at each step, for each particle
//! in turn, n normal numbers (rbpf: n1), and then, when the step resamples, one
//! uniform number.

use crate::error::Error;
use crate::filter::EstimateOut;
use crate::linalg::{cholesky, congruence_plus, mirror_upper};
use crate::model::Model;
use crate::rng::{Rng, Ziggurat};
use crate::{MAX_OUTPUTS, MAX_STATES};

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;

/// The largest number of particles a filter may have.
pub const MAX_PARTICLES: usize = 1_000_000;

/// The default resampling threshold, as a fraction of the number of particles.
pub const DEFAULT_ESS_THRESHOLD: f64 = 0.5;

/// Which particle filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParticleMethod {
    /// Bootstrap particle filter over the whole state x = [x1; x2].
    Pf,
    /// Rao-Blackwellised: particles over x1 and the backlash memory, a Kalman filter
    /// for x2 on each.
    Rbpf,
}

impl ParticleMethod {
    /// Parses "pf" or "rbpf".
    pub fn from_name(name: &str) -> Option<ParticleMethod> {
        match name {
            "pf" => Some(ParticleMethod::Pf),
            "rbpf" => Some(ParticleMethod::Rbpf),
            _ => None,
        }
    }
}

/// What a [`ParticleFilter`] starts from: the method, the cloud's size, the seed, the
/// resampling threshold, the prior N(x0, L0 L0') the particles are drawn from, and a
/// lower-triangular factor of Q.
#[derive(Debug, Clone, Copy)]
pub struct ParticleConfig<'a> {
    /// Which filter.
    pub method: ParticleMethod,
    /// Number of particles, 1 ..= [`MAX_PARTICLES`].
    pub particles: usize,
    /// Seed of the filter's random number generator.
    pub seed: u64,
    /// Resample when ESS < `ess_threshold` * particles; in (0, 1].
    pub ess_threshold: f64,
    /// Prior mean, n entries.
    pub x0: &'a [f64],
    /// Lower-triangular factor of the prior covariance, n x n row-major (entries above
    /// the diagonal must be zero). It may be singular.
    pub l0: &'a [f64],
    /// Lower-triangular factor L of the model's Q (L L' = Q), n x n row-major. It may
    /// be singular (zero columns where Q is).
    pub lq: &'a [f64],
}

/// A running particle filter: the cloud (states, backlash memory, weights), the
/// generator, and the estimate of the last step, plus the second set of buffers that
/// resampling writes into.
#[derive(Debug, Clone)]
pub struct ParticleFilter {
    method: ParticleMethod,
    n1: usize,
    n2: usize,
    p: usize,
    count: usize,
    k: usize,
    ess_threshold: f64,
    rng: Rng,
    zig: Ziggurat,
    // blocks of the lower-triangular noise factor, compact row-major
    l11: [f64; MS * MS],
    l21: [f64; MS * MS],
    l22: [f64; MS * MS],
    // L22 L22', the x2 noise left once z1 is known (rbpf)
    g22: [f64; MS * MS],
    // rbpf: the covariance of x2 given a particle, the same for every particle
    p2: [f64; MS * MS],
    // the cloud, particle after particle: d = n1 + n2 numbers each ([x1; x2] for pf,
    // [x1; m2] for rbpf); o(k), v(k), zone(k) of each particle's backlash; weights
    xs: Vec<f64>,
    os: Vec<f64>,
    vs: Vec<f64>,
    zs: Vec<u8>,
    w: Vec<f64>,
    logw: Vec<f64>,
    // where resampling copies the survivors to
    xs_next: Vec<f64>,
    os_next: Vec<f64>,
    vs_next: Vec<f64>,
    zs_next: Vec<u8>,
    // the estimate at k
    x: [f64; MS],
    cov: [f64; MS * MS],
    zone: u8,
    v: f64,
    updated: bool,
    innovation: [f64; MO],
    s: [f64; MO * MO],
    ess: f64,
    resampled: bool,
    // the last resampling's ancestors: particle i was copied from particle anc[i]
    anc: Vec<u32>,
    // whether all weights are 1/P (at the start and after resampling)
    uniform: bool,
    // scratch for the shared matrices of one step
    p2_pred: [f64; MS * MS],
    tmp: [f64; MS * MS],
}

fn check_square(field: &'static str, a: &[f64], n: usize) -> Result<(), Error> {
    if a.len() != n * n {
        return Err(Error::Dimension { field, expected: n * n, got: a.len() });
    }
    if let Some(index) = a.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field, index });
    }
    Ok(())
}

fn check_lower(field: &'static str, a: &[f64], n: usize) -> Result<(), Error> {
    for i in 0..n {
        for j in i + 1..n {
            if a[i * n + j] != 0.0 {
                return Err(Error::Invalid { field, reason: "must be lower triangular" });
            }
        }
    }
    Ok(())
}

impl ParticleFilter {
    /// Draws the cloud at k = 0 from the prior N(x0, L0 L0') and runs each particle's
    /// backlash on o(0) = C1 x1(0) with o(-1) = o(0), v(-1) = v0 (notes §2). The
    /// estimate at k = 0 is the cloud's (equally weighted) mean and covariance.
    ///
    /// For `rbpf` only x1(0) is drawn, x1(0) = x0_1 + L0_11 z; the Kalman filters
    /// start at the conditional mean m2(0) = x0_2 + L0_21 z and covariance
    /// P2(0) = L0_22 L0_22' of x2(0) given it.
    pub fn new(m: &Model, cfg: &ParticleConfig<'_>) -> Result<ParticleFilter, Error> {
        let (n1, n2, p) = (m.n1(), m.n2(), m.p());
        let n = n1 + n2;
        if cfg.particles == 0 || cfg.particles > MAX_PARTICLES {
            return Err(Error::Invalid { field: "particles", reason: "must be between 1 and 1000000" });
        }
        if !(cfg.ess_threshold > 0.0 && cfg.ess_threshold <= 1.0) {
            return Err(Error::Invalid { field: "ess_threshold", reason: "must be in (0, 1]" });
        }
        if cfg.x0.len() != n {
            return Err(Error::Dimension { field: "x0", expected: n, got: cfg.x0.len() });
        }
        if let Some(index) = cfg.x0.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { field: "x0", index });
        }
        check_square("L0", cfg.l0, n)?;
        check_lower("L0", cfg.l0, n)?;
        check_square("LQ", cfg.lq, n)?;
        check_lower("LQ", cfg.lq, n)?;
        // L L' must reproduce the model's Q
        let q = m.q();
        let scale = q.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(f64::MIN_POSITIVE);
        for i in 0..n {
            for j in 0..=i {
                // (L L')_ij = sum_l L_il L_jl
                let mut s = 0.0;
                for l in 0..=j {
                    s += cfg.lq[i * n + l] * cfg.lq[j * n + l];
                }
                if (s - q[i * n + j]).abs() > 1e-9 * scale {
                    return Err(Error::Invalid { field: "LQ", reason: "must be a factor of Q (L L' = Q)" });
                }
            }
        }

        let count = cfg.particles;
        let mut f = ParticleFilter {
            method: cfg.method,
            n1,
            n2,
            p,
            count,
            k: 0,
            ess_threshold: cfg.ess_threshold,
            rng: Rng::new(cfg.seed),
            zig: Ziggurat::new(),
            l11: [0.0; MS * MS],
            l21: [0.0; MS * MS],
            l22: [0.0; MS * MS],
            g22: [0.0; MS * MS],
            p2: [0.0; MS * MS],
            xs: vec![0.0; count * n],
            os: vec![0.0; count],
            vs: vec![0.0; count],
            zs: vec![0u8; count],
            w: vec![1.0 / count as f64; count],
            logw: vec![-libm::log(count as f64); count],
            xs_next: vec![0.0; count * n],
            os_next: vec![0.0; count],
            vs_next: vec![0.0; count],
            zs_next: vec![0u8; count],
            x: [0.0; MS],
            cov: [0.0; MS * MS],
            zone: 0,
            v: 0.0,
            updated: false,
            innovation: [f64::NAN; MO],
            s: [f64::NAN; MO * MO],
            ess: count as f64,
            resampled: false,
            anc: vec![0; count],
            uniform: true,
            p2_pred: [0.0; MS * MS],
            tmp: [0.0; MS * MS],
        };
        // the blocks [[L11, 0], [L21, L22]] of the noise factor
        for i in 0..n1 {
            for j in 0..n1 {
                f.l11[i * n1 + j] = cfg.lq[i * n + j];
            }
        }
        for i in 0..n2 {
            for j in 0..n1 {
                f.l21[i * n1 + j] = cfg.lq[(n1 + i) * n + j];
            }
            for j in 0..n2 {
                f.l22[i * n2 + j] = cfg.lq[(n1 + i) * n + n1 + j];
            }
        }
        // G22 = L22 L22'
        for i in 0..n2 {
            for j in 0..n2 {
                let mut s = 0.0;
                for l in 0..n2 {
                    s += f.l22[i * n2 + l] * f.l22[j * n2 + l];
                }
                f.g22[i * n2 + j] = s;
            }
        }

        let rb = cfg.method == ParticleMethod::Rbpf;
        if rb {
            // P2(0) = L0_22 L0_22', the covariance of x2(0) given x1(0)
            for i in 0..n2 {
                for j in 0..n2 {
                    let mut s = 0.0;
                    for l in 0..n2 {
                        s += cfg.l0[(n1 + i) * n + n1 + l] * cfg.l0[(n1 + j) * n + n1 + l];
                    }
                    f.p2[i * n2 + j] = s;
                }
            }
        }
        // rbpf draws only the first n1 coordinates of z; the rest would be integrated
        let drawn = if rb { n1 } else { n };
        let bl = m.backlash;
        let mut z = [0.0; MS];
        for i in 0..count {
            for zj in z[..drawn].iter_mut() {
                *zj = f.zig.normal(&mut f.rng);
            }
            let xi = &mut f.xs[i * n..(i + 1) * n];
            // x(0) = x0 + L0 z (for rbpf: [x1(0); m2(0)] from z1 alone)
            for r in 0..n {
                let mut s = cfg.x0[r];
                for c in 0..drawn.min(r + 1) {
                    s += cfg.l0[r * n + c] * z[c];
                }
                xi[r] = s;
            }
            // o(0) = C1 x1(0); the backlash with o(-1) = o(0), v(-1) = v0
            let mut o = 0.0;
            for c in 0..n1 {
                o += m.c1[c] * xi[c];
            }
            let (v, zone) = bl.step(o, o, bl.v0);
            f.os[i] = o;
            f.vs[i] = v;
            f.zs[i] = zone as u8;
        }
        f.summarise(n1, n2);
        Ok(f)
    }

    /// One step k -> k+1 with u(k) and y(k+1) (p entries; a NaN entry is a missing
    /// component, and with none observed the weights stay as they are). Returns
    /// whether y(k+1) was used.
    ///
    /// Input errors leave the filter unchanged. A numerical failure (every particle's
    /// likelihood zero or not a number, which takes states that overflow) is reported
    /// as [`Error::NotPositiveDefinite`] and leaves the cloud unusable.
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        crate::filter::check_step(m, self.n1, self.n2, self.p, self.k, u, y)?;
        // One copy of the step per (method, n1, n2) for the small orders: with the
        // dimensions constant the per-particle loops unroll (as in `Filter::step`).
        let rb = self.method == ParticleMethod::Rbpf;
        macro_rules! dispatch {
            ($(($a:literal, $b:literal))*) => {
                match (rb, self.n1, self.n2) {
                    $((true, $a, $b) => self.step_n(m, u, y, true, $a, $b),)*
                    $((false, $a, $b) => self.step_n(m, u, y, false, $a, $b),)*
                    (true, n1, n2) => self.step_n(m, u, y, true, n1, n2),
                    (false, n1, n2) => self.step_n(m, u, y, false, n1, n2),
                }
            };
        }
        dispatch!((1, 1) (1, 2) (2, 1) (2, 2) (2, 3) (3, 2) (3, 3))
    }

    #[inline(always)]
    fn step_n(&mut self, m: &Model, u: f64, y: &[f64], rb: bool, n1: usize, n2: usize) -> Result<bool, Error> {
        let (p, count) = (self.p, self.count);
        let d = n1 + n2;

        // the observed components of y(k+1)
        let mut obs = [0usize; MO];
        let mut mo = 0;
        for i in 0..p {
            if !y[i].is_nan() {
                obs[mo] = i;
                mo += 1;
            }
        }

        // ---- what all particles share this step ----
        if rb {
            // P2(k+1|k) = A22 P2(k) A22' + L22 L22'
            congruence_plus(&m.a22[..n2 * n2], &self.p2[..n2 * n2], &self.g22[..n2 * n2], n2, &mut self.tmp[..n2 * n2], &mut self.p2_pred[..n2 * n2]);
        }
        // S_o: the likelihood's covariance on the observed components
        let mut s_o = [0.0; MO * MO];
        // W = L^-1 for S_o = L L', so that e' S_o^-1 e = |W e|^2
        let mut winv = [0.0; MO * MO];
        // rbpf gain K (n2 x mo)
        let mut gain = [0.0; MS * MO];
        if mo > 0 {
            // C2o P2(k+1|k), mo x n2 (rbpf)
            let mut cp = [0.0; MO * MS];
            for (a, &ia) in obs[..mo].iter().enumerate() {
                for b in 0..=a {
                    let ib = obs[b];
                    // S_o = C2o P2(k+1|k) C2o' + R_oo for rbpf, R_oo for pf
                    s_o[a * mo + b] = m.r[ia * p + ib];
                }
                if rb {
                    for j in 0..n2 {
                        let mut s = 0.0;
                        for l in 0..n2 {
                            s += m.c2[ia * n2 + l] * self.p2_pred[l * n2 + j];
                        }
                        cp[a * n2 + j] = s;
                    }
                    for b in 0..=a {
                        let ib = obs[b];
                        let mut s = 0.0;
                        for l in 0..n2 {
                            s += cp[a * n2 + l] * m.c2[ib * n2 + l];
                        }
                        s_o[a * mo + b] += s;
                    }
                }
            }
            for a in 0..mo {
                for b in a + 1..mo {
                    s_o[a * mo + b] = s_o[b * mo + a];
                }
            }
            let mut chol = [0.0; MO * MO];
            if !cholesky(&s_o[..mo * mo], mo, &mut chol[..mo * mo]) {
                return Err(Error::NotPositiveDefinite { what: "innovation covariance S", step: self.k + 1 });
            }
            // W = L^-1 by forward substitution on the columns of I
            for c in 0..mo {
                for r in c..mo {
                    // W_rc = (delta_rc - sum_{c<=l<r} L_rl W_lc) / L_rr
                    let mut s = if r == c { 1.0 } else { 0.0 };
                    for l in c..r {
                        s -= chol[r * mo + l] * winv[l * mo + c];
                    }
                    winv[r * mo + c] = s / chol[r * mo + r];
                }
            }
            if rb {
                // K = P2(k+1|k) C2o' S_o^-1 = (W C2o P2)' W, n2 x mo
                let mut wcp = [0.0; MO * MS];
                for a in 0..mo {
                    for j in 0..n2 {
                        let mut s = 0.0;
                        for l in 0..=a {
                            s += winv[a * mo + l] * cp[l * n2 + j];
                        }
                        wcp[a * n2 + j] = s;
                    }
                }
                for j in 0..n2 {
                    for b in 0..mo {
                        let mut s = 0.0;
                        for a in b..mo {
                            s += wcp[a * n2 + j] * winv[a * mo + b];
                        }
                        gain[j * mo + b] = s;
                    }
                }
                self.joseph(m, &obs[..mo], &gain, n2);
            }
        } else if rb {
            // no measurement: P2(k+1) = P2(k+1|k)
            self.p2[..n2 * n2].copy_from_slice(&self.p2_pred[..n2 * n2]);
        }

        // ---- every particle: propagate, weigh, update m2, run its backlash ----
        // (one copy for a single observed output, the common case, so its loops unroll)
        let (lmax, se, see) = match mo {
            1 => self.propagate(m, u, y, &obs, 1, &winv, &gain, rb, n1, n2),
            _ => self.propagate(m, u, y, &obs, mo, &winv, &gain, rb, n1, n2),
        };
        let logw = &mut self.logw[..count];

        // ---- normalise the weights ----
        if mo > 0 {
            if !lmax.is_finite() {
                return Err(Error::NotPositiveDefinite { what: "the total particle weight", step: self.k + 1 });
            }
            let w = &mut self.w[..count];
            let mut total = 0.0;
            for i in 0..count {
                // w_i = exp(ln w_i - max_j ln w_j), in (0, 1]
                let wi = libm::exp(logw[i] - lmax);
                w[i] = wi;
                total += wi;
            }
            if !(total.is_finite() && total >= 1.0) {
                return Err(Error::NotPositiveDefinite { what: "the total particle weight", step: self.k + 1 });
            }
            self.uniform = false;
            let inv = 1.0 / total;
            // ln w_i <- ln w_i - ln sum_j exp(ln w_j)
            let shift = lmax + libm::log(total);
            for i in 0..count {
                w[i] *= inv;
                logw[i] -= shift;
            }
        }
        self.k += 1;
        self.updated = mo > 0;
        self.summarise(n1, n2);

        // innovation y - C x(k+1|k) of the mixture and S = C Cov(k+1|k) C' + R
        self.innovation = [f64::NAN; MO];
        self.s = [f64::NAN; MO * MO];
        for a in 0..mo {
            let ia = obs[a];
            // e = sum_i w_i e_i (the weights at k sum to one)
            self.innovation[ia] = se[a];
            for b in 0..=a {
                let ib = obs[b];
                // S = S_o + sum_i w_i e_i e_i' - e e'
                let v = s_o[a * mo + b] + see[a * mo + b] - se[a] * se[b];
                self.s[ia * p + ib] = v;
                self.s[ib * p + ia] = v;
            }
        }

        self.resampled = self.ess < self.ess_threshold * count as f64;
        if self.resampled {
            self.resample(d);
        }
        Ok(self.updated)
    }

    /// Moves every particle from k to k+1, multiplies its weight by the likelihood of
    /// the `mo` observed components `obs` of y(k+1) (W = L^-1 for the likelihood's
    /// covariance L L'), updates the rbpf means with the gain, and runs each particle's
    /// backlash at k+1. Returns the largest log-weight and the sums of w_i e_i and
    /// w_i e_i e_i' (lower triangle) over the particles' innovations e_i.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn propagate(
        &mut self,
        m: &Model,
        u: f64,
        y: &[f64],
        obs: &[usize; MO],
        mo: usize,
        winv: &[f64; MO * MO],
        gain: &[f64; MS * MO],
        rb: bool,
        n1: usize,
        n2: usize,
    ) -> (f64, [f64; MO], [f64; MO * MO]) {
        let (count, d) = (self.count, n1 + n2);
        let bl = m.backlash;
        let (a11, b11, c1) = (&m.a11, &m.b11, &m.c1);
        let (a22, b22, c2) = (&m.a22, &m.b22, &m.c2);
        let (l11, l21, l22) = (&self.l11, &self.l21, &self.l22);
        let rng = &mut self.rng;
        let zig = &self.zig;
        let xs = &mut self.xs[..count * d];
        let os = &mut self.os[..count];
        let vs = &mut self.vs[..count];
        let zs = &mut self.zs[..count];
        let w = &self.w[..count];
        let logw = &mut self.logw[..count];
        let drawn = if rb { n1 } else { d };
        let mut lmax = f64::NEG_INFINITY;
        // weighted (with the weights at k) sums of e and e e' for the innovation
        let mut se = [0.0; MO];
        let mut see = [0.0; MO * MO];
        for i in 0..count {
            let xi = &mut xs[i * d..(i + 1) * d];
            let vi = vs[i];
            let mut z = [0.0; MS];
            for j in 0..drawn {
                z[j] = zig.normal(rng);
            }
            // x1(k+1) = A11 x1(k) + B11 u(k) + L11 z1
            let mut x1n = [0.0; MS];
            for r in 0..n1 {
                let mut s = b11[r] * u;
                for c in 0..n1 {
                    s += a11[r * n1 + c] * xi[c];
                }
                for c in 0..=r {
                    s += l11[r * n1 + c] * z[c];
                }
                x1n[r] = s;
            }
            // x2(k+1) = A22 x2(k) + B22 v(k) + L21 z1 (+ L22 z2 for pf; for rbpf this is
            // m2(k+1|k) and L22 z2 lives in P2)
            let mut x2n = [0.0; MS];
            for r in 0..n2 {
                let mut s = b22[r] * vi;
                for c in 0..n2 {
                    s += a22[r * n2 + c] * xi[n1 + c];
                }
                for c in 0..n1 {
                    s += l21[r * n1 + c] * z[c];
                }
                if !rb {
                    for c in 0..=r {
                        s += l22[r * n2 + c] * z[n1 + c];
                    }
                }
                x2n[r] = s;
            }
            if mo > 0 {
                // e = y_o(k+1) - C2o x2(k+1)
                let mut e = [0.0; MO];
                for a in 0..mo {
                    let ia = obs[a];
                    let mut s = y[ia];
                    for c in 0..n2 {
                        s -= c2[ia * n2 + c] * x2n[c];
                    }
                    e[a] = s;
                }
                // ln w <- ln w - e' S_o^-1 e / 2, with e' S_o^-1 e = |W e|^2
                let mut qf = 0.0;
                for a in 0..mo {
                    let mut t = 0.0;
                    for b in 0..=a {
                        t += winv[a * mo + b] * e[b];
                    }
                    qf += t * t;
                }
                let lw = logw[i] - 0.5 * qf;
                logw[i] = lw;
                if lw > lmax {
                    lmax = lw;
                }
                let wi = w[i];
                for a in 0..mo {
                    let t = wi * e[a];
                    se[a] += t;
                    for b in 0..=a {
                        see[a * mo + b] += t * e[b];
                    }
                }
                if rb {
                    // m2(k+1) = m2(k+1|k) + K e
                    for r in 0..n2 {
                        let mut s = 0.0;
                        for a in 0..mo {
                            s += gain[r * mo + a] * e[a];
                        }
                        x2n[r] += s;
                    }
                }
            }
            xi[..n1].copy_from_slice(&x1n[..n1]);
            xi[n1..].copy_from_slice(&x2n[..n2]);
            // o(k+1) = C1 x1(k+1); the backlash with the memory o(k), v(k)
            let mut o = 0.0;
            for c in 0..n1 {
                o += c1[c] * x1n[c];
            }
            let (vn, zn) = bl.step(o, os[i], vi);
            os[i] = o;
            vs[i] = vn;
            zs[i] = zn as u8;
        }

        (lmax, se, see)
    }

    /// P2(k+1) = (I - K C2o) P2(k+1|k) (I - K C2o)' + K R_oo K' (Joseph form).
    #[inline(always)]
    fn joseph(&mut self, m: &Model, obs: &[usize], gain: &[f64], n2: usize) {
        let (p, mo) = (self.p, obs.len());
        // I - K C2o
        let mut ikc = [0.0; MS * MS];
        for i in 0..n2 {
            for j in 0..n2 {
                let mut s = if i == j { 1.0 } else { 0.0 };
                for (a, &ia) in obs.iter().enumerate() {
                    s -= gain[i * mo + a] * m.c2[ia * n2 + j];
                }
                ikc[i * n2 + j] = s;
            }
        }
        // T = (I - K C2o) P2(k+1|k)
        for i in 0..n2 {
            for j in 0..n2 {
                let mut s = 0.0;
                for l in 0..n2 {
                    s += ikc[i * n2 + l] * self.p2_pred[l * n2 + j];
                }
                self.tmp[i * n2 + j] = s;
            }
        }
        // K R_oo, n2 x mo
        let mut kr = [0.0; MS * MO];
        for i in 0..n2 {
            for (b, &ib) in obs.iter().enumerate() {
                let mut s = 0.0;
                for (a, &ia) in obs.iter().enumerate() {
                    s += gain[i * mo + a] * m.r[ia * p + ib];
                }
                kr[i * mo + b] = s;
            }
        }
        for i in 0..n2 {
            for j in i..n2 {
                // P2_ij = sum_l T_il (I - K C2o)_jl + sum_b (K R)_ib K_jb
                let mut s = 0.0;
                for l in 0..n2 {
                    s += self.tmp[i * n2 + l] * ikc[j * n2 + l];
                }
                for b in 0..mo {
                    s += kr[i * mo + b] * gain[j * mo + b];
                }
                self.p2[i * n2 + j] = s;
            }
        }
        mirror_upper(&mut self.p2[..n2 * n2], n2);
    }

    /// The estimate from the weighted cloud: mean, covariance (for rbpf with P2 added
    /// to the x2 block), mean v, the weighted-majority zone and the ESS.
    #[inline(always)]
    fn summarise(&mut self, n1: usize, n2: usize) {
        let (d, count) = (n1 + n2, self.count);
        let xs = &self.xs[..count * d];
        let w = &self.w[..count];
        let mut xm = [0.0; MS];
        let mut vm = 0.0;
        let mut zone_w = [0.0; 4];
        let mut sw2 = 0.0;
        for i in 0..count {
            let wi = w[i];
            let xi = &xs[i * d..(i + 1) * d];
            // x̄ = sum_i w_i x_i
            for c in 0..d {
                xm[c] += wi * xi[c];
            }
            // v̄ = sum_i w_i v_i
            vm += wi * self.vs[i];
            zone_w[self.zs[i] as usize & 3] += wi;
            sw2 += wi * wi;
        }
        let mut cov = [0.0; MS * MS];
        for i in 0..count {
            let wi = w[i];
            let xi = &xs[i * d..(i + 1) * d];
            let mut dx = [0.0; MS];
            for c in 0..d {
                dx[c] = xi[c] - xm[c];
            }
            // P = sum_i w_i (x_i - x̄)(x_i - x̄)' (upper triangle)
            for r in 0..d {
                let t = wi * dx[r];
                for c in r..d {
                    cov[r * d + c] += t * dx[c];
                }
            }
        }
        if self.method == ParticleMethod::Rbpf {
            // P_22 += P2: the x2 block of a Gaussian mixture with a common covariance
            for r in 0..n2 {
                for c in r..n2 {
                    cov[(n1 + r) * d + n1 + c] += self.p2[r * n2 + c];
                }
            }
        }
        mirror_upper(&mut cov[..d * d], d);
        self.x[..d].copy_from_slice(&xm[..d]);
        self.cov[..d * d].copy_from_slice(&cov[..d * d]);
        self.v = vm;
        // ties go to the lower zone code
        let mut best = 1;
        for z in 2..4 {
            if zone_w[z] > zone_w[best] {
                best = z;
            }
        }
        self.zone = best as u8;
        // ESS = 1 / sum_i w_i^2 (exactly P for equal weights)
        self.ess = if self.uniform { count as f64 } else { 1.0 / sw2 };
    }

    /// Systematic resampling: one uniform number u, and particle j is copied once for
    /// every position (i + u) / P that falls into its share of the cumulative weight.
    #[inline(always)]
    fn resample(&mut self, d: usize) {
        let count = self.count;
        let inv = 1.0 / count as f64;
        let u0 = self.rng.uniform();
        let w = &self.w[..count];
        let mut j = 0;
        let mut cum = w[0];
        for i in 0..count {
            // the i-th position (i + u) / P
            let pos = (i as f64 + u0) * inv;
            while cum < pos && j + 1 < count {
                j += 1;
                cum += w[j];
            }
            self.anc[i] = j as u32;
            self.xs_next[i * d..(i + 1) * d].copy_from_slice(&self.xs[j * d..(j + 1) * d]);
            self.os_next[i] = self.os[j];
            self.vs_next[i] = self.vs[j];
            self.zs_next[i] = self.zs[j];
        }
        core::mem::swap(&mut self.xs, &mut self.xs_next);
        core::mem::swap(&mut self.os, &mut self.os_next);
        core::mem::swap(&mut self.vs, &mut self.vs_next);
        core::mem::swap(&mut self.zs, &mut self.zs_next);
        let lw = -libm::log(count as f64);
        self.w.fill(inv);
        self.logw.fill(lw);
        self.uniform = true;
    }

    /// The method.
    pub fn method(&self) -> ParticleMethod {
        self.method
    }
    /// Number of particles.
    pub fn particles(&self) -> usize {
        self.count
    }
    /// The time index k of the current estimate.
    pub fn k(&self) -> usize {
        self.k
    }
    /// The weighted mean of the cloud at k, n entries (for rbpf: x1 and the mixture
    /// mean of x2).
    pub fn x(&self) -> &[f64] {
        &self.x[..self.n1 + self.n2]
    }
    /// The weighted covariance of the cloud at k, n x n row-major (for rbpf including
    /// the common P2 and the mixture spread).
    pub fn cov(&self) -> &[f64] {
        let n = self.n1 + self.n2;
        &self.cov[..n * n]
    }
    /// The zone with the largest total weight at k (1, 2 or 3; ties to the lower code).
    pub fn zone(&self) -> u8 {
        self.zone
    }
    /// The weighted mean of the particles' v(k).
    pub fn v(&self) -> f64 {
        self.v
    }
    /// Whether the last step used a measurement.
    pub fn updated(&self) -> bool {
        self.updated
    }
    /// The last step's innovation y - C x(k|k-1) of the cloud, p entries, NaN where not
    /// observed.
    pub fn innovation(&self) -> &[f64] {
        &self.innovation[..self.p]
    }
    /// Its covariance S = C Cov(k|k-1) C' + R, p x p, NaN where not observed.
    pub fn innovation_cov(&self) -> &[f64] {
        &self.s[..self.p * self.p]
    }
    /// The effective sample size 1 / sum w_i^2 at k, before any resampling.
    pub fn ess(&self) -> f64 {
        self.ess
    }
    /// Whether the last step resampled.
    pub fn resampled(&self) -> bool {
        self.resampled
    }
    /// The ancestors of the last resampling: particle i is a copy of the particle
    /// that had index `ancestors()[i]` before it (meaningful when [`Self::resampled`]).
    pub fn ancestors(&self) -> &[u32] {
        &self.anc
    }
    /// The particles' states, particle after particle, n1 + n2 numbers each
    /// ([x1; x2] for pf, [x1; m2] for rbpf); after resampling when that happened.
    pub fn particle_states(&self) -> &[f64] {
        &self.xs
    }
    /// The particles' normalised weights, in the order of [`Self::particle_states`].
    pub fn weights(&self) -> &[f64] {
        &self.w
    }
    /// For rbpf the covariance P2 of x2 given a particle (the same for all), n2 x n2;
    /// empty for pf.
    pub fn conditional_cov(&self) -> &[f64] {
        match self.method {
            ParticleMethod::Rbpf => &self.p2[..self.n2 * self.n2],
            ParticleMethod::Pf => &[],
        }
    }
}

/// Runs a particle filter over N = `u.len()` steps: row 0 is the cloud drawn from the
/// prior, row k+1 follows from u(k) and y(k+1) (`y` is N x p, row 0 unused). `ess`
/// (N) receives the effective sample size of each row. Equal, bit for bit, to driving
/// a [`ParticleFilter`] by hand with the same configuration.
pub fn particle_estimate_into(m: &Model, cfg: &ParticleConfig<'_>, u: &[f64], y: &[f64], mut out: EstimateOut<'_>, ess: &mut [f64]) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p(), u.len());
    out.check(y.len(), big_n, n, p)?;
    if ess.len() != big_n {
        return Err(Error::Dimension { field: "ess", expected: big_n, got: ess.len() });
    }
    let mut f = ParticleFilter::new(m, cfg)?;
    for k in 0..big_n {
        if k > 0 {
            f.step(m, u[k - 1], &y[k * p..(k + 1) * p]).map_err(|e| crate::filter::at_step(e, k, p))?;
        }
        out.cov_row(k, n).copy_from_slice(f.cov());
        out.write_row(k, f.x(), f.zone(), f.v(), f.updated(), f.innovation(), f.innovation_cov());
        ess[k] = f.ess();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::paper_sim;
    use crate::{Backlash, ModelSpec};

    fn diag(n: usize, v: f64) -> [f64; MS * MS] {
        let mut a = [0.0; MS * MS];
        for i in 0..n {
            a[i * n + i] = v;
        }
        a
    }

    fn run(m: &Model, cfg: &ParticleConfig<'_>, steps: usize) -> (Vec<f64>, Vec<f64>) {
        let mut f = ParticleFilter::new(m, cfg).unwrap();
        let mut xs = f.x().to_vec();
        let mut ess = vec![f.ess()];
        for k in 0..steps {
            let u = 5.0 * (0.05 * k as f64).sin();
            let y = if k % 11 == 4 { f64::NAN } else { 0.2 * (0.05 * k as f64 - 0.3).sin() };
            let upd = f.step(m, u, &[y]).unwrap();
            assert_eq!(upd, !y.is_nan());
            xs.extend_from_slice(f.x());
            ess.push(f.ess());
        }
        (xs, ess)
    }

    #[test]
    fn seeded_runs_repeat_and_seeds_differ() {
        let m = paper_sim();
        let q = diag(4, 0.005f64.sqrt());
        let l0 = diag(4, 1.0);
        for method in [ParticleMethod::Pf, ParticleMethod::Rbpf] {
            let cfg = ParticleConfig { method, particles: 300, seed: 9, ess_threshold: 0.5, x0: &[0.5; 4], l0: &l0[..16], lq: &q[..16] };
            let (a, ea) = run(&m, &cfg, 120);
            let (b, eb) = run(&m, &cfg, 120);
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
            assert_eq!(ea, eb);
            let (c, _) = run(&m, &ParticleConfig { seed: 10, ..cfg }, 120);
            assert!(a.iter().zip(&c).any(|(x, y)| x != y));
            assert!(a.iter().all(|v| v.is_finite()));
            // the ESS stays within [1, P]
            assert!(ea.iter().all(|&e| (1.0 - 1e-9..=300.0 + 1e-9).contains(&e)));
        }
    }

    #[test]
    fn one_particle_is_a_noisy_simulation() {
        // with one particle the filter never reweighs anything: ESS = 1, no resampling
        // (1 < 0.5 is false) and the estimate is the particle, with zero covariance
        let m = paper_sim();
        let q = diag(4, 0.005f64.sqrt());
        let l0 = diag(4, 0.0);
        let cfg = ParticleConfig { method: ParticleMethod::Pf, particles: 1, seed: 1, ess_threshold: 0.5, x0: &[0.0; 4], l0: &l0[..16], lq: &q[..16] };
        let mut f = ParticleFilter::new(&m, &cfg).unwrap();
        assert_eq!(f.x(), &[0.0; 4]);
        for _ in 0..10 {
            f.step(&m, 1.0, &[0.0]).unwrap();
            assert_eq!(f.ess(), 1.0);
            assert!(!f.resampled());
            assert!(f.cov().iter().all(|&v| v == 0.0));
            assert_eq!(f.x(), f.particle_states());
        }
    }

    #[test]
    fn rbpf_shares_a_kalman_covariance() {
        // scalar L1 and L2: P2 follows the scalar Riccati recursion exactly
        let m = Model::new(&ModelSpec {
            n1: 1,
            n2: 1,
            p: 1,
            a11: &[0.5],
            b11: &[1.0],
            c1: &[1.0],
            backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.1, d2: 0.1, v0: 0.0 },
            a22: &[0.8],
            b22: &[1.0],
            c2: &[2.0],
            q: &[0.04, 0.0, 0.0, 0.09],
            r: &[0.5],
        })
        .unwrap();
        let cfg = ParticleConfig { method: ParticleMethod::Rbpf, particles: 50, seed: 3, ess_threshold: 0.5, x0: &[0.0, 0.0], l0: &[1.0, 0.0, 0.5, 2.0], lq: &[0.2, 0.0, 0.0, 0.3] };
        let mut f = ParticleFilter::new(&m, &cfg).unwrap();
        // P2(0) = L0_22^2 = 4
        let mut p2 = 4.0;
        assert_eq!(f.conditional_cov(), &[p2]);
        for k in 0..30 {
            let y = if k == 7 { f64::NAN } else { 0.3 };
            f.step(&m, 0.2, &[y]).unwrap();
            // P2(k+1|k) = 0.64 P2 + 0.09; with a measurement K = 2 P / (4 P + 0.5)
            let pp = 0.64 * p2 + 0.09;
            if y.is_nan() {
                p2 = pp;
            } else {
                let kk = 2.0 * pp / (4.0 * pp + 0.5);
                p2 = (1.0 - 2.0 * kk) * pp * (1.0 - 2.0 * kk) + kk * 0.5 * kk;
                // S of the mixture is at least the shared part 4 P + R
                assert!(f.innovation_cov()[0] >= 4.0 * pp + 0.5 - 1e-12);
            }
            assert!((f.conditional_cov()[0] - p2).abs() < 1e-12);
            // the x2 variance of the estimate is P2 plus the spread of the means
            assert!(f.cov()[3] >= p2 - 1e-12);
        }
    }

    #[test]
    fn rejects_bad_configurations() {
        let m = paper_sim();
        let q = diag(4, 0.005f64.sqrt());
        let l0 = diag(4, 1.0);
        let good = ParticleConfig { method: ParticleMethod::Pf, particles: 10, seed: 0, ess_threshold: 0.5, x0: &[0.0; 4], l0: &l0[..16], lq: &q[..16] };
        assert!(ParticleFilter::new(&m, &good).is_ok());
        let e = ParticleFilter::new(&m, &ParticleConfig { particles: 0, ..good }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "particles", .. }));
        let e = ParticleFilter::new(&m, &ParticleConfig { ess_threshold: 0.0, ..good }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "ess_threshold", .. }));
        let e = ParticleFilter::new(&m, &ParticleConfig { ess_threshold: f64::NAN, ..good }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "ess_threshold", .. }));
        let wrong_q = diag(4, 0.1);
        let e = ParticleFilter::new(&m, &ParticleConfig { lq: &wrong_q[..16], ..good }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "LQ", .. }));
        let mut upper = l0;
        upper[1] = 0.5;
        let e = ParticleFilter::new(&m, &ParticleConfig { l0: &upper[..16], ..good }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "L0", reason: "must be lower triangular" }));
        let e = ParticleFilter::new(&m, &ParticleConfig { x0: &[0.0; 3], ..good }).unwrap_err();
        assert!(matches!(e, Error::Dimension { field: "x0", .. }));
        let mut f = ParticleFilter::new(&m, &good).unwrap();
        let before = f.clone();
        assert!(matches!(f.step(&m, f64::NAN, &[0.0]), Err(Error::NonFinite { field: "u", .. })));
        assert!(matches!(f.step(&m, 0.0, &[f64::INFINITY]), Err(Error::NonFinite { field: "y", .. })));
        assert!(matches!(f.step(&m, 0.0, &[0.0, 0.0]), Err(Error::Dimension { field: "y", .. })));
        assert_eq!(f.particle_states(), before.particle_states());
        assert_eq!(f.k(), 0);
    }
}
