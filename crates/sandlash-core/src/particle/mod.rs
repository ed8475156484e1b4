//! Particle filters on the exact sandwich model (notes §2 and §4): the bootstrap
//! filter (`pf`, [`bootstrap`]) and a Rao-Blackwellised one (`rbpf`, [`rao_blackwell`]),
//! over the cloud, the weighting and the resampling they share (this module), behind
//! one public type, [`filter::ParticleFilter`].
//!
//! The parts and their imports, which go one way (upwards in this list, never down):
//! * this module: the cloud (states, backlash memory, weights, generator), the
//!   normalising of the weights, the systematic resampling, the summary of the
//!   weighted cloud, the per-particle pieces both methods use, and the `MethodStep`
//!   trait through which the shared step calls a method's own part. It imports
//!   nothing from the files below it;
//! * [`bootstrap`] and [`rao_blackwell`]: each method's own state and part of a step
//!   (the pf's is empty; the rbpf's is the Kalman filter of x2 that its particles
//!   share), each implementing `MethodStep`; they import from this module only;
//! * [`filter`]: the public [`filter::ParticleFilter`], [`filter::ParticleMethod`],
//!   [`filter::ParticleConfig`] and [`filter::particle_estimate_into`], which hold the
//!   shared part and one method's part and dispatch to them.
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
//!   The shared update of P2 is the crate's one Kalman update ([`crate::kalman`]).
//!
//! Particles are resampled (systematic resampling) after the weight update whenever
//! the effective sample size ESS = 1 / sum w_i^2 falls below `ess_threshold` times
//! the number of particles. The estimate reported at each step is computed from the
//! weighted cloud before resampling.
//!
//! The particle buffers are allocated once, at construction (which needs `std`);
//! [`filter::ParticleFilter::step`] allocates nothing (resampling writes into a second
//! set of buffers and swaps them). Random numbers come from the filter's own [`Rng`],
//! seeded explicitly (normal numbers from a [`Ziggurat`]), so a run repeats bit for bit.
//!
//! The order of the draws, which fixes every number a seed gives: at construction, for
//! each particle in turn, n normal numbers (rbpf: n1); at each step, for each particle
//! in turn, n normal numbers (rbpf: n1), and then, when the step resamples, one
//! uniform number.

pub mod bootstrap;
pub mod filter;
pub mod rao_blackwell;

use crate::backlash::Backlash;
use crate::error::{all_finite, Error};
use crate::kalman::Observed;
use crate::linalg::mirror_upper;
use crate::model::Model;
use crate::rng::{Rng, Ziggurat};
use crate::step::{check_step, FilterState};
use crate::{MAX_OUTPUTS, MAX_STATES};

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;

/// The largest number of particles a filter may have.
pub const MAX_PARTICLES: usize = 1_000_000;

/// The default resampling threshold, as a fraction of the number of particles.
pub const DEFAULT_ESS_THRESHOLD: f64 = 0.5;

/// What the shared part starts from, whichever the method: the cloud's size, the seed,
/// the resampling threshold, the prior N(x0, L0 L0') and a lower-triangular factor of Q
/// (the fields of [`filter::ParticleConfig`] but the method).
#[derive(Debug, Clone, Copy)]
struct Setup<'a> {
    particles: usize,
    seed: u64,
    ess_threshold: f64,
    x0: &'a [f64],
    l0: &'a [f64],
    lq: &'a [f64],
}

/// The cloud: every particle's state (d = n1 + n2 numbers each, what the method
/// carries), its backlash o(k), v(k), zone(k), its weight, the generator,
/// and the second set of buffers resampling copies the survivors into.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
struct Cloud {
    count: usize,
    rng: Rng,
    #[cfg_attr(feature = "serde", serde(skip))]
    zig: Ziggurat,
    xs: Vec<f64>,
    os: Vec<f64>,
    vs: Vec<f64>,
    zs: Vec<u8>,
    w: Vec<f64>,
    logw: Vec<f64>,
    xs_next: Vec<f64>,
    os_next: Vec<f64>,
    vs_next: Vec<f64>,
    zs_next: Vec<u8>,
    // the last resampling's ancestors: particle i was copied from particle anc[i]
    anc: Vec<u32>,
    // whether all weights are 1/P (at the start and after resampling)
    uniform: bool,
}

impl Cloud {
    fn new(count: usize, d: usize, seed: u64) -> Cloud {
        Cloud {
            count,
            rng: Rng::new(seed),
            zig: Ziggurat::new(),
            xs: vec![0.0; count * d],
            os: vec![0.0; count],
            vs: vec![0.0; count],
            zs: vec![0u8; count],
            w: vec![1.0 / count as f64; count],
            logw: vec![-libm::log(count as f64); count],
            xs_next: vec![0.0; count * d],
            os_next: vec![0.0; count],
            vs_next: vec![0.0; count],
            zs_next: vec![0u8; count],
            anc: vec![0; count],
            uniform: true,
        }
    }

    /// Normalises the weights after a weight update whose largest log-weight is `lmax`
    /// (an error, reported at `step`, when no particle has a finite positive weight).
    #[inline(always)]
    fn normalise(&mut self, lmax: f64, step: usize) -> Result<(), Error> {
        let count = self.count;
        if !lmax.is_finite() {
            return Err(Error::NotPositiveDefinite { what: "the total particle weight", step });
        }
        let logw = &mut self.logw[..count];
        let w = &mut self.w[..count];
        let mut total = 0.0;
        for i in 0..count {
            // w_i = exp(ln w_i - max_j ln w_j), in (0, 1]
            let wi = libm::exp(logw[i] - lmax);
            w[i] = wi;
            total += wi;
        }
        if !(total.is_finite() && total >= 1.0) {
            return Err(Error::NotPositiveDefinite { what: "the total particle weight", step });
        }
        self.uniform = false;
        let inv = 1.0 / total;
        // ln w_i <- ln w_i - ln sum_j exp(ln w_j)
        let shift = lmax + libm::log(total);
        for i in 0..count {
            w[i] *= inv;
            logw[i] -= shift;
        }
        Ok(())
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
}

/// The blocks [[L11, 0], [L21, L22]] of the lower-triangular noise factor L (L L' = Q),
/// compact row-major.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
struct NoiseBlocks {
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    l11: [f64; MS * MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    l21: [f64; MS * MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    l22: [f64; MS * MS],
}

/// What the filter reports at k, from the weighted cloud before resampling.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
struct Reported {
    x: [f64; MS],
    #[cfg_attr(feature = "serde", serde(with = "serde_big_array::BigArray"))]
    cov: [f64; MS * MS],
    zone: u8,
    v: f64,
    updated: bool,
    innovation: [f64; MO],
    s: [f64; MO * MO],
    ess: f64,
    resampled: bool,
}

/// What a method's part of a step hands to the shared rest: the largest log-weight,
/// the weighted sums of the particles' innovations e_i and e_i e_i' (lower triangle),
/// and the likelihood's covariance S_o (mo x mo, lower triangle used).
struct Weighed {
    lmax: f64,
    se: [f64; MO],
    see: [f64; MO * MO],
    s_o: [f64; MO * MO],
}

/// A method's own part of the shared step, implemented in the method's file: it moves
/// every particle to k+1 and weighs it (drawing its random numbers from the cloud's
/// generator), and may add to the reported covariance. The shared step (normalising,
/// summary, resampling) is [`Shared::step`]'s.
trait MethodStep {
    /// The method's name in errors: "pf" or "rbpf".
    fn name(&self) -> &'static str;

    /// Moves the cloud of `s` from k to k+1 with u(k) and weighs it by the observed
    /// components `obs` of y(k+1) (`n1`, `n2` are the model's orders, constants in the
    /// specialised copies of the step).
    #[allow(clippy::too_many_arguments)]
    fn weigh(&mut self, s: &mut Shared, m: &Model, u: f64, y: &[f64], obs: &Observed, n1: usize, n2: usize)
             -> Result<Weighed, Error>;

    /// Adds the method's own part to the upper triangle (entries r <= c) of the
    /// covariance `cov` (d x d, d = n1 + n2) of the weighted cloud, before it is
    /// mirrored and reported; nothing by default.
    #[inline(always)]
    fn add_to_cov(&self, cov: &mut [f64; MS * MS], n1: usize, n2: usize) {
        let _ = (cov, n1, n2);
    }
}

/// The part of a running particle filter that does not depend on the method: the
/// dimensions, the time index, the cloud, the blocks of the noise factor, the reported
/// estimate and C1.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
struct Shared {
    n1: usize,
    n2: usize,
    p: usize,
    k: usize,
    ess_threshold: f64,
    cloud: Cloud,
    noise: NoiseBlocks,
    est: Reported,
    // C1, for ô(k) = C1 x̄1(k)
    c1: [f64; MS],
}

impl Shared {
    /// Checks `setup` against the model, splits the noise factor into its blocks, and
    /// draws the cloud at k = 0 from the prior N(x0, L0 L0'), of whose standard normal
    /// coordinates z only the first `drawn` are drawn (the rest are zero): particle i
    /// holds x0 + L0 z. Each particle's backlash runs on o(0) = C1 x1(0) with
    /// o(-1) = o(0), v(-1) = v0 (notes §2). The caller then reports the estimate at
    /// k = 0 with [`Shared::summarise`] and its method.
    fn new(m: &Model, cfg: &Setup<'_>, drawn: usize) -> Result<Shared, Error> {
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
        let mut noise = NoiseBlocks { l11: [0.0; MS * MS], l21: [0.0; MS * MS], l22: [0.0; MS * MS] };
        for i in 0..n1 {
            for j in 0..n1 {
                noise.l11[i * n1 + j] = cfg.lq[i * n + j];
            }
        }
        for i in 0..n2 {
            for j in 0..n1 {
                noise.l21[i * n1 + j] = cfg.lq[(n1 + i) * n + j];
            }
            for j in 0..n2 {
                noise.l22[i * n2 + j] = cfg.lq[(n1 + i) * n + n1 + j];
            }
        }
        let mut f = Shared {
            n1,
            n2,
            p,
            k: 0,
            ess_threshold: cfg.ess_threshold,
            cloud: Cloud::new(count, n, cfg.seed),
            noise,
            est: Reported {
                x: [0.0; MS],
                cov: [0.0; MS * MS],
                zone: 0,
                v: 0.0,
                updated: false,
                innovation: [f64::NAN; MO],
                s: [f64::NAN; MO * MO],
                ess: count as f64,
                resampled: false,
            },
            c1: m.c1,
        };
        let bl = m.backlash;
        let mut z = [0.0; MS];
        let cl = &mut f.cloud;
        for i in 0..count {
            for zj in z[..drawn].iter_mut() {
                *zj = cl.zig.normal(&mut cl.rng);
            }
            let xi = &mut cl.xs[i * n..(i + 1) * n];
            // x(0) = x0 + L0 z, with z_j = 0 for j >= drawn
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
            cl.os[i] = o;
            cl.vs[i] = v;
            cl.zs[i] = zone as u8;
        }
        Ok(f)
    }

    /// One step k -> k+1 with u(k) and y(k+1) (p entries; a NaN entry is a missing
    /// component, and with none observed the weights stay as they are), the method's
    /// part by `method`: see [`filter::ParticleFilter::step`].
    #[inline(always)]
    fn step<M: MethodStep>(&mut self, method: &mut M, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        check_step(m, self.n1, self.n2, self.p, self.k, u, y)?;
        // the weights (and the rbpf's Kalman part) work on y - c
        let y_debiased = m.debias(y);
        let y = &y_debiased[..self.p];
        let obs = Observed::of(y);
        // One copy of each method's step per (n1, n2) for the small orders: with the
        // dimensions constant the per-particle loops (and the summary's) unroll, as in
        // `Filter::step`.
        macro_rules! dispatch {
            ($(($a:literal, $b:literal))*) => {
                match (self.n1, self.n2) {
                    $(($a, $b) => {
                        let weighed = method.weigh(self, m, u, y, &obs, $a, $b)?;
                        self.finish_step(method, m, &obs, &weighed, $a, $b)
                    })*
                    (n1, n2) => {
                        let weighed = method.weigh(self, m, u, y, &obs, n1, n2)?;
                        self.finish_step(method, m, &obs, &weighed, n1, n2)
                    }
                }
            };
        }
        dispatch!((1, 1) (1, 2) (2, 1) (2, 2) (2, 3) (3, 2) (3, 3))
    }

    /// The rest of a step, the same for every method: normalise the weights, report the
    /// estimate (and the mixture's innovation) from the weighted cloud, resample when
    /// the ESS is low.
    #[inline(always)]
    fn finish_step<M: MethodStep>(&mut self, method: &M, m: &Model, obs: &Observed, wd: &Weighed, n1: usize, n2: usize)
                                  -> Result<bool, Error> {
        let p = self.p;
        let mo = obs.len();
        let step = self.k + 1;
        // a cloud that overflowed (the model diverges, or the data are far beyond it)
        // is an error at its step, not NaN weights
        let d = n1 + n2;
        if !all_finite(&self.cloud.xs[..self.cloud.count * d]) {
            let bad = self.cloud.xs[..self.cloud.count * d].iter().copied().find(|v| !v.is_finite()).unwrap_or(f64::NAN);
            return Err(Error::diverged(m, method.name(), "particle states", step, &[bad]));
        }
        if mo > 0 {
            // a log-likelihood is -inf or NaN only when an innovation overflowed
            if !wd.lmax.is_finite() {
                return Err(Error::diverged(m, method.name(), "particle weights", step, &[wd.lmax]));
            }
            self.cloud.normalise(wd.lmax, step)?;
        }
        self.k += 1;
        self.est.updated = mo > 0;
        self.summarise(method, n1, n2);
        if !all_finite(&self.est.x[..d]) {
            return Err(Error::diverged(m, method.name(), "estimate", step, &self.est.x[..d]));
        }
        if !all_finite(&self.est.cov[..d * d]) {
            return Err(Error::diverged(m, method.name(), "covariance", step, &self.est.cov[..d * d]));
        }

        // innovation y - C x(k+1|k) of the mixture and S = C Cov(k+1|k) C' + R
        let est = &mut self.est;
        est.innovation = [f64::NAN; MO];
        est.s = [f64::NAN; MO * MO];
        let obs = obs.indices();
        for a in 0..mo {
            let ia = obs[a];
            // e = sum_i w_i e_i (the weights at k sum to one)
            est.innovation[ia] = wd.se[a];
            for b in 0..=a {
                let ib = obs[b];
                // S = S_o + sum_i w_i e_i e_i' - e e'
                let v = wd.s_o[a * mo + b] + wd.see[a * mo + b] - wd.se[a] * wd.se[b];
                est.s[ia * p + ib] = v;
                est.s[ib * p + ia] = v;
            }
        }

        let count = self.cloud.count;
        est.resampled = est.ess < self.ess_threshold * count as f64;
        if est.resampled {
            self.cloud.resample(n1 + n2);
        }
        Ok(est.updated)
    }

    /// The estimate from the weighted cloud: mean, covariance (with the method's own
    /// part added, [`MethodStep::add_to_cov`]), mean v, the weighted-majority zone and
    /// the ESS.
    #[inline(always)]
    fn summarise<M: MethodStep>(&mut self, method: &M, n1: usize, n2: usize) {
        let cl = &self.cloud;
        let (d, count) = (n1 + n2, cl.count);
        let xs = &cl.xs[..count * d];
        let w = &cl.w[..count];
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
            vm += wi * cl.vs[i];
            zone_w[cl.zs[i] as usize & 3] += wi;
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
        method.add_to_cov(&mut cov, n1, n2);
        mirror_upper(&mut cov[..d * d], d);
        let est = &mut self.est;
        est.x[..d].copy_from_slice(&xm[..d]);
        est.cov[..d * d].copy_from_slice(&cov[..d * d]);
        est.v = vm;
        // ties go to the lower zone code
        let mut best = 1;
        for z in 2..4 {
            if zone_w[z] > zone_w[best] {
                best = z;
            }
        }
        est.zone = best as u8;
        // ESS = 1 / sum_i w_i^2 (exactly P for equal weights)
        est.ess = if cl.uniform { count as f64 } else { 1.0 / sw2 };
    }

    /// Number of particles.
    fn particles(&self) -> usize {
        self.cloud.count
    }
    /// See [`filter::ParticleFilter::fits`].
    fn fits(&self, m: &Model) -> bool {
        let cl = &self.cloud;
        let (c, d) = (cl.count, self.n1 + self.n2);
        let per_particle = [cl.os.len(), cl.vs.len(), cl.zs.len(), cl.w.len(), cl.logw.len(), cl.os_next.len(),
                            cl.vs_next.len(), cl.zs_next.len(), cl.anc.len()];
        (self.n1, self.n2, self.p) == (m.n1(), m.n2(), m.p())
            && (1..=MAX_PARTICLES).contains(&c)
            && cl.xs.len() == c * d
            && cl.xs_next.len() == c * d
            && per_particle.iter().all(|&l| l == c)
            && cl.anc.iter().all(|&a| (a as usize) < c)
    }
    /// The reported covariance at k, n x n row-major.
    fn cov(&self) -> &[f64] {
        let n = self.n1 + self.n2;
        &self.est.cov[..n * n]
    }
}

impl FilterState for Shared {
    fn k(&self) -> usize {
        self.k
    }
    fn x(&self) -> &[f64] {
        &self.est.x[..self.n1 + self.n2]
    }
    fn cov_into(&self, out: &mut [f64]) {
        out.copy_from_slice(self.cov())
    }
    fn o(&self) -> f64 {
        let mut o = 0.0;
        for j in 0..self.n1 {
            o += self.c1[j] * self.est.x[j];
        }
        o
    }
    fn v(&self) -> f64 {
        self.est.v
    }
    fn zone(&self) -> u8 {
        self.est.zone
    }
    fn updated(&self) -> bool {
        self.est.updated
    }
    fn innovation(&self) -> &[f64] {
        &self.est.innovation[..self.p]
    }
    fn innovation_cov(&self) -> &[f64] {
        &self.est.s[..self.p * self.p]
    }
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

/// W = L^-1 for the lower Cholesky factor L of the likelihood's covariance S_o = L L'
/// (mo x mo), so that e' S_o^-1 e = |W e|^2: forward substitution on the columns of I.
#[inline(always)]
fn whitening(chol: &[f64], mo: usize) -> [f64; MO * MO] {
    let mut winv = [0.0; MO * MO];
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
    winv
}

/// x1(k+1) = A11 x1(k) + B11 u(k) + L11 z1 of one particle.
#[inline(always)]
fn predict_x1(m: &Model, l11: &[f64; MS * MS], x1: &[f64], u: f64, z: &[f64; MS], n1: usize) -> [f64; MS] {
    let (a11, b11) = (&m.a11, &m.b11);
    let mut x1n = [0.0; MS];
    for r in 0..n1 {
        let mut s = b11[r] * u;
        for c in 0..n1 {
            s += a11[r * n1 + c] * x1[c];
        }
        for c in 0..=r {
            s += l11[r * n1 + c] * z[c];
        }
        x1n[r] = s;
    }
    x1n
}

/// Weighs one particle by the `mo` observed components `obs` of y(k+1) (less its
/// offset), given its predicted x1 `x1n` and x2 block `x2n` (its predicted output is
/// [Cy1 x1n; C2 x2n], the p1 L1-side rows first) and the whitening `W` of the
/// likelihood's covariance: returns its innovation e = y_o - C_o [x1n; x2n], updates
/// its log-weight, the largest log-weight `lmax`, and the sums of w_i e and w_i e e'
/// (lower triangle) with its weight `wi` at k.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn weigh(m: &Model, y: &[f64], obs: &[usize; MO], mo: usize, winv: &[f64; MO * MO], x1n: &[f64; MS], x2n: &[f64; MS],
         n1: usize, n2: usize, logw: &mut f64, wi: f64, lmax: &mut f64, se: &mut [f64; MO], see: &mut [f64; MO * MO])
         -> [f64; MO] {
    // e = y_o(k+1) - C_o x(k+1): an L1-side row over x1, an L2-side row over x2 (only
    // its own block is summed, so that with p1 = 0 the sums are the paper's C2 x2)
    let (p1, cy1, c2) = (m.p1, &m.cy1, &m.c2);
    let mut e = [0.0; MO];
    for a in 0..mo {
        let ia = obs[a];
        let mut s = y[ia];
        if ia < p1 {
            for c in 0..n1 {
                s -= cy1[ia * n1 + c] * x1n[c];
            }
        } else {
            let row = ia - p1;
            for c in 0..n2 {
                s -= c2[row * n2 + c] * x2n[c];
            }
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
    let lw = *logw - 0.5 * qf;
    *logw = lw;
    if lw > *lmax {
        *lmax = lw;
    }
    for a in 0..mo {
        let t = wi * e[a];
        se[a] += t;
        for b in 0..=a {
            see[a * mo + b] += t * e[b];
        }
    }
    e
}

/// The backlash of one particle at k+1: o(k+1) = C1 x1(k+1) with the memory o(k), v(k).
#[inline(always)]
fn particle_backlash(bl: &Backlash, c1: &[f64], x1n: &[f64; MS], n1: usize, o: &mut f64, v: &mut f64, zone: &mut u8) {
    let mut on = 0.0;
    for c in 0..n1 {
        on += c1[c] * x1n[c];
    }
    let (vn, zn) = bl.step(on, *o, *v);
    *o = on;
    *v = vn;
    *zone = zn as u8;
}

