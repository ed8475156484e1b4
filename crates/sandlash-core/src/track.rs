//! Online tracking of a slowly varying backlash: the unscented filter of
//! [`crate::unscented`] with the backlash parameters d1, d2 (and optionally m2) as
//! further states that follow a random walk.
//!
//! State: z(k) = [x(k); v(k-1); o(k-1); theta(k)], theta the tracked parameters, with
//!
//! ```text
//! theta(k+1) = theta(k) + w_theta(k),   w_theta ~ N(0, diag(q_theta)),
//! ```
//!
//! independent of the process noise w and the measurement noise r of notes §4. Every
//! sigma point runs the backlash of notes §2 with its own parameters (clipped to the
//! valid range, d >= 0 and m2 >= [`crate::M2_FLOOR`] m1, when the backlash is applied; the state
//! itself is not clipped), so the zone uncertainty carries the parameter uncertainty.
//! Time k uses theta(k): the step k -> k+1 runs the backlash at k with theta(k), as
//! the simulation of notes §4 with per-step parameters does.
//!
//! A parameter whose prior variance and random-walk variance are both zero is a known
//! constant and not a state: with none tracked, the tracker is the ukf
//! ([`crate::unscented::UnscentedFilter`]) run with the backlash (m1, theta0, v0).

use crate::real::Real;
use crate::backlash::Backlash;
use crate::error::Error;
use crate::linalg::relative_asymmetry;
use crate::real::ASYMMETRY_TOL;
use crate::model::Model;
use crate::step::{delegate_filter_state, run_chunk, run_rows, EstimateOut};
use crate::unscented::{Augmented, Param};
use crate::MAX_PARAMS;

/// The parameters a tracker can follow, in the order of every array of this module.
pub const PARAMS: [Param; MAX_PARAMS] = [Param::D1, Param::D2, Param::M2];

/// How to start a [`Tracker`]. Arrays over the parameters are in the order of
/// [`PARAMS`]: (d1, d2, m2).
#[derive(Debug, Clone, Copy)]
pub struct TrackConfig<'a> {
    /// Prior mean x̂(0), n entries.
    pub x0: &'a [Real],
    /// Prior covariance P(0), n x n.
    pub p0: &'a [Real],
    /// Prior mean of (d1, d2, m2): d1, d2 >= 0, m2 > 0.
    pub theta0: [Real; MAX_PARAMS],
    /// Prior covariance of (d1, d2, m2), 3 x 3 row-major, symmetric with a
    /// non-negative diagonal (positive semidefiniteness is the caller's to check).
    pub theta_cov0: [Real; MAX_PARAMS * MAX_PARAMS],
    /// Random-walk variance per step of (d1, d2, m2), each >= 0.
    pub q_theta: [Real; MAX_PARAMS],
    /// Whether m2 may be a state; when false its entries of `theta_cov0` and `q_theta`
    /// must be zero and m2 stays at `theta0[2]`.
    pub track_m2: bool,
}

/// A running tracker: the augmented unscented filter and the parameters held fixed.
/// Read its state through [`crate::FilterState`] (zone(k) there is the zone of the
/// backlash with the mean parameters, at the mean).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Tracker {
    inner: Augmented,
    /// The backlash with the fixed parameters (m1, v0 from the model, d1, d2, m2 from
    /// `theta0`); the sigma points replace the tracked ones with their own.
    base: Backlash,
    /// For each of (d1, d2, m2): its index among the parameter states, or None if fixed.
    slot: [Option<usize>; MAX_PARAMS],
    theta0: [Real; MAX_PARAMS],
}

fn check_config(cfg: &TrackConfig<'_>) -> Result<[bool; MAX_PARAMS], Error> {
    let m = MAX_PARAMS;
    if let Some(index) = cfg.theta0.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "theta0", index });
    }
    if cfg.theta0[0] < 0.0 || cfg.theta0[1] < 0.0 || cfg.theta0[2] <= 0.0 {
        return Err(Error::Invalid { field: "theta0", reason: "must hold d1 >= 0, d2 >= 0 and m2 > 0" });
    }
    if let Some(index) = cfg.theta_cov0.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "theta_cov0", index });
    }
    if relative_asymmetry(&cfg.theta_cov0, m) > ASYMMETRY_TOL {
        return Err(Error::Invalid { field: "theta_cov0", reason: "must be symmetric" });
    }
    if (0..m).any(|i| cfg.theta_cov0[i * m + i] < 0.0) {
        return Err(Error::Invalid { field: "theta_cov0", reason: "must have a non-negative diagonal" });
    }
    if let Some(index) = cfg.q_theta.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "q_theta", index });
    }
    if cfg.q_theta.iter().any(|&v| v < 0.0) {
        return Err(Error::Invalid { field: "q_theta", reason: "must be >= 0 (variances per step)" });
    }
    if !cfg.track_m2 {
        if cfg.q_theta[2] != 0.0 {
            return Err(Error::Invalid { field: "q_theta", reason: "must be zero for m2 when m2 is not tracked" });
        }
        if (0..m).any(|i| cfg.theta_cov0[2 * m + i] != 0.0) {
            return Err(Error::Invalid { field: "theta_cov0", reason: "must be zero in the m2 row and column when m2 is not tracked" });
        }
    }
    // a parameter is a state when it has prior variance or drifts
    let mut free = [false; MAX_PARAMS];
    for i in 0..m {
        free[i] = cfg.theta_cov0[i * m + i] > 0.0 || cfg.q_theta[i] > 0.0;
    }
    for i in 0..m {
        for j in 0..m {
            let c = cfg.theta_cov0[i * m + j];
            if i != j && c != 0.0 && !(free[i] && free[j]) {
                return Err(Error::Invalid {
                    field: "theta_cov0",
                    reason: "must be zero in the row and column of a parameter with zero variance",
                });
            }
            // |c_ij| <= sqrt(c_ii c_jj): necessary for positive semidefiniteness
            if c * c > cfg.theta_cov0[i * m + i] * cfg.theta_cov0[j * m + j] * (1.0 + ASYMMETRY_TOL) {
                return Err(Error::Invalid { field: "theta_cov0", reason: "must be positive semidefinite" });
            }
        }
    }
    Ok(free)
}

impl Tracker {
    /// Starts at k = 0 from the prior of `cfg` (x and its memory as for the ukf: v(-1) =
    /// v0 known exactly, o(-1) = o(0); theta uncorrelated with x).
    pub fn new(m: &Model, cfg: &TrackConfig<'_>) -> Result<Tracker, Error> {
        let free = check_config(cfg)?;
        let mm = MAX_PARAMS;
        let mut params = [Param::D1; MAX_PARAMS];
        let mut slot = [None; MAX_PARAMS];
        let mut theta0 = [0.0; MAX_PARAMS];
        let mut q = [0.0; MAX_PARAMS];
        let mut index = [0usize; MAX_PARAMS];
        let mut np = 0;
        for i in 0..mm {
            if free[i] {
                params[np] = PARAMS[i];
                theta0[np] = cfg.theta0[i];
                q[np] = cfg.q_theta[i];
                index[np] = i;
                slot[i] = Some(np);
                np += 1;
            }
        }
        let mut cov = [0.0; MAX_PARAMS * MAX_PARAMS];
        for a in 0..np {
            for b in 0..np {
                cov[a * np + b] = cfg.theta_cov0[index[a] * mm + index[b]];
            }
        }
        let mut inner = Augmented::new(m, cfg.x0, cfg.p0, &params[..np], &theta0[..np], &cov[..np * np], &q[..np], "track")?;
        let mb = m.backlash();
        let base = Backlash { m1: mb.m1, d1: cfg.theta0[0], d2: cfg.theta0[1], m2: cfg.theta0[2], v0: mb.v0 };
        inner.prepare(m, &base, m.n(), np);
        Ok(Tracker { inner, base, slot, theta0: cfg.theta0 })
    }

    /// One step k -> k+1 with u(k) and y(k+1) (NaN entries missing); returns whether the
    /// measurement update was applied. On error the tracker is left unchanged.
    pub fn step(&mut self, m: &Model, u: Real, y: &[Real]) -> Result<bool, Error> {
        let (n, np) = (self.inner.n(), self.inner.np());
        self.inner.step_n(m, &self.base, u, y, n, np)
    }

    /// Runs the tracker over a chunk of N = `u.len()` steps: row i of `out` is the state
    /// (and the parameters) after the step with u[i] and y[i] (`y` is N x p). Chunk after
    /// chunk, the rows are, bit for bit, rows 1.. of [`track_into`] over the whole
    /// record. On a step error the tracker holds the state after the rows before it.
    pub fn run_into(&mut self, m: &Model, u: &[Real], y: &[Real], out: TrackOut<'_>) -> Result<(), Error> {
        let TrackOut { mut est, theta, theta_cov } = out;
        check_track_out(&est, theta, theta_cov, y.len(), u.len(), m.n(), m.p())?;
        let mm = MAX_PARAMS;
        run_chunk(self, u, y, m.p(), &mut est, |f, u, y| f.step(m, u, y), |i, f| {
            theta[i * mm..(i + 1) * mm].copy_from_slice(&f.theta());
            theta_cov[i * mm * mm..(i + 1) * mm * mm].copy_from_slice(&f.theta_cov());
        })
    }

    /// Whether the tracker's dimensions are those of the model `m` and its parameter
    /// slots are consistent (a check for a state that was stored and read back).
    pub fn fits(&self, m: &Model) -> bool {
        let (n, p, np) = self.inner.dims();
        let mut seen = [false; MAX_PARAMS];
        let mut count = 0;
        for s in self.slot.iter().flatten() {
            if *s >= np || seen[*s] {
                return false;
            }
            seen[*s] = true;
            count += 1;
        }
        n == m.n() && p == m.p() && np <= MAX_PARAMS && count == np
    }

    /// Which of (d1, d2, m2) are states (the others are held at their prior mean).
    pub fn tracked(&self) -> [bool; MAX_PARAMS] {
        [self.slot[0].is_some(), self.slot[1].is_some(), self.slot[2].is_some()]
    }
    /// The random-walk variance per step of (d1, d2, m2) (zero for a fixed one).
    pub fn q_theta(&self) -> [Real; MAX_PARAMS] {
        let mut out = [0.0; MAX_PARAMS];
        for i in 0..MAX_PARAMS {
            if let Some(a) = self.slot[i] {
                out[i] = self.inner.q_theta(a);
            }
        }
        out
    }
    /// The posterior mean of (d1, d2, m2) at k (the prior mean for a fixed one). Not
    /// clipped: a mean below the valid range is reported as it is.
    pub fn theta(&self) -> [Real; MAX_PARAMS] {
        let mut out = self.theta0;
        for i in 0..MAX_PARAMS {
            if let Some(a) = self.slot[i] {
                out[i] = self.inner.theta(a);
            }
        }
        out
    }
    /// The posterior covariance of (d1, d2, m2) at k, 3 x 3 row-major (zero in the rows
    /// and columns of the fixed ones).
    pub fn theta_cov(&self) -> [Real; MAX_PARAMS * MAX_PARAMS] {
        let mut out = [0.0; MAX_PARAMS * MAX_PARAMS];
        for i in 0..MAX_PARAMS {
            for j in 0..MAX_PARAMS {
                if let (Some(a), Some(b)) = (self.slot[i], self.slot[j]) {
                    out[i * MAX_PARAMS + j] = self.inner.theta_cov(a, b);
                }
            }
        }
        out
    }
}

delegate_filter_state!(Tracker, |s| s.inner);

/// Caller-owned output buffers of [`track_into`], N rows each.
pub struct TrackOut<'a> {
    /// The state estimate, as for [`crate::estimate_into`].
    pub est: EstimateOut<'a>,
    /// The mean of (d1, d2, m2) at k, N x 3.
    pub theta: &'a mut [Real],
    /// Its covariance at k, N x 3 x 3.
    pub theta_cov: &'a mut [Real],
}

/// Checks the buffers of a [`TrackOut`] (and `y`, `y_len` entries) against N steps.
fn check_track_out(est: &EstimateOut<'_>, theta: &[Real], theta_cov: &[Real], y_len: usize, big_n: usize, n: usize,
                   p: usize) -> Result<(), Error> {
    est.check(y_len, big_n, n, p)?;
    let mm = MAX_PARAMS;
    if theta.len() != big_n * mm {
        return Err(Error::Dimension { field: "out.theta", expected: big_n * mm, got: theta.len() });
    }
    if theta_cov.len() != big_n * mm * mm {
        return Err(Error::Dimension { field: "out.theta_cov", expected: big_n * mm * mm, got: theta_cov.len() });
    }
    Ok(())
}

/// Runs a [`Tracker`] over N = `u.len()` steps: row 0 is the prior, row k+1 follows from
/// u(k) and y(k+1) (`y` is N x p, row 0 unused). Equal, step for step, to driving a
/// [`Tracker`] by hand.
pub fn track_into(m: &Model, cfg: &TrackConfig<'_>, u: &[Real], y: &[Real], out: TrackOut<'_>) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p(), u.len());
    let TrackOut { mut est, theta, theta_cov } = out;
    check_track_out(&est, theta, theta_cov, y.len(), big_n, n, p)?;
    let mm = MAX_PARAMS;
    let mut f = Tracker::new(m, cfg)?;
    run_rows(&mut f, u, y, p, &mut est, |f, u, y| f.step(m, u, y), |k, f| {
        theta[k * mm..(k + 1) * mm].copy_from_slice(&f.theta());
        theta_cov[k * mm * mm..(k + 1) * mm * mm].copy_from_slice(&f.theta_cov());
    })
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;
    use crate::model::ModelSpec;
    use crate::FilterState;
    use crate::rng::Rng;
    use crate::unscented::UnscentedFilter;

    /// paper-xaxis (notes §8) with Q = q I and R = r.
    fn xaxis(q: f64, r: f64, d1: f64) -> Model {
        let mut qm = [0.0; 16];
        for i in 0..4 {
            qm[i * 4 + i] = q;
        }
        Model::new(&ModelSpec {
            n1: 2,
            n2: 2,
            p: 1,
            p1: 0,
            a11: &[0.0, 1.0, 0.4084, 0.0943],
            b11: &[0.1589, 0.2581],
            c1: &[1.0, 0.0],
            backlash: Backlash { m1: 1.0, m2: 0.9895, d1, d2: 0.1486, v0: 0.0 },
            a22: &[0.0, 1.0, 0.4981, 0.4771],
            b22: &[1.0, 0.63],
            cy1: &[],
            c2: &[1.0, 0.0],
            offset: &[0.0],
            q: &qm,
            r: &[r],
        })
        .unwrap()
    }

    /// The paper-xaxis input of the scenarios module: a 0.5 V square of period 400
    /// samples plus a sine of period 40, offset to span -1.0931 .. 1.053 (its shape is
    /// all that matters here).
    fn input(k: usize) -> f64 {
        let square = if (k % 400) < 200 { 0.5 } else { -0.5 };
        let sine = 0.573_05 * libm::sin(2.0 * core::f64::consts::PI * k as f64 / 40.0);
        square + sine - 0.02005
    }

    /// One step of the noisy system of notes §4 with the backlash `b`: returns y(k) and
    /// advances x, (o_prev, v_prev).
    #[allow(clippy::too_many_arguments)]
    fn system_step(m: &Model, b: &Backlash, x: &mut [f64; 4], mem: &mut (f64, f64), u: f64, rng: &mut Rng, q: f64, r: f64) -> f64 {
        let o = x[0];
        let o_prev = if mem.0.is_nan() { o } else { mem.0 };
        let (v, _) = b.step(o, o_prev, mem.1);
        let y = x[2] + libm::sqrt(r) * rng.normal();
        let a11 = &m.a11;
        let a22 = &m.a22;
        let x1 = [a11[0] * x[0] + a11[1] * x[1] + m.b11[0] * u, a11[2] * x[0] + a11[3] * x[1] + m.b11[1] * u];
        let x2 = [a22[0] * x[2] + a22[1] * x[3] + m.b22[0] * v, a22[2] * x[2] + a22[3] * x[3] + m.b22[1] * v];
        let sq = libm::sqrt(q);
        *x = [x1[0] + sq * rng.normal(), x1[1] + sq * rng.normal(), x2[0] + sq * rng.normal(), x2[1] + sq * rng.normal()];
        *mem = (o, v);
        y
    }

    fn config<'a>(x0: &'a [f64], p0: &'a [f64], theta0: [f64; 3], var: [f64; 3], q: [f64; 3], track_m2: bool) -> TrackConfig<'a> {
        let mut cov = [0.0; 9];
        for i in 0..3 {
            cov[i * 3 + i] = var[i];
        }
        TrackConfig { x0, p0, theta0, theta_cov0: cov, q_theta: q, track_m2 }
    }

    const P0: [f64; 16] = [0.5, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.5];

    #[test]
    fn with_no_parameter_uncertainty_it_is_the_ukf() {
        // theta known exactly and not drifting: no parameter is a state, and the tracker
        // must reproduce the ukf with that backlash bit for bit (missing samples too)
        let m = xaxis(1e-4, 1e-3, 0.1119);
        let b = *m.backlash();
        let x0 = [0.0; 4];
        let cfg = config(&x0, &P0, [b.d1, b.d2, b.m2], [0.0; 3], [0.0; 3], true);
        let mut t = Tracker::new(&m, &cfg).unwrap();
        let mut f = UnscentedFilter::new(&m, &x0, &P0).unwrap();
        assert_eq!(t.tracked(), [false; 3]);
        let mut rng = Rng::new(3);
        let (mut x, mut mem) = ([0.0; 4], (f64::NAN, 0.0));
        let mut ct = [0.0; 16];
        let mut cf = [0.0; 16];
        let mut u_prev = 0.0;
        for k in 0..3000 {
            let u = input(k);
            let y = system_step(&m, &b, &mut x, &mut mem, u, &mut rng, 1e-4, 1e-3);
            let y = if k % 97 == 5 { f64::NAN } else { y };
            if k == 0 {
                u_prev = u;
                continue;
            }
            // the step k-1 -> k with u(k-1) and y(k)
            assert_eq!(t.step(&m, u_prev, &[y]).unwrap(), f.step(&m, u_prev, &[y]).unwrap());
            u_prev = u;
            assert_eq!(t.x(), f.x(), "step {k}");
            t.cov_into(&mut ct);
            f.cov_into(&mut cf);
            assert_eq!(ct, cf, "step {k}");
            assert_eq!((t.zone(), t.v().to_bits(), t.o().to_bits()), (f.zone(), f.v().to_bits(), f.o().to_bits()));
            assert_eq!(t.innovation()[0].to_bits(), f.innovation()[0].to_bits());
            assert_eq!(t.innovation_cov()[0].to_bits(), f.innovation_cov()[0].to_bits());
        }
        assert_eq!(t.theta(), [b.d1, b.d2, b.m2]);
        assert_eq!(t.theta_cov(), [0.0; 9]);
    }

    #[test]
    fn parameter_states_stay_finite_over_a_long_run() {
        // 10^5 steps with d1 growing, all three parameters tracked, every tenth sample
        // missing: means and covariances stay finite, variances positive and small
        let m = xaxis(1e-4, 1e-3, 0.1119);
        let mut b = *m.backlash();
        let x0 = [0.0; 4];
        let cfg = config(&x0, &P0, [0.1119, 0.1486, 0.9895], [1e-4, 1e-4, 1e-4], [1e-8, 1e-8, 1e-8], true);
        let mut t = Tracker::new(&m, &cfg).unwrap();
        assert_eq!(t.tracked(), [true; 3]);
        let mut rng = Rng::new(11);
        let (mut x, mut mem) = ([0.0; 4], (f64::NAN, 0.0));
        let steps = 100_000;
        let mut u_prev = 0.0;
        for k in 0..steps {
            b.d1 = 0.11 + 0.09 * k as f64 / steps as f64;
            let u = input(k);
            // y(k), and the system moves on to x(k+1) with u(k)
            let y = system_step(&m, &b, &mut x, &mut mem, u, &mut rng, 1e-4, 1e-3);
            let y = if k % 10 == 0 { f64::NAN } else { y };
            if k > 0 {
                // the step k-1 -> k with u(k-1) and y(k)
                t.step(&m, u_prev, &[y]).unwrap();
            }
            u_prev = u;
            let th = t.theta();
            let c = t.theta_cov();
            assert!(th.iter().chain(c.iter()).chain(t.x().iter()).all(|v| v.is_finite()), "step {k}");
            for i in 0..3 {
                assert!(c[i * 3 + i] > 0.0 && c[i * 3 + i] < 1e-2, "step {k}: variance {i} = {}", c[i * 3 + i]);
            }
        }
        // and it followed the growth (d1 = 0.2 - 9e-7 at the end)
        let th = t.theta();
        assert!((th[0] - 0.2).abs() < 0.01, "d1 = {}", th[0]);
        assert!((th[1] - 0.1486).abs() < 0.01, "d2 = {}", th[1]);
        assert!((th[2] - 0.9895).abs() < 0.02, "m2 = {}", th[2]);
    }

    #[test]
    fn a_wrong_start_converges_and_streaming_equals_batch() {
        // start d1 at 0.2 (true 0.11), d2 at 0.05 (true 0.1486), only d1 and d2 tracked
        let m = xaxis(1e-5, 1e-4, 0.11);
        let b = *m.backlash();
        let x0 = [0.0; 4];
        let cfg = config(&x0, &P0, [0.2, 0.05, b.m2], [1e-3, 1e-3, 0.0], [1e-10, 1e-10, 0.0], false);
        let steps = 4000;
        let mut rng = Rng::new(5);
        let (mut x, mut mem) = ([0.0; 4], (f64::NAN, 0.0));
        let mut u = [0.0; 4000];
        let mut y = [0.0; 4000];
        for k in 0..steps {
            u[k] = input(k);
            y[k] = system_step(&m, &b, &mut x, &mut mem, u[k], &mut rng, 1e-5, 1e-4);
        }
        let mut t = Tracker::new(&m, &cfg).unwrap();
        assert_eq!(t.tracked(), [true, true, false]);
        for k in 1..steps {
            t.step(&m, u[k - 1], &y[k..k + 1]).unwrap();
        }
        let th = t.theta();
        assert!((th[0] - 0.11).abs() < 0.005 && (th[1] - 0.1486).abs() < 0.005, "theta = {th:?}");
        assert_eq!(th[2], b.m2);

        // the batch driver gives the same numbers (the last row checked here; every row
        // is written by the same loop)
        let (n, big_n) = (4, 200);
        let mut xs = [0.0; 200 * 4];
        let mut ps = [0.0; 200 * 16];
        let mut zone = [0u8; 200];
        let mut v = [0.0; 200];
        let mut upd = [0u8; 200];
        let mut inn = [0.0; 200];
        let mut s = [0.0; 200];
        let mut theta = [0.0; 200 * 3];
        let mut tc = [0.0; 200 * 9];
        let est = EstimateOut { x: &mut xs, p: &mut ps, zone: &mut zone, v: &mut v, updated: &mut upd, innovation: &mut inn, innovation_cov: &mut s };
        track_into(&m, &cfg, &u[..big_n], &y[..big_n], TrackOut { est, theta: &mut theta, theta_cov: &mut tc }).unwrap();
        let mut t = Tracker::new(&m, &cfg).unwrap();
        for k in 1..big_n {
            t.step(&m, u[k - 1], &y[k..k + 1]).unwrap();
            assert_eq!(&xs[k * n..(k + 1) * n], t.x());
            assert_eq!(&theta[k * 3..k * 3 + 3], &t.theta());
            assert_eq!(&tc[k * 9..k * 9 + 9], &t.theta_cov());
        }
    }

    #[test]
    fn rejects_bad_configurations() {
        let m = xaxis(1e-4, 1e-3, 0.1119);
        let x0 = [0.0; 4];
        let good = config(&x0, &P0, [0.1, 0.1, 1.0], [1e-4, 1e-4, 0.0], [1e-9, 1e-9, 0.0], false);
        assert!(Tracker::new(&m, &good).is_ok());
        let err = |cfg: TrackConfig<'_>| Tracker::new(&m, &cfg).unwrap_err();
        assert!(matches!(err(TrackConfig { theta0: [-0.1, 0.1, 1.0], ..good }), Error::Invalid { field: "theta0", .. }));
        assert!(matches!(err(TrackConfig { theta0: [0.1, 0.1, 0.0], ..good }), Error::Invalid { field: "theta0", .. }));
        assert_eq!(err(TrackConfig { theta0: [0.1, f64::NAN, 1.0], ..good }), Error::NonFinite { field: "theta0", index: 1 });
        assert!(matches!(err(TrackConfig { q_theta: [-1e-9, 0.0, 0.0], ..good }), Error::Invalid { field: "q_theta", .. }));
        assert!(matches!(err(TrackConfig { q_theta: [0.0, 0.0, 1e-9], ..good }), Error::Invalid { field: "q_theta", .. }));
        let mut cov = good.theta_cov0;
        cov[8] = 1e-4;
        assert!(matches!(err(TrackConfig { theta_cov0: cov, ..good }), Error::Invalid { field: "theta_cov0", .. }));
        let mut cov = good.theta_cov0;
        cov[1] = 1e-5;
        assert!(matches!(err(TrackConfig { theta_cov0: cov, ..good }), Error::Invalid { field: "theta_cov0", reason: "must be symmetric" }));
        cov[3] = 1e-5;
        assert!(Tracker::new(&m, &TrackConfig { theta_cov0: cov, ..good }).is_ok());
        cov[1] = 2e-4;
        cov[3] = 2e-4;
        assert!(matches!(err(TrackConfig { theta_cov0: cov, ..good }), Error::Invalid { reason: "must be positive semidefinite", .. }));
        assert!(matches!(err(TrackConfig { x0: &x0[..3], ..good }), Error::Dimension { field: "x0", .. }));
        // a failing step leaves the tracker as it was
        let mut t = Tracker::new(&m, &good).unwrap();
        let before = t.theta();
        assert!(matches!(t.step(&m, f64::NAN, &[0.0]), Err(Error::NonFinite { field: "u", .. })));
        assert_eq!(t.theta(), before);
        assert_eq!(t.k(), 0);
    }
}
