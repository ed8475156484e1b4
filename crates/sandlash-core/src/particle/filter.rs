//! The public particle filter: [`ParticleFilter`], which holds the shared part of the
//! module above (the cloud, its weights and resampling, the reported estimate) and
//! one method's own part ([`super::bootstrap`] or [`super::rao_blackwell`]), and
//! dispatches each step to them; its configuration ([`ParticleConfig`],
//! [`ParticleMethod`]) and the batch run [`particle_estimate_into`].
//!
//! This module sits above the method files and the shared code; neither of them
//! imports from it.

use super::bootstrap::Bootstrap;
use super::rao_blackwell::RaoBlackwell;
use super::{Setup, Shared};
use crate::error::Error;
use crate::model::Model;
use crate::step::{delegate_filter_state, run_chunk, run_rows, EstimateOut};

/// Which particle filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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
    /// Number of particles, 1 ..= [`super::MAX_PARTICLES`].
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

/// A method's own part of a running filter. The rbpf's (the Kalman filter of x2 its
/// particles share) is boxed, so that a pf neither computes nor carries it.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
enum Kind {
    Bootstrap(Bootstrap),
    RaoBlackwell(Box<RaoBlackwell>),
}

/// A running particle filter: the cloud (states, backlash memory, weights), the
/// generator, and the estimate of the last step, plus the second set of buffers that
/// resampling writes into, and for rbpf the Kalman filter of x2 shared by the
/// particles. Read its estimate through [`crate::FilterState`]: x̂(k) is the weighted mean of
/// the cloud (for rbpf: x1 and the mixture mean of x2), P(k) its weighted covariance
/// (for rbpf including the common P2 and the spread of the means, [`Self::cov`]),
/// ô(k) = C1 x̄1(k) (the weighted mean of the particles' o(k), o being linear in x1),
/// v̂(k) the weighted mean of the particles' v(k), zone(k) the zone with the largest
/// total weight (1, 2 or 3; ties to the lower code), and the innovation
/// y - C x(k|k-1) of the cloud with its covariance S = C Cov(k|k-1) C' + R (NaN where
/// not observed).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ParticleFilter {
    shared: Shared,
    kind: Kind,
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
        let setup = Setup {
            particles: cfg.particles,
            seed: cfg.seed,
            ess_threshold: cfg.ess_threshold,
            x0: cfg.x0,
            l0: cfg.l0,
            lq: cfg.lq,
        };
        let mut f = match cfg.method {
            ParticleMethod::Pf => {
                let shared = Shared::new(m, &setup, Bootstrap::drawn(m))?;
                ParticleFilter { shared, kind: Kind::Bootstrap(Bootstrap) }
            }
            ParticleMethod::Rbpf => {
                let shared = Shared::new(m, &setup, RaoBlackwell::drawn(m))?;
                let rb = Box::new(RaoBlackwell::new(&shared, cfg.l0));
                ParticleFilter { shared, kind: Kind::RaoBlackwell(rb) }
            }
        };
        // the estimate at k = 0
        let (n1, n2) = (m.n1(), m.n2());
        match &f.kind {
            Kind::Bootstrap(pf) => f.shared.summarise(pf, n1, n2),
            Kind::RaoBlackwell(rb) => f.shared.summarise(&**rb, n1, n2),
        }
        Ok(f)
    }

    /// One step k -> k+1 with u(k) and y(k+1) (p entries; a NaN entry is a missing
    /// component, and with none observed the weights stay as they are). Returns
    /// whether y(k+1) was used.
    ///
    /// Input errors leave the filter unchanged. A cloud, weight or estimate that
    /// becomes non-finite (states or innovations that overflow) is [`Error::Diverged`]
    /// and leaves the cloud unusable.
    pub fn step(&mut self, m: &Model, u: f64, y: &[f64]) -> Result<bool, Error> {
        match &mut self.kind {
            Kind::Bootstrap(pf) => self.shared.step(pf, m, u, y),
            Kind::RaoBlackwell(rb) => self.shared.step(&mut **rb, m, u, y),
        }
    }

    /// Runs the filter over a chunk of N = `u.len()` steps: row i of `out` (and of
    /// `ess`, N) is the estimate after the step with u[i] and y[i] (`y` is N x p). Chunk
    /// after chunk, the rows are, bit for bit, rows 1.. of [`particle_estimate_into`]
    /// over the whole record with the same configuration (the generator's stream goes
    /// on across chunks). On a step error the filter holds the state after the rows
    /// before it (an input error), or is unusable (a numerical failure, see
    /// [`Self::step`]).
    pub fn run_into(&mut self, m: &Model, u: &[f64], y: &[f64], mut out: EstimateOut<'_>, ess: &mut [f64]) -> Result<(), Error> {
        let (n, p, big_n) = (m.n(), m.p(), u.len());
        out.check(y.len(), big_n, n, p)?;
        if ess.len() != big_n {
            return Err(Error::Dimension { field: "ess", expected: big_n, got: ess.len() });
        }
        run_chunk(self, u, y, p, &mut out, |f, u, y| f.step(m, u, y), |i, f| ess[i] = f.ess())
    }

    /// Whether the filter's dimensions are those of the model `m` and its particle
    /// buffers have the lengths its number of particles implies (a check for a state
    /// that was stored and read back).
    pub fn fits(&self, m: &Model) -> bool {
        self.shared.fits(m)
    }

    /// The method.
    pub fn method(&self) -> ParticleMethod {
        match self.kind {
            Kind::Bootstrap(_) => ParticleMethod::Pf,
            Kind::RaoBlackwell(_) => ParticleMethod::Rbpf,
        }
    }
    /// Number of particles.
    pub fn particles(&self) -> usize {
        self.shared.particles()
    }
    /// The weighted covariance of the cloud at k, n x n row-major (for rbpf including
    /// the common P2 and the mixture spread), borrowed (what [`crate::FilterState::cov_into`]
    /// copies).
    pub fn cov(&self) -> &[f64] {
        self.shared.cov()
    }
    /// The effective sample size 1 / sum w_i^2 at k, before any resampling.
    pub fn ess(&self) -> f64 {
        self.shared.est.ess
    }
    /// Whether the last step resampled.
    pub fn resampled(&self) -> bool {
        self.shared.est.resampled
    }
    /// The ancestors of the last resampling: particle i is a copy of the particle
    /// that had index `ancestors()[i]` before it (meaningful when [`Self::resampled`]).
    pub fn ancestors(&self) -> &[u32] {
        &self.shared.cloud.anc
    }
    /// The particles' states, particle after particle, n1 + n2 numbers each
    /// ([x1; x2] for pf, [x1; m2] for rbpf); after resampling when that happened.
    pub fn particle_states(&self) -> &[f64] {
        &self.shared.cloud.xs
    }
    /// The particles' normalised weights, in the order of [`Self::particle_states`].
    pub fn weights(&self) -> &[f64] {
        &self.shared.cloud.w
    }
    /// For rbpf the covariance P2 of x2 given a particle (the same for all), n2 x n2;
    /// empty for pf.
    pub fn conditional_cov(&self) -> &[f64] {
        match &self.kind {
            Kind::RaoBlackwell(rb) => rb.cov(self.shared.n2),
            Kind::Bootstrap(_) => &[],
        }
    }
}

delegate_filter_state!(ParticleFilter, |s| s.shared);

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
    run_rows(&mut f, u, y, p, &mut out, |f, u, y| f.step(m, u, y), |k, f| ess[k] = f.ess())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particle::MS;
    use crate::step::FilterState;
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
    fn the_pf_carries_no_kalman_part() {
        // the method's part of a pf is empty, and an rbpf's is one pointer to its own
        assert_eq!(core::mem::size_of::<Bootstrap>(), 0);
        assert!(core::mem::size_of::<Kind>() <= 2 * core::mem::size_of::<usize>());
        let m = paper_sim();
        let q = diag(4, 0.005f64.sqrt());
        let l0 = diag(4, 1.0);
        let cfg = ParticleConfig { method: ParticleMethod::Pf, particles: 20, seed: 2, ess_threshold: 0.5, x0: &[0.0; 4], l0: &l0[..16], lq: &q[..16] };
        let f = ParticleFilter::new(&m, &cfg).unwrap();
        assert_eq!(f.method(), ParticleMethod::Pf);
        assert!(f.conditional_cov().is_empty());
        let f = ParticleFilter::new(&m, &ParticleConfig { method: ParticleMethod::Rbpf, ..cfg }).unwrap();
        assert_eq!(f.method(), ParticleMethod::Rbpf);
        assert_eq!(f.conditional_cov().len(), 4);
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
            p1: 0,
            a11: &[0.5],
            b11: &[1.0],
            c1: &[1.0],
            backlash: Backlash { m1: 1.0, m2: 1.0, d1: 0.1, d2: 0.1, v0: 0.0 },
            a22: &[0.8],
            b22: &[1.0],
            cy1: &[],
            c2: &[2.0],
            offset: &[0.0],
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

    #[cfg(feature = "serde")]
    #[test]
    fn a_cloud_read_back_from_its_encoding_continues_bit_for_bit() {
        let m = paper_sim();
        let q = diag(4, 0.005f64.sqrt());
        let l0 = diag(4, 1.0);
        for method in [ParticleMethod::Pf, ParticleMethod::Rbpf] {
            let cfg = ParticleConfig { method, particles: 80, seed: 4, ess_threshold: 0.5, x0: &[0.5; 4], l0: &l0[..16], lq: &q[..16] };
            let mut f = ParticleFilter::new(&m, &cfg).unwrap();
            for k in 0..30 {
                f.step(&m, (0.1 * k as f64).sin(), &[0.1]).unwrap();
            }
            let bytes = postcard::to_allocvec(&f).unwrap();
            let mut g: ParticleFilter = postcard::from_bytes(&bytes).unwrap();
            assert!(g.fits(&m) && g.method() == method);
            for k in 30..70 {
                let u = (0.1 * k as f64).sin();
                f.step(&m, u, &[0.1]).unwrap();
                g.step(&m, u, &[0.1]).unwrap();
                assert!(f.x().iter().zip(g.x()).all(|(a, b)| a.to_bits() == b.to_bits()), "{method:?} at {k}");
                assert_eq!(f.resampled(), g.resampled());
            }
            assert_eq!(f.particle_states(), g.particle_states());
            // a cloud whose buffers disagree with its size does not fit
            let mut bad = g.clone();
            bad.shared.cloud.w.pop();
            assert!(!bad.fits(&m));
        }
    }
}
