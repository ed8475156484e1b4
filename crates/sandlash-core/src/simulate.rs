//! Simulation of the noisy and the clean sandwich system, notes §4: with the model's
//! backlash ([`simulate_into`]), or with half-widths d1(k), d2(k) that change from step
//! to step, as a wearing gear's do ([`simulate_wear_into`]). Both run the one recursion
//! below; with constant half-widths the second is the first, bit for bit.

use crate::backlash::Backlash;
use crate::error::{all_finite, Error};
use crate::linalg::mat_vec;
use crate::model::Model;
use crate::{MAX_OUTPUTS, MAX_STATES};

/// Caller-owned output buffers of [`simulate_into`], N rows each.
pub struct SimulateOut<'a> {
    /// x(k), N x n.
    pub x: &'a mut [f64],
    /// y(k), N x p.
    pub y: &'a mut [f64],
    /// The clean state (w = r = 0), N x n.
    pub x_clean: &'a mut [f64],
    /// The clean output, N x p.
    pub y_clean: &'a mut [f64],
    /// o(k) = C1 x1(k) of the noisy system, N.
    pub o: &'a mut [f64],
    /// v(k) of the noisy system, N.
    pub v: &'a mut [f64],
    /// The zone of the noisy system (1, 2, 3), N.
    pub zone: &'a mut [u8],
}

fn check(field: &'static str, got: usize, expected: usize) -> Result<(), Error> {
    if got == expected {
        Ok(())
    } else {
        Err(Error::Dimension { field, expected, got })
    }
}

fn check_finite(field: &'static str, a: &[f64]) -> Result<(), Error> {
    match a.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(Error::NonFinite { field, index }),
        None => Ok(()),
    }
}

/// One step of the system with the backlash `bl`: from x(k) and memory (o(k-1),
/// v(k-1)), the output y(k) (without measurement noise), o(k), v(k), zone(k), and
/// x(k+1) without process noise.
#[inline]
#[allow(clippy::too_many_arguments)]
fn system_step(m: &Model, bl: &Backlash, x: &[f64], u: f64, o_prev: f64, v_prev: f64, y: &mut [f64],
               x_next: &mut [f64]) -> (f64, f64, u8) {
    let (n1, n2, p) = (m.n1, m.n2, m.p);
    let (x1, x2) = x.split_at(n1);
    // o(k) = C1 x1(k), eq. (1)
    let mut o = 0.0;
    for j in 0..n1 {
        o += m.c1[j] * x1[j];
    }
    let o_prev = if o_prev.is_nan() { o } else { o_prev };
    let (v, zone) = bl.step(o, o_prev, v_prev);
    // y(k) = [Cy1 x1(k); C2 x2(k)] + c, the L1-side rows first (eq. (2) is the
    // paper's p1 = 0, c = 0: y = C2 x2; a zero offset is not added, so that no bit
    // changes, not even a -0.0)
    let p1 = m.p1;
    let (y1, y2) = y.split_at_mut(p1);
    mat_vec(&m.cy1[..p1 * n1], p1, n1, x1, y1);
    mat_vec(&m.c2[..(p - p1) * n2], p - p1, n2, x2, y2);
    for (yi, &c) in y.iter_mut().zip(&m.offset[..p]) {
        if c != 0.0 {
            *yi += c;
        }
    }
    // x1(k+1) = A11 x1(k) + B11 u(k);  x2(k+1) = A22 x2(k) + B22 v(k)
    let (x1n, x2n) = x_next.split_at_mut(n1);
    mat_vec(&m.a11[..n1 * n1], n1, n1, x1, x1n);
    for i in 0..n1 {
        x1n[i] += m.b11[i] * u;
    }
    mat_vec(&m.a22[..n2 * n2], n2, n2, x2, x2n);
    for i in 0..n2 {
        x2n[i] += m.b22[i] * v;
    }
    (o, v, zone as u8)
}

/// The output of the clean system only (w = r = 0): y(k) for k < N = `u.len()` from
/// x(0) = `x0`, into `y` (N x p). The same recursion as the clean half of
/// [`simulate_into`], without storing the states; the identification's simulation-error
/// fits call it thousands of times. A state or output that becomes non-finite is
/// [`Error::Diverged`] at its step.
pub fn clean_output_into(m: &Model, u: &[f64], x0: &[f64], y: &mut [f64]) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p, u.len());
    check("x0", x0.len(), n)?;
    check("y", y.len(), big_n * p)?;
    check_finite("u", u)?;
    check_finite("x0", x0)?;
    let mut x = [0.0; MAX_STATES];
    let mut next = [0.0; MAX_STATES];
    x[..n].copy_from_slice(x0);
    let (mut o_prev, mut v_prev) = (f64::NAN, m.backlash.v0);
    for k in 0..big_n {
        if !all_finite(&x[..n]) {
            return Err(Error::diverged(m, "simulate", "state", k, &x[..n]));
        }
        let (o, v, _) = system_step(m, &m.backlash, &x[..n], u[k], o_prev, v_prev, &mut y[k * p..(k + 1) * p], &mut next[..n]);
        if !all_finite(&y[k * p..(k + 1) * p]) {
            return Err(Error::diverged(m, "simulate", "output", k, &y[k * p..(k + 1) * p]));
        }
        x[..n].copy_from_slice(&next[..n]);
        o_prev = o;
        v_prev = v;
    }
    Ok(())
}

/// Simulates N = `u.len()` steps from x(0) = `x0` with process noise `w` (N x n, row k
/// is w(k), the last row is never used) and measurement noise `r` (N x p), in the order
/// of notes §4; the clean trajectory runs the same recursion with w = r = 0. A state
/// or output that becomes non-finite (the system diverged) is [`Error::Diverged`] at
/// its step; the rows before it are written.
pub fn simulate_into(m: &Model, u: &[f64], x0: &[f64], w: &[f64], r: &[f64], out: SimulateOut<'_>) -> Result<(), Error> {
    let mut state = SimState::start(m, x0)?;
    run(m, u, &mut state, w, r, out, |_| m.backlash)
}

/// Where a simulation stands between two steps: the noisy system's state x(k) and the
/// backlash memory it steps from (o(k-1), v(k-1)), and the same for the clean twin.
/// [`SimState::start`] is the state at k = 0 (o(-1) unknown, marked NaN, so that
/// o(-1) = o(0); v(-1) = v0, notes §2); [`simulate_from_into`] advances it, so that a
/// record simulated chunk after chunk, with the rows of `u`, `w` and `r` split the same
/// way, is bit for bit the one [`simulate_into`] makes in one call.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SimState {
    /// x(k) of the noisy system (the first n entries are used).
    pub x: [f64; MAX_STATES],
    /// x(k) of the clean twin.
    pub x_clean: [f64; MAX_STATES],
    /// o(k-1) of the noisy system; NaN before the first step (then o(-1) = o(0)).
    pub o_prev: f64,
    /// v(k-1) of the noisy system.
    pub v_prev: f64,
    /// o(k-1) of the clean twin; NaN before its first step.
    pub o_prev_clean: f64,
    /// v(k-1) of the clean twin.
    pub v_prev_clean: f64,
}

impl SimState {
    /// The state at k = 0: x(0) = `x0` (n entries, finite) for both systems, o(-1)
    /// unknown (NaN), v(-1) = v0.
    pub fn start(m: &Model, x0: &[f64]) -> Result<SimState, Error> {
        let n = m.n();
        check("x0", x0.len(), n)?;
        check_finite("x0", x0)?;
        let mut s = SimState { x: [0.0; MAX_STATES], x_clean: [0.0; MAX_STATES], o_prev: f64::NAN,
                               v_prev: m.backlash.v0, o_prev_clean: f64::NAN, v_prev_clean: m.backlash.v0 };
        s.x[..n].copy_from_slice(x0);
        s.x_clean[..n].copy_from_slice(x0);
        Ok(s)
    }

    /// A state given in full (for resuming a simulation): `x`, `x_clean` n entries
    /// each, finite; the v's finite; the o's finite or NaN (not yet known).
    pub fn new(m: &Model, x: &[f64], x_clean: &[f64], o_prev: f64, v_prev: f64, o_prev_clean: f64,
               v_prev_clean: f64) -> Result<SimState, Error> {
        let mut s = SimState::start(m, x)?;
        check("x_clean", x_clean.len(), m.n())?;
        check_finite("x_clean", x_clean)?;
        s.x_clean[..m.n()].copy_from_slice(x_clean);
        for (field, v, nan_ok) in [("o_prev", o_prev, true), ("v_prev", v_prev, false),
                                   ("o_prev_clean", o_prev_clean, true), ("v_prev_clean", v_prev_clean, false)] {
            if v.is_infinite() || (v.is_nan() && !nan_ok) {
                return Err(Error::NonFinite { field, index: 0 });
            }
        }
        s.o_prev = o_prev;
        s.v_prev = v_prev;
        s.o_prev_clean = o_prev_clean;
        s.v_prev_clean = v_prev_clean;
        Ok(s)
    }
}

/// [`simulate_into`] from where `state` stands (instead of from x0 at k = 0), for
/// N = `u.len()` steps; on return `state` holds x(N), the clean x(N) and the memory
/// o(N-1), v(N-1) of both, the state to continue from. Row i of `w` drives the step
/// from row i to row i+1 (so the last row of one chunk carries into the next). On an
/// input error `state` is unchanged.
pub fn simulate_from_into(m: &Model, u: &[f64], state: &mut SimState, w: &[f64], r: &[f64],
                          out: SimulateOut<'_>) -> Result<(), Error> {
    run(m, u, state, w, r, out, |_| m.backlash)
}

/// The backlash half-widths of each step of [`simulate_wear_into`]: step k runs the
/// backlash with d1 = `d1[k]`, d2 = `d2[k]` (N entries each, finite and >= 0) and the
/// model's m1, m2 and v0.
#[derive(Debug, Clone, Copy)]
pub struct Wear<'a> {
    /// d1(k), N.
    pub d1: &'a [f64],
    /// d2(k), N.
    pub d2: &'a [f64],
}

/// [`simulate_into`] with the backlash half-widths of step k taken from `wear`: o(k),
/// zone(k) and v(k) come from the backlash with d1(k), d2(k) and the memory (o(k-1),
/// v(k-1)); the clean twin runs the same half-widths. With constant half-widths equal
/// to the model's it is [`simulate_into`], bit for bit.
pub fn simulate_wear_into(m: &Model, u: &[f64], x0: &[f64], w: &[f64], r: &[f64], wear: Wear<'_>,
                          out: SimulateOut<'_>) -> Result<(), Error> {
    let mut state = SimState::start(m, x0)?;
    simulate_wear_from_into(m, u, &mut state, w, r, wear, out)
}

/// [`simulate_wear_into`] from where `state` stands, advancing it as
/// [`simulate_from_into`] does (row i of `wear` is the chunk's step i).
pub fn simulate_wear_from_into(m: &Model, u: &[f64], state: &mut SimState, w: &[f64], r: &[f64], wear: Wear<'_>,
                               out: SimulateOut<'_>) -> Result<(), Error> {
    let big_n = u.len();
    for (field, d) in [("d1", wear.d1), ("d2", wear.d2)] {
        check(field, d.len(), big_n)?;
        check_finite(field, d)?;
        if d.iter().any(|&v| v < 0.0) {
            return Err(Error::Invalid { field, reason: "must be >= 0 at every step" });
        }
    }
    run(m, u, state, w, r, out, |k| Backlash { d1: wear.d1[k], d2: wear.d2[k], ..m.backlash })
}

/// The recursion of [`simulate_into`] with the backlash of step k from `backlash_at`.
fn run(m: &Model, u: &[f64], state: &mut SimState, w: &[f64], r: &[f64], out: SimulateOut<'_>,
       backlash_at: impl Fn(usize) -> Backlash) -> Result<(), Error> {
    let (n, p, big_n) = (m.n(), m.p, u.len());
    check("w", w.len(), big_n * n)?;
    check("r", r.len(), big_n * p)?;
    check("x", out.x.len(), big_n * n)?;
    check("y", out.y.len(), big_n * p)?;
    check("x_clean", out.x_clean.len(), big_n * n)?;
    check("y_clean", out.y_clean.len(), big_n * p)?;
    check("o", out.o.len(), big_n)?;
    check("v", out.v.len(), big_n)?;
    check("zone", out.zone.len(), big_n)?;
    check_finite("u", u)?;
    check_finite("w", w)?;
    check_finite("r", r)?;

    let mut x = state.x;
    let mut xc = state.x_clean;
    let mut next = [0.0; MAX_STATES];
    let mut yk = [0.0; MAX_OUTPUTS];
    // at k = 0: o(-1) = o(0) (NaN marks "not yet known"), v(-1) = v0, notes §2
    let (mut o_prev, mut v_prev) = (state.o_prev, state.v_prev);
    let (mut oc_prev, mut vc_prev) = (state.o_prev_clean, state.v_prev_clean);
    for k in 0..big_n {
        let bl = backlash_at(k);
        // the noisy system (a state or output that overflowed is an error at its step)
        if !all_finite(&x[..n]) {
            return Err(Error::diverged(m, "simulate", "state", k, &x[..n]));
        }
        out.x[k * n..(k + 1) * n].copy_from_slice(&x[..n]);
        let (o, v, zone) = system_step(m, &bl, &x[..n], u[k], o_prev, v_prev, &mut yk[..p], &mut next[..n]);
        for i in 0..p {
            out.y[k * p + i] = yk[i] + r[k * p + i];
        }
        if !all_finite(&out.y[k * p..(k + 1) * p]) {
            return Err(Error::diverged(m, "simulate", "output", k, &out.y[k * p..(k + 1) * p]));
        }
        for i in 0..n {
            x[i] = next[i] + w[k * n + i];
        }
        out.o[k] = o;
        out.v[k] = v;
        out.zone[k] = zone;
        o_prev = o;
        v_prev = v;
        // the clean system
        if !all_finite(&xc[..n]) {
            return Err(Error::diverged(m, "simulate", "clean state", k, &xc[..n]));
        }
        out.x_clean[k * n..(k + 1) * n].copy_from_slice(&xc[..n]);
        let (oc, vc, _) = system_step(m, &bl, &xc[..n], u[k], oc_prev, vc_prev, &mut yk[..p], &mut next[..n]);
        if !all_finite(&yk[..p]) {
            return Err(Error::diverged(m, "simulate", "clean output", k, &yk[..p]));
        }
        out.y_clean[k * p..(k + 1) * p].copy_from_slice(&yk[..p]);
        xc[..n].copy_from_slice(&next[..n]);
        oc_prev = oc;
        vc_prev = vc;
    }
    *state = SimState { x, x_clean: xc, o_prev, v_prev, o_prev_clean: oc_prev, v_prev_clean: vc_prev };
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::paper_sim;

    #[test]
    fn an_unstable_l1_is_an_error_at_the_step_it_overflows() {
        // A11 = [[0.25, 0], [0.1, 2.75]], u = 1, no noise: x1_2 grows like 2.75^k; the
        // first k with a non-finite x(k), by the plain recursion
        let mut a11 = [0.0; 4];
        a11.copy_from_slice(&[0.25, 0.0, 0.1, 2.75]);
        let m = {
            let b = paper_sim();
            let mut spec_q = [0.0; 16];
            spec_q.copy_from_slice(&b.q[..16]);
            Model::new(&crate::ModelSpec {
                n1: 2,
                n2: 2,
                p: 1,
                p1: 0,
                a11: &a11,
                b11: &[0.05, 0.0],
                c1: &[0.4, 0.5],
                backlash: b.backlash,
                a22: &[0.5, 0.0, 0.3, 0.4],
                b22: &[0.9, 0.0],
                cy1: &[],
                c2: &[0.3, 0.2],
                offset: &[0.0],
                q: &spec_q,
                r: &[0.0002],
            })
            .unwrap()
        };
        let mut x = [0.0f64; 2];
        let mut first = None;
        for k in 0..1000 {
            if !(x[0].is_finite() && x[1].is_finite()) {
                first = Some(k);
                break;
            }
            x = [0.25 * x[0] + 0.05, 0.1 * x[0] + 2.75 * x[1]];
        }
        let first = first.unwrap();
        let u = [1.0; 1000];
        let mut y = [0.0; 1000];
        let e = clean_output_into(&m, &u, &[0.0; 4], &mut y).unwrap_err();
        match e {
            Error::Diverged { run: "simulate", quantity: "state", step, overflow: true, radius } => {
                assert_eq!(step, first);
                assert!((radius[0] - 2.75).abs() < 1e-4 && (radius[1] - 0.5).abs() < 1e-4, "{radius:?}");
            }
            other => panic!("{other:?}"),
        }
        // the message, written into a fixed buffer (no_std has no String)
        struct Buf([u8; 256], usize);
        impl core::fmt::Write for Buf {
            fn write_str(&mut self, s: &str) -> core::fmt::Result {
                let b = s.as_bytes();
                self.0[self.1..self.1 + b.len()].copy_from_slice(b);
                self.1 += b.len();
                Ok(())
            }
        }
        let (mut got, mut want) = (Buf([0; 256], 0), Buf([0; 256], 0));
        core::fmt::write(&mut got, format_args!("{e}")).unwrap();
        core::fmt::write(&mut want, format_args!("simulate: the state became non-finite at step {first} (an entry \
                                                 overflowed to infinity); the system is unstable (L1's spectral \
                                                 radius 2.75)")).unwrap();
        assert_eq!(&got.0[..got.1], &want.0[..want.1]);
    }

    #[test]
    fn a_simulation_in_chunks_is_the_one_shot_run() {
        // the same u, w, r split into chunks of 1, 7 and the whole: the same rows, bit for bit
        let m = paper_sim();
        const N: usize = 50;
        let u: [f64; N] = core::array::from_fn(|k| ((k * 37) % 23) as f64 / 2.0 - 5.0);
        let w: [f64; N * 4] = core::array::from_fn(|i| 0.01 * (((i * 13) % 17) as f64 - 8.0));
        let r: [f64; N] = core::array::from_fn(|i| 0.02 * (((i * 7) % 11) as f64 - 5.0));
        let x0 = [0.1, 0.2, -0.05, 0.3];
        let mut a = ([0.0; N * 4], [0.0; N], [0.0; N * 4], [0.0; N], [0.0; N], [0.0; N], [0u8; N]);
        simulate_into(&m, &u, &x0, &w, &r, SimulateOut { x: &mut a.0, y: &mut a.1, x_clean: &mut a.2, y_clean: &mut a.3, o: &mut a.4,
                                                         v: &mut a.5, zone: &mut a.6 }).unwrap();
        for chunk in [1, 7, N] {
            let mut b = ([0.0; N * 4], [0.0; N], [0.0; N * 4], [0.0; N], [0.0; N], [0.0; N], [0u8; N]);
            let mut state = SimState::start(&m, &x0).unwrap();
            let mut s = 0;
            while s < N {
                let e = (s + chunk).min(N);
                let out = SimulateOut { x: &mut b.0[s * 4..e * 4], y: &mut b.1[s..e], x_clean: &mut b.2[s * 4..e * 4], y_clean: &mut b.3[s..e],
                                        o: &mut b.4[s..e], v: &mut b.5[s..e], zone: &mut b.6[s..e] };
                simulate_from_into(&m, &u[s..e], &mut state, &w[s * 4..e * 4], &r[s..e], out).unwrap();
                // the state to continue from: the memory of the chunk's last step
                assert_eq!(state.o_prev.to_bits(), b.4[e - 1].to_bits());
                assert_eq!(state.v_prev.to_bits(), b.5[e - 1].to_bits());
                s = e;
            }
            let bits = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(bits(&a.0, &b.0) && bits(&a.1, &b.1) && bits(&a.2, &b.2) && bits(&a.3, &b.3), "chunk {chunk}");
            assert!(bits(&a.4, &b.4) && bits(&a.5, &b.5) && a.6 == b.6);
        }
        assert!(matches!(SimState::new(&m, &x0, &x0, 0.0, f64::NAN, 0.0, 0.0), Err(Error::NonFinite { field: "v_prev", .. })));
    }

    #[test]
    fn clean_output_is_the_clean_half_of_simulate() {
        let m = paper_sim();
        let big_n = 500;
        // a deterministic input that reverses often: a stride through 0..23
        let u: [f64; 500] = core::array::from_fn(|k| ((k * 37) % 23) as f64 / 2.0 - 5.0);
        let x0 = [0.1, 0.2, -0.05, 0.3];
        let (mut x, mut y, mut xc, mut yc) = ([0.0; 2000], [0.0; 500], [0.0; 2000], [0.0; 500]);
        let (mut o, mut v, mut zone) = ([0.0; 500], [0.0; 500], [0u8; 500]);
        // noise that moves the noisy twin elsewhere: the clean half must not see it
        let w = [0.01; 2000];
        let r = [0.02; 500];
        let out = SimulateOut { x: &mut x, y: &mut y, x_clean: &mut xc, y_clean: &mut yc, o: &mut o, v: &mut v, zone: &mut zone };
        simulate_into(&m, &u, &x0, &w, &r, out).unwrap();
        let mut only = [0.0; 500];
        clean_output_into(&m, &u, &x0, &mut only).unwrap();
        assert_eq!(only[..big_n], yc[..big_n]);
        assert!(only.iter().zip(y.iter()).any(|(a, b)| a != b));
        assert!(matches!(clean_output_into(&m, &u, &x0, &mut only[..10]), Err(Error::Dimension { field: "y", .. })));
    }

    #[test]
    fn wear_with_constant_half_widths_is_simulate_and_a_wider_band_holds_longer() {
        let m = paper_sim();
        let u: [f64; 300] = core::array::from_fn(|k| 5.0 * libm::sin(0.05 * k as f64));
        let x0 = [0.1, 0.2, -0.05, 0.3];
        let w: [f64; 1200] = core::array::from_fn(|i| 1e-3 * libm::sin(i as f64));
        let r: [f64; 300] = core::array::from_fn(|i| 1e-3 * libm::cos(i as f64));
        let b = *m.backlash();
        let mut bufs = ([0.0; 1200], [0.0; 300], [0.0; 1200], [0.0; 300], [0.0; 300], [0.0; 300], [0u8; 300]);
        let mut wear = bufs;
        {
            let (x, y, xc, yc, o, v, zone) = (&mut bufs.0, &mut bufs.1, &mut bufs.2, &mut bufs.3, &mut bufs.4, &mut bufs.5, &mut bufs.6);
            simulate_into(&m, &u, &x0, &w, &r, SimulateOut { x, y, x_clean: xc, y_clean: yc, o, v, zone }).unwrap();
        }
        let (d1, d2) = ([b.d1; 300], [b.d2; 300]);
        {
            let (x, y, xc, yc, o, v, zone) = (&mut wear.0, &mut wear.1, &mut wear.2, &mut wear.3, &mut wear.4, &mut wear.5, &mut wear.6);
            let out = SimulateOut { x, y, x_clean: xc, y_clean: yc, o, v, zone };
            simulate_wear_into(&m, &u, &x0, &w, &r, Wear { d1: &d1, d2: &d2 }, out).unwrap();
        }
        assert!(bufs.0.iter().zip(&wear.0).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(bufs.3.iter().zip(&wear.3).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(bufs.6, wear.6);
        // a band ten times wider keeps the backlash in its memory zone more often
        let (d1, d2) = ([10.0 * b.d1; 300], [10.0 * b.d2; 300]);
        {
            let (x, y, xc, yc, o, v, zone) = (&mut wear.0, &mut wear.1, &mut wear.2, &mut wear.3, &mut wear.4, &mut wear.5, &mut wear.6);
            let out = SimulateOut { x, y, x_clean: xc, y_clean: yc, o, v, zone };
            simulate_wear_into(&m, &u, &x0, &w, &r, Wear { d1: &d1, d2: &d2 }, out).unwrap();
        }
        let memory = |z: &[u8; 300]| z.iter().filter(|&&c| c == 2).count();
        assert!(memory(&wear.6) > memory(&bufs.6));
        // bad half-widths are refused
        let neg = [-1.0; 300];
        let (x, y, xc, yc, o, v, zone) = (&mut wear.0, &mut wear.1, &mut wear.2, &mut wear.3, &mut wear.4, &mut wear.5, &mut wear.6);
        let out = SimulateOut { x, y, x_clean: xc, y_clean: yc, o, v, zone };
        let e = simulate_wear_into(&m, &u, &x0, &w, &r, Wear { d1: &neg, d2: &d2 }, out).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "d1", .. }));
    }
}
