//! What an identification needs from the filters and the clean simulation, and
//! nothing more: the unscented filter's innovations e(k) and their covariances S(k)
//! without the per-step states and covariances, and forward-mode sensitivities of
//! e(k), S(k) (and of the clean output) along given directions of the model's entries.
//!
//! [`ukf_innovations_into`] runs the [`UnscentedFilter`] itself, so its e(k), S(k) are
//! bit for bit those of [`crate::estimate_into`] with the ukf.
//!
//! [`ukf_tangent_into`] runs the same filter in covariance form over dual numbers: each
//! quantity carries its value and its derivatives along `dirs` directions, which the
//! caller gives as the derivatives of every model entry (A11, B11, C1, the backlash,
//! A22, B22, C, Q, R) and of the prior (x0, v(-1), P0) along each direction. The
//! filter's mathematics are the ukf's (module [`crate::unscented`]): the state
//! z = [x; v(k-1); o(k-1)], L = n + 2, the 2L sigma points z̄ ± sqrt(L) S e_j with
//! weights 1/(2L), the play operator on every sigma point, the exact Kalman update of
//! the predicted moments. It differs only in the algebra: P is propagated and factored
//! by a Cholesky factorisation at every step, where the ukf propagates the factor
//! itself; the two factors give the same set of sigma points (a triangular factor of P
//! is unique up to the signs of its columns, which swap the two points of a pair), so
//! the values agree to rounding. The prediction uses the points' structure: the
//! transition is linear in z but for the play operator's output, so F z̄ and F S e_j
//! are formed once for a pair of points and only the play operator runs per point, and
//! P(k+1|k) is summed from these (the ukf's sum over the points, rearranged). A row of
//! the memory whose remaining variance is at most 1e-13 of the largest predicted
//! variance is dependent, as in the ukf (a zero
//! column, its derivative zero too). o(k-1) enters no prediction (only the reported
//! zone), so its row is not propagated: its sigma points are the mean's, and only its
//! predicted variance is kept, for the scale of that tolerance. Between the kinks of
//! the play operator (where a sigma point meets a line of the band) the derivatives
//! are exact; at a kink they are one of the one-sided ones.
//!
//! [`clean_output_tangent_into`] does the same for the clean system of
//! [`crate::clean_output_into`] (the direction-gated backlash, whose branch each step
//! takes by the values, so the outputs are those of `clean_output_into` to rounding).

use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

use crate::backlash::Backlash;
use crate::error::{all_finite, Error};
use crate::kalman::Observed;
use crate::linalg::{sqrt, PIVOT_RTOL};
use crate::model::Model;
use crate::step::{at_step, FilterState};
use crate::unscented::UnscentedFilter;
use crate::{MAX_OUTPUTS, MAX_STATES};

/// The most directions a tangent run carries.
pub const MAX_DIRECTIONS: usize = 32;

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;
// the propagated part of z: x and v(k-1)
const LX: usize = MAX_STATES + 1;
// sigma points: 2 (n + 2)
const NSIG: usize = 2 * (MAX_STATES + 2);

/// e(k) and S(k) of the ukf over a record, without anything else: u (N), y (N x p,
/// NaN missing), the prior x0 (n), P0 (n x n) as for [`crate::estimate_into`]. Writes
/// `e` (N x p), `s` (N x p x p) and `updated` (N): row 0 is the prior (not updated),
/// row k the step from k - 1 with u(k-1) and y(k); NaN where a component was not
/// observed. The same filter as `estimate_into`'s ukf, so the same numbers bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn ukf_innovations_into(m: &Model, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64], e: &mut [f64], s: &mut [f64],
                            updated: &mut [u8]) -> Result<(), Error> {
    let (p, big_n) = (m.p(), u.len());
    check_len("y", y.len(), big_n * p)?;
    check_len("innovation", e.len(), big_n * p)?;
    check_len("innovation_cov", s.len(), big_n * p * p)?;
    check_len("updated", updated.len(), big_n)?;
    if big_n == 0 {
        return Ok(());
    }
    let mut f = UnscentedFilter::new(m, x0, p0)?;
    for k in 0..big_n {
        if k > 0 {
            f.step(m, u[k - 1], &y[k * p..(k + 1) * p]).map_err(|err| at_step(err, k, p))?;
        }
        e[k * p..(k + 1) * p].copy_from_slice(f.innovation());
        s[k * p * p..(k + 1) * p * p].copy_from_slice(f.innovation_cov());
        updated[k] = f.updated() as u8;
    }
    Ok(())
}

fn check_len(field: &'static str, got: usize, expected: usize) -> Result<(), Error> {
    if got != expected {
        return Err(Error::Dimension { field, expected, got });
    }
    Ok(())
}

/// The derivatives of a model's entries and of a filter's prior along `dirs`
/// directions. Each slice holds direction 0's derivative of the whole array (in its
/// row-major order), then direction 1's, and so on: `a11` has dirs x n1 x n1 entries.
#[derive(Debug, Clone, Copy)]
pub struct Tangents<'a> {
    /// The number of directions (1 ..= [`MAX_DIRECTIONS`]).
    pub dirs: usize,
    /// dirs x n1 x n1.
    pub a11: &'a [f64],
    /// dirs x n1.
    pub b11: &'a [f64],
    /// dirs x n1: the row o = C1 x1.
    pub c1: &'a [f64],
    /// dirs x 5: the backlash's (m1, m2, d1, d2, v0).
    pub backlash: &'a [f64],
    /// dirs x n2 x n2.
    pub a22: &'a [f64],
    /// dirs x n2.
    pub b22: &'a [f64],
    /// dirs x p x n: the whole output matrix, [`Model::c`].
    pub c: &'a [f64],
    /// dirs x n x n.
    pub q: &'a [f64],
    /// dirs x p x p.
    pub r: &'a [f64],
    /// dirs x n: the prior mean x0 (or the clean simulation's initial state).
    pub x0: &'a [f64],
    /// dirs x n x n: the prior covariance (unused by the clean simulation).
    pub p0: &'a [f64],
}

impl Tangents<'_> {
    fn check(&self, m: &Model) -> Result<(), Error> {
        let (n1, n2, n, p, d) = (m.n1(), m.n2(), m.n(), m.p(), self.dirs);
        if d == 0 || d > MAX_DIRECTIONS {
            return Err(Error::TooLarge { field: "directions", max: MAX_DIRECTIONS, got: d });
        }
        let sizes: [(&'static str, &[f64], usize); 11] = [
            ("da11", self.a11, d * n1 * n1),
            ("db11", self.b11, d * n1),
            ("dc1", self.c1, d * n1),
            ("dbacklash", self.backlash, d * 5),
            ("da22", self.a22, d * n2 * n2),
            ("db22", self.b22, d * n2),
            ("dc", self.c, d * p * n),
            ("dq", self.q, d * n * n),
            ("dr", self.r, d * p * p),
            ("dx0", self.x0, d * n),
            ("dp0", self.p0, d * n * n),
        ];
        for (field, a, expected) in sizes {
            check_len(field, a.len(), expected)?;
            if let Some(index) = a.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite { field, index });
            }
        }
        Ok(())
    }
}

/// `f::<M>(args)` for `d` directions, M the lanes of the dual numbers: 4 or 8 for few
/// directions, d rounded up to even (a pair per vector register) from 9 to 16, 24 or 32
/// above; the unused lanes stay zero.
macro_rules! with_lanes {
    ($d:expr, $f:ident($($arg:expr),*)) => {
        match $d {
            1..=4 => $f::<4>($($arg),*),
            5..=8 => $f::<8>($($arg),*),
            9..=10 => $f::<10>($($arg),*),
            11..=12 => $f::<12>($($arg),*),
            13..=14 => $f::<14>($($arg),*),
            15..=16 => $f::<16>($($arg),*),
            17..=24 => $f::<24>($($arg),*),
            _ => $f::<32>($($arg),*),
        }
    };
}

/// A number with its derivatives along M directions (forward-mode differentiation).
/// The derivatives first and 16-byte aligned, so that their vector loads and stores
/// are aligned pairs.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(16))]
struct D<const M: usize> {
    d: [f64; M],
    v: f64,
}

impl<const M: usize> D<M> {
    #[inline(always)]
    fn c(v: f64) -> Self {
        D { v, d: [0.0; M] }
    }
    /// `v` with the derivatives `src[a * stride + index]` for direction a < dirs.
    #[inline(always)]
    fn seeded(v: f64, src: &[f64], stride: usize, index: usize, dirs: usize) -> Self {
        let mut x = D::c(v);
        for a in 0..dirs {
            x.d[a] = src[a * stride + index];
        }
        x
    }
    #[inline(always)]
    fn scale(self, s: f64) -> Self {
        let mut r = self;
        r.v *= s;
        for i in 0..M {
            r.d[i] *= s;
        }
        r
    }
    /// self += a b
    #[inline(always)]
    fn fma(&mut self, a: &Self, b: &Self) {
        self.v += a.v * b.v;
        for i in 0..M {
            self.d[i] += a.d[i] * b.v + a.v * b.d[i];
        }
    }
    /// self -= a b
    #[inline(always)]
    fn fms(&mut self, a: &Self, b: &Self) {
        self.v -= a.v * b.v;
        for i in 0..M {
            self.d[i] -= a.d[i] * b.v + a.v * b.d[i];
        }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = sqrt(self.v);
        let h = 0.5 / s;
        let mut r = D::c(s);
        for i in 0..M {
            r.d[i] = self.d[i] * h;
        }
        r
    }
    /// How this number enters a product as a coefficient.
    fn kind(&self) -> Kind {
        if self.d.iter().any(|&x| x != 0.0) {
            Kind::Dual
        } else if self.v != 0.0 {
            Kind::Const
        } else {
            Kind::Zero
        }
    }
    /// self += c x for a coefficient c of kind `k` (the numbers of [`D::fma`]'s: a
    /// zero's product is skipped, a constant's derivatives are not multiplied).
    #[inline(always)]
    fn mac(&mut self, c: &Self, k: Kind, x: &Self) {
        match k {
            Kind::Zero => {}
            Kind::Const => {
                self.v += c.v * x.v;
                for i in 0..M {
                    self.d[i] += c.v * x.d[i];
                }
            }
            Kind::Dual => self.fma(c, x),
        }
    }
    /// c x for a coefficient c of kind `k`.
    #[inline(always)]
    fn mul_k(c: &Self, k: Kind, x: &Self) -> Self {
        match k {
            Kind::Zero => D::c(0.0),
            Kind::Const => x.scale(c.v),
            Kind::Dual => *c * *x,
        }
    }
    #[inline(always)]
    fn finite(&self) -> bool {
        self.v.is_finite() && all_finite(&self.d)
    }
}

impl<const M: usize> Add for D<M> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}
impl<const M: usize> AddAssign for D<M> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for i in 0..M {
            self.d[i] += o.d[i];
        }
    }
}
impl<const M: usize> Sub for D<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}
impl<const M: usize> SubAssign for D<M> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for i in 0..M {
            self.d[i] -= o.d[i];
        }
    }
}
impl<const M: usize> Neg for D<M> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}
impl<const M: usize> Mul for D<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut r = D::c(self.v * o.v);
        for i in 0..M {
            r.d[i] = self.d[i] * o.v + self.v * o.d[i];
        }
        r
    }
}
impl<const M: usize> Div for D<M> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut r = D::c(q);
        for i in 0..M {
            r.d[i] = (self.d[i] - q * o.d[i]) * inv;
        }
        r
    }
}

/// How a model entry enters the products: a structural zero (value and derivatives
/// zero: skipped), a constant (no derivatives: the normalisation's ones) or a dual number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Zero,
    Const,
    Dual,
}

/// The model's entries as dual numbers (compact row-major, like [`Model`]'s), with the
/// kinds of those that multiply a state.
struct DualModel<const M: usize> {
    ka11: [Kind; MS * MS],
    kc1: [Kind; MS],
    ka22: [Kind; MS * MS],
    kb22: [Kind; MS],
    kc: [Kind; MO * MS],
    a11: [D<M>; MS * MS],
    b11: [D<M>; MS],
    c1: [D<M>; MS],
    // m1, m2, d1, d2, v0
    bl: [D<M>; 5],
    a22: [D<M>; MS * MS],
    b22: [D<M>; MS],
    c: [D<M>; MO * MS],
    q: [D<M>; MS * MS],
    r: [D<M>; MO * MO],
}

impl<const M: usize> DualModel<M> {
    fn new(m: &Model, t: &Tangents<'_>) -> Self {
        let (n1, n2, n, p, d) = (m.n1(), m.n2(), m.n(), m.p(), t.dirs);
        let z = D::c(0.0);
        let mut dm = DualModel { a11: [z; MS * MS], b11: [z; MS], c1: [z; MS], bl: [z; 5], a22: [z; MS * MS], b22: [z; MS],
                                 c: [z; MO * MS], q: [z; MS * MS], r: [z; MO * MO], ka11: [Kind::Zero; MS * MS],
                                 kc1: [Kind::Zero; MS], ka22: [Kind::Zero; MS * MS], kb22: [Kind::Zero; MS],
                                 kc: [Kind::Zero; MO * MS] };
        for i in 0..n1 * n1 {
            dm.a11[i] = D::seeded(m.a11[i], t.a11, n1 * n1, i, d);
        }
        for i in 0..n1 {
            dm.b11[i] = D::seeded(m.b11[i], t.b11, n1, i, d);
            dm.c1[i] = D::seeded(m.c1[i], t.c1, n1, i, d);
        }
        let b: &Backlash = m.backlash();
        for (i, v) in [b.m1, b.m2, b.d1, b.d2, b.v0].into_iter().enumerate() {
            dm.bl[i] = D::seeded(v, t.backlash, 5, i, d);
        }
        for i in 0..n2 * n2 {
            dm.a22[i] = D::seeded(m.a22[i], t.a22, n2 * n2, i, d);
        }
        for i in 0..n2 {
            dm.b22[i] = D::seeded(m.b22[i], t.b22, n2, i, d);
        }
        let c = m.c();
        for i in 0..p * n {
            dm.c[i] = D::seeded(c[i], t.c, p * n, i, d);
        }
        let q = m.q();
        for i in 0..n * n {
            dm.q[i] = D::seeded(q[i], t.q, n * n, i, d);
        }
        let r = m.r();
        for i in 0..p * p {
            dm.r[i] = D::seeded(r[i], t.r, p * p, i, d);
        }
        for i in 0..MS * MS {
            dm.ka11[i] = dm.a11[i].kind();
            dm.ka22[i] = dm.a22[i].kind();
        }
        for i in 0..MS {
            dm.kc1[i] = dm.c1[i].kind();
            dm.kb22[i] = dm.b22[i].kind();
        }
        for i in 0..MO * MS {
            dm.kc[i] = dm.c[i].kind();
        }
        dm
    }

    /// The state's next value [A11 x1 + B11 u; A22 x2 + B22 v] (the sandwich's
    /// transition given the backlash output v), written to `next[..n1 + n2]`.
    #[inline(always)]
    fn transition(&self, x: &[D<M>], uk: f64, v: D<M>, n1: usize, n2: usize, next: &mut [D<M>]) {
        for i in 0..n1 {
            let mut acc = self.b11[i].scale(uk);
            for q in 0..n1 {
                acc.mac(&self.a11[i * n1 + q], self.ka11[i * n1 + q], &x[q]);
            }
            next[i] = acc;
        }
        for i in 0..n2 {
            let mut acc = D::mul_k(&self.b22[i], self.kb22[i], &v);
            for q in 0..n2 {
                acc.mac(&self.a22[i * n2 + q], self.ka22[i * n2 + q], &x[n1 + q]);
            }
            next[n1 + i] = acc;
        }
    }

    /// [A11 x1; A22 x2] for x the column j of `a` (row stride LX; zero above row j),
    /// written to `out[..n1 + n2]`.
    #[inline(always)]
    fn linear_column(&self, a: &[D<M>], j: usize, n1: usize, n2: usize, out: &mut [D<M>]) {
        for i in 0..n1 {
            let mut acc = D::c(0.0);
            for q in j..n1 {
                acc.mac(&self.a11[i * n1 + q], self.ka11[i * n1 + q], &a[q * LX + j]);
            }
            out[i] = acc;
        }
        for i in 0..n2 {
            let mut acc = D::c(0.0);
            for q in j.saturating_sub(n1)..n2 {
                acc.mac(&self.a22[i * n2 + q], self.ka22[i * n2 + q], &a[(n1 + q) * LX + j]);
            }
            out[n1 + i] = acc;
        }
    }

    /// The play operator (as [`Backlash::play`]), the branch taken by the values (and
    /// only its derivatives formed).
    #[inline(always)]
    fn play(&self, o: D<M>, v_prev: D<M>) -> D<M> {
        let [m1, m2, d1, d2, _] = self.bl;
        let rising = m1.v * (o.v - d1.v);
        let falling = m2.v * (o.v + d2.v);
        if rising > v_prev.v || (falling < v_prev.v && falling < rising) {
            m1 * (o - d1)
        } else if falling < v_prev.v {
            m2 * (o + d2)
        } else {
            v_prev
        }
    }

    /// The direction-gated backlash step (as [`Backlash::step`], the same tests on the
    /// values).
    #[inline(always)]
    fn step(&self, o: D<M>, o_prev: f64, v_prev: D<M>) -> D<M> {
        let [m1, m2, d1, d2, _] = self.bl;
        let delta = o.v - o_prev;
        if delta >= 0.0 && o.v > v_prev.v / m1.v + d1.v {
            m1 * (o - d1)
        } else if delta <= 0.0 && o.v < v_prev.v / m2.v - d2.v {
            m2 * (o + d2)
        } else {
            v_prev
        }
    }
}

/// What [`ukf_tangent_into`] writes, N rows: e(k) (N x p), S(k) (N x p x p), their
/// derivatives (N x p x dirs and N x p x p x dirs, the direction last) and whether
/// y(k) was used; NaN where a component was not observed (row 0 is the prior).
#[derive(Debug)]
pub struct TangentOut<'a> {
    /// e(k): N x p.
    pub e: &'a mut [f64],
    /// S(k): N x p x p.
    pub s: &'a mut [f64],
    /// de(k): N x p x dirs.
    pub de: &'a mut [f64],
    /// dS(k): N x p x p x dirs.
    pub ds: &'a mut [f64],
    /// Whether row k was updated: N.
    pub updated: &'a mut [u8],
}

/// The ukf's e(k), S(k) and their derivatives along the directions `t` (see the
/// module's docs): u (N), y (N x p, NaN missing), x0 (n), P0 (n x n), rows as
/// [`ukf_innovations_into`]'s. The values equal that function's to rounding.
#[allow(clippy::too_many_arguments)]
pub fn ukf_tangent_into(m: &Model, t: &Tangents<'_>, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64], out: TangentOut<'_>)
                        -> Result<(), Error> {
    let (n, p, big_n, d) = (m.n(), m.p(), u.len(), t.dirs);
    t.check(m)?;
    check_len("y", y.len(), big_n * p)?;
    check_len("x0", x0.len(), n)?;
    check_len("P0", p0.len(), n * n)?;
    check_len("innovation", out.e.len(), big_n * p)?;
    check_len("innovation_cov", out.s.len(), big_n * p * p)?;
    check_len("dinnovation", out.de.len(), big_n * p * d)?;
    check_len("dinnovation_cov", out.ds.len(), big_n * p * p * d)?;
    check_len("updated", out.updated.len(), big_n)?;
    // the prior's checks are the ukf's
    UnscentedFilter::new(m, x0, p0)?;
    with_lanes!(d, ukf_tangent(m, t, u, y, x0, p0, out))
}

/// The lower Cholesky factor `s` of the symmetric `a` (l x l, row stride LX), a pivot
/// at most `tol` (rows from `trunc_from` on; at most 1e-150 above them) taken as zero
/// with its column. Only the lower triangle of `s` is written.
#[inline(always)]
fn cholesky_dual<const M: usize>(a: &[D<M>], s: &mut [D<M>], l: usize, trunc_from: usize, tol: f64) {
    for j in 0..l {
        let mut dj = a[j * LX + j];
        for k in 0..j {
            let sjk = s[j * LX + k];
            dj.fms(&sjk, &sjk);
        }
        let floor = if j >= trunc_from { tol } else { 1e-150 };
        if dj.v > floor {
            let root = dj.sqrt();
            s[j * LX + j] = root;
            for i in j + 1..l {
                let mut v = a[i * LX + j];
                for k in 0..j {
                    let (sik, sjk) = (s[i * LX + k], s[j * LX + k]);
                    v.fms(&sik, &sjk);
                }
                s[i * LX + j] = v / root;
            }
        } else {
            for i in j..l {
                s[i * LX + j] = D::c(0.0);
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn ukf_tangent<const M: usize>(m: &Model, t: &Tangents<'_>, u: &[f64], y: &[f64], x0: &[f64], p0: &[f64],
                               out: TangentOut<'_>) -> Result<(), Error> {
    let (n1, n2, n, p, big_n, dirs) = (m.n1(), m.n2(), m.n(), m.p(), u.len(), t.dirs);
    let dm = DualModel::<M>::new(m, t);
    let l = n + 1; // propagated: x and v(k-1)
    let la = n + 2; // the filter's L, with o(k-1)
    let ns = 2 * la;
    let w = 1.0 / ns as f64;
    let gamma = sqrt(la as f64);
    let z = D::<M>::c(0.0);
    let mut mean = [z; LX];
    let mut cov = [z; LX * LX];
    let mut fac = [z; LX * LX];
    let mut pcov = [z; LX * LX];
    // scratch of every step, each entry written before it is read: G_j = F f_j (row j,
    // stride MS), v_s of the points z̄ ± γ f_j, o_s of every point, the update's G and H
    let mut gcol = [z; LX * MS];
    let mut v_plus = [z; LX];
    let mut v_minus = [z; LX];
    let mut sig_o = [0.0; NSIG];
    let mut g = [z; LX * MO];
    let mut h = [z; LX * MO];
    // the prior: x0, P0, v(-1) = v0 exactly
    for i in 0..n {
        mean[i] = D::seeded(x0[i], t.x0, n, i, dirs);
        for j in 0..n {
            cov[i * LX + j] = D::seeded(p0[i * n + j], t.p0, n * n, i * n + j, dirs);
        }
    }
    mean[n] = dm.bl[4];
    // the prior's factor: every row may be dependent (psd_factor's rule), on the scale
    // of the largest prior variance, o(-1) = C1 x1(0)'s included
    let mut scale: f64 = 0.0;
    for i in 0..n {
        scale = scale.max(p0[i * n + i].abs());
    }
    let c1 = &m.c1[..n1];
    let var_o0: f64 = (0..n1).map(|i| c1[i] * (0..n1).map(|j| p0[i * n + j] * c1[j]).sum::<f64>()).sum();
    scale = scale.max(var_o0.abs());
    let mut tol = PIVOT_RTOL * scale;
    let mut trunc_from = 0;
    let nan_row = |out: &mut TangentOut<'_>, k: usize| {
        for a in 0..p {
            out.e[k * p + a] = f64::NAN;
            for b in 0..p {
                out.s[(k * p + a) * p + b] = f64::NAN;
                for c in 0..dirs {
                    out.ds[((k * p + a) * p + b) * dirs + c] = f64::NAN;
                }
            }
            for c in 0..dirs {
                out.de[(k * p + a) * dirs + c] = f64::NAN;
            }
        }
        out.updated[k] = 0;
    };
    let mut out = out;
    nan_row(&mut out, 0);
    for k in 1..big_n {
        let uk = u[k - 1];
        // the measurement without its offset (Model::debias: y - c), as every filter's
        let yk_debiased = m.debias(&y[k * p..(k + 1) * p]);
        let yk = &yk_debiased[..p];
        if !uk.is_finite() {
            return Err(Error::NonFinite { field: "u", index: k - 1 });
        }
        if let Some(index) = yk.iter().position(|v| v.is_infinite()) {
            return Err(Error::NonFinite { field: "y", index: k * p + index });
        }
        cholesky_dual(&cov, &mut fac, l, trunc_from, tol);
        // ---- the sigma points z̄ ± γ f_j (f_j the factor's column j; the two of the
        // o(k-1) column are z̄), each through the model ----
        // With F = blockdiag(A11, A22) (nothing on v) and b = [0; B22; 1], a point's
        // prediction is F z̄ + [B11 u; 0; 0] ± γ F f_j + b v_s: F z̄ once, G_j = F f_j once
        // for the pair, and only v_s, the play operator's, per point. Then
        //   z̄- = F z̄ + [B11 u; 0; 0] + b v̄,
        //   z_s - z̄- = ±γ G_j + b (v_s - v̄),
        //   P(k+1|k) = Σ_j G_j G_j' + h b' + b h' + σv² b b' + Q on x,
        // h = w γ Σ_j G_j (v_j+ - v_j-) and σv² = w Σ_s (v_s - v̄)² (2 w γ² = 1): the ukf's
        // sum over the points, in fewer operations. G_j is zero for j = n (the memory's
        // column reaches the prediction through v_s alone) and on x1 for j >= n1.
        let mut o_bar = z;
        for q in 0..n1 {
            o_bar.mac(&dm.c1[q], dm.kc1[q], &mean[q]);
        }
        let v_mid = dm.play(o_bar, mean[n]);
        sig_o[2 * l] = o_bar.v;
        sig_o[2 * l + 1] = o_bar.v;
        let mut v_sum = v_mid + v_mid;
        for j in 0..l {
            dm.linear_column(&fac, j, n1, n2, &mut gcol[j * MS..j * MS + n]);
            let mut cj = z;
            for q in j..n1 {
                cj.mac(&dm.c1[q], dm.kc1[q], &fac[q * LX + j]);
            }
            let (step_o, step_v) = (cj.scale(gamma), fac[n * LX + j].scale(gamma));
            let (op, om) = (o_bar + step_o, o_bar - step_o);
            let vp = dm.play(op, mean[n] + step_v);
            let vm = dm.play(om, mean[n] - step_v);
            sig_o[2 * j] = op.v;
            sig_o[2 * j + 1] = om.v;
            v_plus[j] = vp;
            v_minus[j] = vm;
            v_sum += vp;
            v_sum += vm;
        }
        let v_bar = v_sum.scale(w);
        let dev_mid = v_mid - v_bar;
        let mut var_v = dev_mid * dev_mid;
        var_v += var_v;
        let mut hv = [z; MS];
        for j in 0..l {
            let (dp, dn) = (v_plus[j] - v_bar, v_minus[j] - v_bar);
            var_v.fma(&dp, &dp);
            var_v.fma(&dn, &dn);
            if j < n {
                let dj = (v_plus[j] - v_minus[j]).scale(w * gamma);
                for i in if j < n1 { 0 } else { n1 }..n {
                    hv[i].fma(&gcol[j * MS + i], &dj);
                }
            }
        }
        let var_v = var_v.scale(w);
        let mut pm = [z; LX];
        dm.transition(&mean, uk, v_bar, n1, n2, &mut pm);
        pm[n] = v_bar;
        // P(k+1|k), its lower triangle
        for i in 0..n {
            for j in 0..=i {
                let mut acc = dm.q[i * n + j];
                for c in 0..if j < n1 { n1 } else { n } {
                    acc.fma(&gcol[c * MS + i], &gcol[c * MS + j]);
                }
                if i >= n1 {
                    let (bi, ki) = (&dm.b22[i - n1], dm.kb22[i - n1]);
                    acc.mac(bi, ki, &hv[j]);
                    if j >= n1 {
                        let (bj, kj) = (&dm.b22[j - n1], dm.kb22[j - n1]);
                        acc.mac(bj, kj, &hv[i]);
                        acc.mac(bj, kj, &D::mul_k(bi, ki, &var_v));
                    }
                }
                pcov[i * LX + j] = acc;
            }
            pcov[n * LX + i] = if i >= n1 { hv[i] + D::mul_k(&dm.b22[i - n1], dm.kb22[i - n1], &var_v) } else { hv[i] };
        }
        pcov[n * LX + n] = var_v;
        // the scale of the pivot tolerance: the largest predicted variance, o(k)'s included
        let o_mean: f64 = sig_o[..ns].iter().sum::<f64>() * w;
        let mut var_o = 0.0;
        for s in 0..ns {
            let dev = sig_o[s] - o_mean;
            var_o += w * dev * dev;
        }
        scale = var_o;
        for i in 0..l {
            for j in 0..i {
                pcov[j * LX + i] = pcov[i * LX + j];
            }
            scale = scale.max(pcov[i * LX + i].v);
        }
        tol = PIVOT_RTOL * scale;
        trunc_from = n;
        // ---- the update with the observed components of y = C x ----
        let obs = Observed::of(yk);
        let idx = obs.indices();
        let mo = idx.len();
        if mo == 0 {
            mean = pm;
            for i in 0..l {
                cov[i * LX..i * LX + l].copy_from_slice(&pcov[i * LX..i * LX + l]);
            }
            nan_row(&mut out, k);
        } else {
            // G = P- C_o' (l x mo), S = C_o G_x + R_oo, e = y_o - C_o x-
            let mut e = [z; MO];
            let mut sm = [z; MO * MO];
            for (a, &ia) in idx.iter().enumerate() {
                for i in 0..l {
                    let mut acc = z;
                    for q in 0..n {
                        acc.mac(&dm.c[ia * n + q], dm.kc[ia * n + q], &pcov[i * LX + q]);
                    }
                    g[i * MO + a] = acc;
                }
                let mut cx = z;
                for q in 0..n {
                    cx.mac(&dm.c[ia * n + q], dm.kc[ia * n + q], &pm[q]);
                }
                e[a] = D::c(yk[ia]) - cx;
            }
            for (a, &ia) in idx.iter().enumerate() {
                for (b, &ib) in idx.iter().enumerate() {
                    let mut acc = dm.r[ia * p + ib];
                    for q in 0..n {
                        acc.mac(&dm.c[ia * n + q], dm.kc[ia * n + q], &g[q * MO + b]);
                    }
                    sm[a * MO + b] = acc;
                }
            }
            // S = L_S L_S' (S is positive definite: R is)
            let mut ls = [z; MO * MO];
            for j in 0..mo {
                let mut dj = sm[j * MO + j];
                for q in 0..j {
                    let v = ls[j * MO + q];
                    dj.fms(&v, &v);
                }
                if !(dj.v > 0.0) {
                    return Err(Error::NotPositiveDefinite { what: "innovation covariance S", step: k });
                }
                let root = dj.sqrt();
                ls[j * MO + j] = root;
                for i in j + 1..mo {
                    let mut v = sm[i * MO + j];
                    for q in 0..j {
                        let (a, b) = (ls[i * MO + q], ls[j * MO + q]);
                        v.fms(&a, &b);
                    }
                    ls[i * MO + j] = v / root;
                }
            }
            // H = G L_S^-T (l x mo): K = H L_S^-1, P = P- - H H', x = x- + H (L_S^-1 e)
            for i in 0..l {
                for a in 0..mo {
                    let mut v = g[i * MO + a];
                    for b in 0..a {
                        let (x, y) = (h[i * MO + b], ls[a * MO + b]);
                        v.fms(&x, &y);
                    }
                    h[i * MO + a] = v / ls[a * MO + a];
                }
            }
            let mut ze = [z; MO];
            for a in 0..mo {
                let mut v = e[a];
                for b in 0..a {
                    let (x, y) = (ls[a * MO + b], ze[b]);
                    v.fms(&x, &y);
                }
                ze[a] = v / ls[a * MO + a];
            }
            for i in 0..l {
                let mut xi = pm[i];
                for a in 0..mo {
                    xi.fma(&h[i * MO + a], &ze[a]);
                }
                mean[i] = xi;
                for j in 0..=i {
                    let mut v = pcov[i * LX + j];
                    for a in 0..mo {
                        let (x, y) = (h[i * MO + a], h[j * MO + a]);
                        v.fms(&x, &y);
                    }
                    cov[i * LX + j] = v;
                    cov[j * LX + i] = v;
                }
            }
            // the row: e and S on the full output vector, NaN where not observed
            nan_row(&mut out, k);
            for (a, &ia) in idx.iter().enumerate() {
                out.e[k * p + ia] = e[a].v;
                for c in 0..dirs {
                    out.de[(k * p + ia) * dirs + c] = e[a].d[c];
                }
                for (b, &ib) in idx.iter().enumerate() {
                    let v = sm[a * MO + b];
                    out.s[(k * p + ia) * p + ib] = v.v;
                    for c in 0..dirs {
                        out.ds[((k * p + ia) * p + ib) * dirs + c] = v.d[c];
                    }
                }
            }
            out.updated[k] = 1;
        }
        if !mean[..l].iter().all(|v| v.finite()) {
            let vals: [f64; LX] = core::array::from_fn(|i| mean[i].v);
            return Err(Error::diverged(m, "ukf", "estimate", k, &vals[..l]));
        }
        if !(0..l).all(|i| cov[i * LX + i].finite()) {
            return Err(Error::diverged(m, "ukf", "covariance", k, &[f64::INFINITY]));
        }
    }
    Ok(())
}

/// The clean system's output and its derivatives along the directions `t` (of its
/// entries and of the initial state, `t.x0`; `t.q`, `t.r`, `t.p0` are not used): u
/// (N), x0 (n); writes y (N x p) and dy (N x p x dirs). The recursion of
/// [`crate::clean_output_into`] (the direction-gated backlash, each branch taken by
/// the values), its outputs equal to rounding.
pub fn clean_output_tangent_into(m: &Model, t: &Tangents<'_>, u: &[f64], x0: &[f64], y: &mut [f64], dy: &mut [f64])
                                 -> Result<(), Error> {
    let (n, p, big_n, d) = (m.n(), m.p(), u.len(), t.dirs);
    t.check(m)?;
    check_len("x0", x0.len(), n)?;
    check_len("y", y.len(), big_n * p)?;
    check_len("dy", dy.len(), big_n * p * d)?;
    if let Some(index) = u.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "u", index });
    }
    if let Some(index) = x0.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "x0", index });
    }
    with_lanes!(d, clean_tangent(m, t, u, x0, y, dy))
}

fn clean_tangent<const M: usize>(m: &Model, t: &Tangents<'_>, u: &[f64], x0: &[f64], y: &mut [f64], dy: &mut [f64])
                                 -> Result<(), Error> {
    let (n1, n2, n, p, dirs) = (m.n1(), m.n2(), m.n(), m.p(), t.dirs);
    let dm = DualModel::<M>::new(m, t);
    let z = D::<M>::c(0.0);
    let mut x = [z; MS];
    let mut next = [z; MS];
    for i in 0..n {
        x[i] = D::seeded(x0[i], t.x0, n, i, dirs);
    }
    let mut v_prev = dm.bl[4];
    let mut o_prev = f64::NAN;
    for (k, &uk) in u.iter().enumerate() {
        let mut o = z;
        for q in 0..n1 {
            o.mac(&dm.c1[q], dm.kc1[q], &x[q]);
        }
        let op = if o_prev.is_nan() { o.v } else { o_prev };
        let v = dm.step(o, op, v_prev);
        for a in 0..p {
            let mut acc = z;
            for q in 0..n {
                acc.mac(&dm.c[a * n + q], dm.kc[a * n + q], &x[q]);
            }
            if !acc.finite() {
                return Err(Error::diverged(m, "simulate", "output", k, &[acc.v]));
            }
            // plus the output's offset, added only where it is non-zero (as simulate does)
            let c = m.offset()[a];
            y[k * p + a] = if c != 0.0 { acc.v + c } else { acc.v };
            dy[(k * p + a) * dirs..(k * p + a + 1) * dirs].copy_from_slice(&acc.d[..dirs]);
        }
        dm.transition(&x, uk, v, n1, n2, &mut next);
        x = next;
        if !x[..n].iter().all(|v| v.finite()) {
            let vals: [f64; MS] = core::array::from_fn(|i| x[i].v);
            return Err(Error::diverged(m, "simulate", "state", k + 1, &vals[..n]));
        }
        o_prev = o.v;
        v_prev = v;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::{estimate_into, Method};
    use crate::model::tests::paper_sim;
    use crate::model::ModelSpec;
    use crate::simulate::clean_output_into;
    use crate::step::EstimateOut;

    const N: usize = 300;

    fn record() -> ([f64; N], [f64; N]) {
        let u: [f64; N] = core::array::from_fn(|k| 5.0 * (0.05 * k as f64).sin() + if k % 37 < 18 { 1.0 } else { -1.0 });
        let y: [f64; N] = core::array::from_fn(|k| if k % 23 == 7 { f64::NAN } else { 0.3 * (0.05 * k as f64 - 0.5).sin() });
        (u, y)
    }

    fn prior() -> ([f64; 4], [f64; 16]) {
        let mut p0 = [0.0; 16];
        for i in 0..4 {
            p0[i * 4 + i] = 1e-2;
        }
        ([0.1, -0.2, 0.05, 0.0], p0)
    }

    /// The lean run's e, S are the ukf's estimate rows, bit for bit.
    #[test]
    fn innovations_equal_estimate() {
        let m = paper_sim();
        let (u, y) = record();
        let (x0, p0) = prior();
        let (mut x, mut p, mut zone, mut v, mut upd, mut e, mut s) =
            ([0.0; N * 4], [0.0; N * 16], [0u8; N], [0.0; N], [0u8; N], [0.0; N], [0.0; N]);
        let out = EstimateOut { x: &mut x, p: &mut p, zone: &mut zone, v: &mut v, updated: &mut upd, innovation: &mut e,
                                innovation_cov: &mut s };
        estimate_into(&m, Method::Ukf, &u, &y, &x0, &p0, out).unwrap();
        let (mut e2, mut s2, mut upd2) = ([0.0; N], [0.0; N], [0u8; N]);
        ukf_innovations_into(&m, &u, &y, &x0, &p0, &mut e2, &mut s2, &mut upd2).unwrap();
        assert_eq!(upd, upd2);
        for k in 0..N {
            assert_eq!(e[k].to_bits(), e2[k].to_bits(), "e at {k}");
            assert_eq!(s[k].to_bits(), s2[k].to_bits(), "S at {k}");
        }
    }

    /// The tangent run's values are the ukf's to rounding (covariance form against
    /// square-root form).
    #[test]
    fn tangent_values_equal_ukf() {
        let m = paper_sim();
        let (u, y) = record();
        let (x0, p0) = prior();
        let (mut e, mut s, mut upd) = ([0.0; N], [0.0; N], [0u8; N]);
        ukf_innovations_into(&m, &u, &y, &x0, &p0, &mut e, &mut s, &mut upd).unwrap();
        let zeros = [0.0; 64];
        let t = Tangents { dirs: 1, a11: &zeros[..4], b11: &zeros[..2], c1: &zeros[..2], backlash: &zeros[..5],
                           a22: &zeros[..4], b22: &zeros[..2], c: &zeros[..4], q: &zeros[..16], r: &zeros[..1],
                           x0: &zeros[..4], p0: &zeros[..16] };
        let (mut e2, mut s2, mut de, mut ds, mut upd2) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N], [0u8; N]);
        ukf_tangent_into(&m, &t, &u, &y, &x0, &p0,
                         TangentOut { e: &mut e2, s: &mut s2, de: &mut de, ds: &mut ds, updated: &mut upd2 }).unwrap();
        assert_eq!(upd, upd2);
        for k in 0..N {
            if upd[k] == 0 {
                assert!(e2[k].is_nan() && s2[k].is_nan());
                continue;
            }
            assert!((e[k] - e2[k]).abs() <= 1e-9 * (1.0 + e[k].abs()), "e at {k}: {} {}", e[k], e2[k]);
            assert!((s[k] - s2[k]).abs() <= 1e-9 * s[k], "S at {k}: {} {}", s[k], s2[k]);
            assert_eq!(de[k], 0.0);
            assert_eq!(ds[k], 0.0);
        }
    }

    /// The paper-sim model moved by s along one of three directions, and the prior with
    /// it: 0 moves a11[1] (a zero entry), a22[2] and b11[0]; 1 the backlash's d1, m2 and
    /// b22[0] (a one of the normalisation); 2 Q, R, x0[0] and P0.
    fn moved(dir: usize, s: f64) -> (Model, [f64; 4], [f64; 16]) {
        let (mut a11, mut b11, mut a22, mut b22) = ([0.25, 0.0, 0.1, 0.75], [0.05, 0.0], [0.5, 0.0, 0.3, 0.4], [0.9, 0.0]);
        let mut bl = Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 };
        let (mut q, mut r) = ([0.0; 16], [0.0002]);
        let (mut x0, mut p0) = prior();
        let sd = [0.0, 1.0, 2.0, 0.5];
        for i in 0..4 {
            q[i * 4 + i] = 0.005 * (1.0 + if dir == 2 { 0.5 * sd[i] * s } else { 0.0 });
        }
        match dir {
            0 => {
                a11[1] += s;
                a22[2] += 0.5 * s;
                b11[0] += s;
            }
            1 => {
                bl.d1 += s;
                bl.m2 -= 0.5 * s;
                b22[0] += s;
            }
            _ => {
                r[0] += 0.0003 * s;
                x0[0] += s;
                for i in 0..4 {
                    p0[i * 4 + i] += 0.01 * sd[i] * s;
                }
            }
        }
        let m = Model::new(&ModelSpec { n1: 2, n2: 2, p: 1, p1: 0, a11: &a11, b11: &b11, c1: &[0.4, 0.5], backlash: bl,
                                        a22: &a22, b22: &b22, cy1: &[], c2: &[0.3, 0.2], offset: &[0.0], q: &q, r: &r })
            .unwrap();
        (m, x0, p0)
    }

    /// -log L (without its constant) from e, S rows (p = 1), and its derivative along
    /// `c` from de, dS (dirs per row).
    fn neg_log_l(e: &[f64], s: &[f64], upd: &[u8]) -> f64 {
        (0..e.len()).filter(|&k| upd[k] == 1).map(|k| 0.5 * (e[k] * e[k] / s[k] + s[k].ln())).sum()
    }

    /// The tangent run's derivatives are those of the ukf's own -log L by central
    /// differences, along directions through a zero entry, a constant one, the
    /// backlash, the noise and the prior (all three at once: M = 4 with one lane
    /// unused).
    #[test]
    fn tangent_derivatives_match_central_differences() {
        let (u, y) = record();
        let (m, x0, p0) = moved(0, 0.0);
        // the directions' derivatives of every entry, by differences of `moved` (it is
        // linear in s, so these are exact up to rounding)
        let mut t_arrays = [[0.0; 48]; 11];
        let dirs = 3;
        let mut lens = [0usize; 11];
        for dir in 0..dirs {
            let (a, xa, pa) = moved(dir, 1.0);
            let b: &Backlash = a.backlash();
            let b0: &Backlash = m.backlash();
            let pieces: [&[f64]; 11] = [&a.a11[..4], &a.b11[..2], &a.c1[..2],
                &[b.m1 - b0.m1, b.m2 - b0.m2, b.d1 - b0.d1, b.d2 - b0.d2, b.v0 - b0.v0], &a.a22[..4], &a.b22[..2], a.c(),
                a.q(), a.r(), &xa, &pa];
            let base: [&[f64]; 11] = [&m.a11[..4], &m.b11[..2], &m.c1[..2], &[0.0; 5], &m.a22[..4], &m.b22[..2], m.c(),
                                      m.q(), m.r(), &x0, &p0];
            for f in 0..11 {
                let len = pieces[f].len();
                lens[f] = len;
                for i in 0..len {
                    t_arrays[f][dir * len + i] = pieces[f][i] - if f == 3 { 0.0 } else { base[f][i] };
                }
            }
        }
        let dir = |f: usize| &t_arrays[f][..dirs * lens[f]];
        let t = Tangents { dirs, a11: dir(0), b11: dir(1), c1: dir(2), backlash: dir(3), a22: dir(4), b22: dir(5), c: dir(6),
                           q: dir(7), r: dir(8), x0: dir(9), p0: dir(10) };
        let (mut e, mut s, mut de, mut ds, mut upd) = ([0.0; N], [0.0; N], [0.0; N * 3], [0.0; N * 3], [0u8; N]);
        ukf_tangent_into(&m, &t, &u, &y, &x0, &p0,
                         TangentOut { e: &mut e, s: &mut s, de: &mut de, ds: &mut ds, updated: &mut upd }).unwrap();
        for c in 0..dirs {
            // d(-log L) = sum e de / S + (1 - e^2 / S) dS / (2 S)
            let analytic: f64 = (0..N).filter(|&k| upd[k] == 1)
                .map(|k| e[k] * de[k * dirs + c] / s[k] + 0.5 * (1.0 - e[k] * e[k] / s[k]) * ds[k * dirs + c] / s[k])
                .sum();
            let h = 1e-6;
            let run = |sg: f64| {
                let (mm, xx, pp) = moved(c, sg * h);
                let (mut e, mut s, mut upd) = ([0.0; N], [0.0; N], [0u8; N]);
                ukf_innovations_into(&mm, &u, &y, &xx, &pp, &mut e, &mut s, &mut upd).unwrap();
                neg_log_l(&e, &s, &upd)
            };
            let numeric = (run(1.0) - run(-1.0)) / (2.0 * h);
            assert!(analytic.abs() > 1.0, "direction {c}: a derivative too small to test ({analytic})");
            assert!((analytic - numeric).abs() <= 1e-6 * analytic.abs(), "direction {c}: {analytic} against {numeric}");
        }
    }

    /// An output offset c is taken off y in the tangent run as in the filters: the run
    /// with c on y + c gives the run without c on y (to rounding: y + c - c is y to an ulp, and the
    /// state's mean, through the play operator, reaches S), and the
    /// clean output's tangent run adds c.
    #[test]
    fn tangent_runs_take_the_offset() {
        let plain = paper_sim();
        let mut shifted = plain.clone();
        shifted.offset[0] = 0.7;
        let (u, y) = record();
        let y_c: [f64; N] = core::array::from_fn(|k| y[k] + 0.7);
        let (x0, p0) = prior();
        let zeros = [0.0; 64];
        let mut b = [0.0; 5];
        b[2] = 1.0; // along d1
        let t = Tangents { dirs: 1, a11: &zeros[..4], b11: &zeros[..2], c1: &zeros[..2], backlash: &b,
                           a22: &zeros[..4], b22: &zeros[..2], c: &zeros[..4], q: &zeros[..16], r: &zeros[..1],
                           x0: &zeros[..4], p0: &zeros[..16] };
        let run = |m: &Model, y: &[f64]| {
            let (mut e, mut s, mut de, mut ds, mut upd) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N], [0u8; N]);
            ukf_tangent_into(m, &t, &u, y, &x0, &p0,
                             TangentOut { e: &mut e, s: &mut s, de: &mut de, ds: &mut ds, updated: &mut upd }).unwrap();
            (e, s, de, upd)
        };
        let (e0, s0, de0, upd0) = run(&plain, &y);
        let (e1, s1, de1, upd1) = run(&shifted, &y_c);
        assert_eq!(upd0, upd1);
        for k in 0..N {
            if upd0[k] == 0 {
                continue;
            }
            assert!((e0[k] - e1[k]).abs() <= 1e-12, "e at {k}: {} {}", e0[k], e1[k]);
            assert!((s0[k] - s1[k]).abs() <= 1e-12 * s0[k], "S at {k}");
            assert!((de0[k] - de1[k]).abs() <= 1e-9 * (1.0 + de0[k].abs()), "de at {k}");
        }
        let (mut y0, mut dy0, mut y1, mut dy1) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N]);
        clean_output_tangent_into(&plain, &t, &u, &x0, &mut y0, &mut dy0).unwrap();
        clean_output_tangent_into(&shifted, &t, &u, &x0, &mut y1, &mut dy1).unwrap();
        for k in 0..N {
            assert_eq!((y0[k] + 0.7).to_bits(), y1[k].to_bits(), "clean y at {k}");
            assert_eq!(dy0[k].to_bits(), dy1[k].to_bits(), "clean dy at {k}");
        }
    }

    /// The clean output's tangent run gives clean_output_into's values.
    #[test]
    fn clean_tangent_values() {
        let m = paper_sim();
        let (u, _) = record();
        let x0 = [0.0; 4];
        let mut y = [0.0; N];
        clean_output_into(&m, &u, &x0, &mut y).unwrap();
        let zeros = [0.0; 64];
        let t = Tangents { dirs: 2, a11: &zeros[..8], b11: &zeros[..4], c1: &zeros[..4], backlash: &zeros[..10],
                           a22: &zeros[..8], b22: &zeros[..4], c: &zeros[..8], q: &zeros[..32], r: &zeros[..2],
                           x0: &zeros[..8], p0: &zeros[..32] };
        let (mut y2, mut dy) = ([0.0; N], [0.0; 2 * N]);
        clean_output_tangent_into(&m, &t, &u, &x0, &mut y2, &mut dy).unwrap();
        for k in 0..N {
            assert!((y[k] - y2[k]).abs() <= 1e-12 * (1.0 + y[k].abs()), "y at {k}");
        }
    }

    /// A wrong number of directions or a tangent of the wrong length is an error
    /// naming it.
    #[test]
    fn bad_tangents() {
        let m = paper_sim();
        let zeros = [0.0; 64];
        let mut t = Tangents { dirs: 1, a11: &zeros[..4], b11: &zeros[..2], c1: &zeros[..2], backlash: &zeros[..5],
                               a22: &zeros[..4], b22: &zeros[..2], c: &zeros[..4], q: &zeros[..16], r: &zeros[..1],
                               x0: &zeros[..4], p0: &zeros[..16] };
        t.b22 = &zeros[..3];
        let (mut y, mut dy) = ([0.0; 4], [0.0; 4]);
        let err = clean_output_tangent_into(&m, &t, &[0.0; 4], &[0.0; 4], &mut y, &mut dy).unwrap_err();
        assert_eq!(err, Error::Dimension { field: "db22", expected: 2, got: 3 });
        t.b22 = &zeros[..2];
        t.dirs = 0;
        assert!(matches!(clean_output_tangent_into(&m, &t, &[0.0; 4], &[0.0; 4], &mut y, &mut dy),
                         Err(Error::TooLarge { field: "directions", .. })));
    }
}
