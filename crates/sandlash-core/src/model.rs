//! The sandwich system and its switched pseudo-linear model, eqs. (1), (2), (8)-(11),
//! notes §1 and §3.

use crate::real::Real;
use crate::backlash::{Backlash, Zone};
use crate::error::Error;
use crate::linalg;
use crate::real::ASYMMETRY_TOL;
use crate::{MAX_OUTPUTS, MAX_STATES};

const MS: usize = MAX_STATES;
const MO: usize = MAX_OUTPUTS;

/// A borrowed, unchecked description of a sandwich system: row-major matrices with
/// their dimensions. [`Model::new`] checks it and builds the switched model once.
#[derive(Debug, Clone, Copy)]
pub struct ModelSpec<'a> {
    /// Order of L1.
    pub n1: usize,
    /// Order of L2.
    pub n2: usize,
    /// Number of measured outputs, all of them: the p1 rows over L1's state first,
    /// then the p - p1 rows over L2's state.
    pub p: usize,
    /// Number of outputs that measure L1's state (a motor encoder), 0 <= p1 <= p. The
    /// paper has p1 = 0.
    pub p1: usize,
    /// L1 state matrix A11, n1 x n1.
    pub a11: &'a [Real],
    /// L1 input vector B11, n1.
    pub b11: &'a [Real],
    /// L1 output row C1, n1 (o = C1 x1).
    pub c1: &'a [Real],
    /// The backlash between L1 and L2.
    pub backlash: Backlash,
    /// L2 state matrix A22, n2 x n2.
    pub a22: &'a [Real],
    /// L2 input vector B22, n2.
    pub b22: &'a [Real],
    /// L1 output rows Cy1, p1 x n1: y_i = Cy1_i x1 for i < p1 (a motor encoder has
    /// Cy1 = C1, it measures o). Empty when p1 = 0.
    pub cy1: &'a [Real],
    /// L2 output matrix C2, (p - p1) x n2.
    pub c2: &'a [Real],
    /// The constant offset c of each output, p values: y = C x + c + e (an encoder's
    /// zero). Zeros in the paper.
    pub offset: &'a [Real],
    /// Process noise covariance Q on the whole state, n x n (n = n1 + n2).
    pub q: &'a [Real],
    /// Measurement noise covariance R, p x p.
    pub r: &'a [Real],
}

/// A checked sandwich system with its switched model precomputed (notes §3, §6).
#[derive(Debug, Clone)]
pub struct Model {
    pub(crate) n1: usize,
    pub(crate) n2: usize,
    pub(crate) p: usize,
    pub(crate) p1: usize,
    pub(crate) backlash: Backlash,
    // the blocks, compact row-major
    pub(crate) a11: [Real; MS * MS],
    pub(crate) b11: [Real; MS],
    pub(crate) c1: [Real; MS],
    pub(crate) a22: [Real; MS * MS],
    pub(crate) b22: [Real; MS],
    // C2, (p - p1) x n2
    pub(crate) c2: [Real; MO * MS],
    // Cy1, p1 x n1
    pub(crate) cy1: [Real; MO * MS],
    // the output offset c, p
    pub(crate) offset: [Real; MO],
    // the columns of C over x2, p x n2: zero rows for the L1 outputs, then C2 (what
    // the rbpf's Kalman part on x2 measures)
    pub(crate) c_x2: [Real; MO * MS],
    // the switched model on x = [x1; x2], n x n etc.
    pub(crate) a_zone: [[Real; MS * MS]; 3],
    pub(crate) a_kf: [Real; MS * MS],
    pub(crate) b: [Real; MS],
    pub(crate) c: [Real; MO * MS],
    pub(crate) eta1: [Real; MS],
    pub(crate) eta2: [Real; MS],
    pub(crate) eta3: [Real; MS],
    pub(crate) q: [Real; MS * MS],
    pub(crate) r: [Real; MO * MO],
    // lower-triangular factors L L' of Q (zero columns where Q is singular) and of R
    pub(crate) lq: [Real; MS * MS],
    pub(crate) lr: [Real; MO * MO],
}

fn check_len(field: &'static str, a: &[Real], expected: usize) -> Result<(), Error> {
    if a.len() != expected {
        return Err(Error::Dimension { field, expected, got: a.len() });
    }
    if let Some(index) = a.iter().position(|x| !x.is_finite()) {
        return Err(Error::NonFinite { field, index });
    }
    Ok(())
}

impl Model {
    /// Checks `spec` and builds the switched model.
    ///
    /// Checked here: dimensions and capacity, finiteness, the backlash parameters,
    /// Q symmetric with a non-negative diagonal, R symmetric positive definite.
    /// (Positive semidefiniteness of Q needs an eigen-decomposition; the Python layer
    /// checks it.)
    pub fn new(spec: &ModelSpec<'_>) -> Result<Model, Error> {
        let (n1, n2, p) = (spec.n1, spec.n2, spec.p);
        // saturating: a caller's huge n1 or n2 is refused below as too large, not an overflow
        let n = n1.saturating_add(n2);
        if n1 == 0 {
            return Err(Error::Invalid { field: "n1", reason: "must be at least 1" });
        }
        if n2 == 0 {
            return Err(Error::Invalid { field: "n2", reason: "must be at least 1" });
        }
        if p == 0 {
            return Err(Error::Invalid { field: "p", reason: "must be at least 1" });
        }
        if spec.p1 > p {
            return Err(Error::Invalid { field: "p1", reason: "must be at most p (the L1-side outputs are among the p)" });
        }
        if n > MS {
            return Err(Error::TooLarge { field: "n1 + n2", max: MS, got: n });
        }
        if p > MO {
            return Err(Error::TooLarge { field: "p", max: MO, got: p });
        }
        check_len("A11", spec.a11, n1 * n1)?;
        check_len("B11", spec.b11, n1)?;
        check_len("C1", spec.c1, n1)?;
        check_len("A22", spec.a22, n2 * n2)?;
        check_len("B22", spec.b22, n2)?;
        let p1 = spec.p1;
        check_len("Cy1", spec.cy1, p1 * n1)?;
        check_len("C2", spec.c2, (p - p1) * n2)?;
        check_len("offset", spec.offset, p)?;
        check_len("Q", spec.q, n * n)?;
        check_len("R", spec.r, p * p)?;
        let bl = spec.backlash;
        let backlash = Backlash::new(bl.m1, bl.m2, bl.d1, bl.d2, bl.v0)?;
        if linalg::relative_asymmetry(spec.q, n) > ASYMMETRY_TOL {
            return Err(Error::Invalid { field: "Q", reason: "must be symmetric" });
        }
        if (0..n).any(|i| spec.q[i * n + i] < 0.0) {
            return Err(Error::Invalid { field: "Q", reason: "must have a non-negative diagonal" });
        }
        if linalg::relative_asymmetry(spec.r, p) > ASYMMETRY_TOL {
            return Err(Error::Invalid { field: "R", reason: "must be symmetric" });
        }
        let mut lr = [0.0; MO * MO];
        if !linalg::cholesky(spec.r, p, &mut lr) {
            return Err(Error::Invalid { field: "R", reason: "must be positive definite" });
        }
        let mut lq = [0.0; MS * MS];
        if !linalg::psd_factor(spec.q, n, &mut lq) {
            return Err(Error::Invalid { field: "Q", reason: "must be positive semidefinite" });
        }

        let mut m = Model {
            n1,
            n2,
            p,
            p1,
            backlash,
            a11: [0.0; MS * MS],
            b11: [0.0; MS],
            c1: [0.0; MS],
            a22: [0.0; MS * MS],
            b22: [0.0; MS],
            c2: [0.0; MO * MS],
            cy1: [0.0; MO * MS],
            offset: [0.0; MO],
            c_x2: [0.0; MO * MS],
            a_zone: [[0.0; MS * MS]; 3],
            a_kf: [0.0; MS * MS],
            b: [0.0; MS],
            c: [0.0; MO * MS],
            eta1: [0.0; MS],
            eta2: [0.0; MS],
            eta3: [0.0; MS],
            q: [0.0; MS * MS],
            r: [0.0; MO * MO],
            lq,
            lr,
        };
        m.a11[..n1 * n1].copy_from_slice(spec.a11);
        m.b11[..n1].copy_from_slice(spec.b11);
        m.c1[..n1].copy_from_slice(spec.c1);
        m.a22[..n2 * n2].copy_from_slice(spec.a22);
        m.b22[..n2].copy_from_slice(spec.b22);
        m.c2[..(p - p1) * n2].copy_from_slice(spec.c2);
        m.cy1[..p1 * n1].copy_from_slice(spec.cy1);
        m.offset[..p].copy_from_slice(spec.offset);
        m.q[..n * n].copy_from_slice(spec.q);
        m.r[..p * p].copy_from_slice(spec.r);

        // A_i = [[A11, 0], [A21_i, A22]], A21_1 = m1 B22 C1, A21_2 = 0, A21_3 = m2 B22 C1 (9)
        // and the KF's cascade with v = o: A21 = B22 C1 (notes §6)
        let factors = [backlash.m1, 0.0, backlash.m2, 1.0];
        for (z, &f) in factors.iter().enumerate() {
            let a = if z < 3 { &mut m.a_zone[z] } else { &mut m.a_kf };
            for i in 0..n1 {
                for j in 0..n1 {
                    a[i * n + j] = spec.a11[i * n1 + j];
                }
            }
            for i in 0..n2 {
                for j in 0..n1 {
                    a[(n1 + i) * n + j] = f * spec.b22[i] * spec.c1[j];
                }
                for j in 0..n2 {
                    a[(n1 + i) * n + n1 + j] = spec.a22[i * n2 + j];
                }
            }
        }
        // B = [B11; 0]; C = [[Cy1, 0], [0, C2]], the L1 rows first (eq. (10) is the
        // paper's p1 = 0: C = [0, C2])
        m.b[..n1].copy_from_slice(spec.b11);
        for i in 0..p1 {
            for j in 0..n1 {
                m.c[i * n + j] = spec.cy1[i * n1 + j];
            }
        }
        for i in p1..p {
            for j in 0..n2 {
                m.c[i * n + n1 + j] = spec.c2[(i - p1) * n2 + j];
                m.c_x2[i * n2 + j] = spec.c2[(i - p1) * n2 + j];
            }
        }
        // eta_i = [0; theta_i]: theta_1 = -m1 D1 B22, theta_2 = B22 v(k-1), theta_3 = m2 D2 B22
        for i in 0..n2 {
            m.eta1[n1 + i] = -backlash.m1 * backlash.d1 * spec.b22[i];
            m.eta2[n1 + i] = spec.b22[i];
            m.eta3[n1 + i] = backlash.m2 * backlash.d2 * spec.b22[i];
        }
        Ok(m)
    }

    /// Order of L1.
    pub fn n1(&self) -> usize {
        self.n1
    }
    /// Order of L2.
    pub fn n2(&self) -> usize {
        self.n2
    }
    /// Number of states n = n1 + n2.
    pub fn n(&self) -> usize {
        self.n1 + self.n2
    }
    /// Number of outputs p (all of them).
    pub fn p(&self) -> usize {
        self.p
    }
    /// Number of outputs over L1's state, p1 (the first p1 of the p).
    pub fn p1(&self) -> usize {
        self.p1
    }
    /// Cy1, p1 x n1: the rows of the L1-side outputs over x1.
    pub fn cy1(&self) -> &[Real] {
        &self.cy1[..self.p1 * self.n1]
    }
    /// C2, (p - p1) x n2: the rows of the L2-side outputs over x2.
    pub fn c2(&self) -> &[Real] {
        &self.c2[..(self.p - self.p1) * self.n2]
    }
    /// The output offset c, p values (y = C x + c + e).
    pub fn offset(&self) -> &[Real] {
        &self.offset[..self.p]
    }
    /// `y - c`, the measurement without its offset, in the first p entries of the
    /// result (a NaN, a missing component, stays NaN). Every measurement update
    /// works on it, so that its innovation is y - C x - c. Subtracting a zero offset
    /// changes no bit of y (x - 0.0 is x for every x, -0.0 included).
    #[inline(always)]
    pub(crate) fn debias(&self, y: &[Real]) -> [Real; MO] {
        let mut out = [0.0; MO];
        for (i, v) in y.iter().take(MO).enumerate() {
            out[i] = v - self.offset[i];
        }
        out
    }
    /// The backlash.
    pub fn backlash(&self) -> &Backlash {
        &self.backlash
    }
    /// A_i of zone `zone` (n x n, row-major), eq. (11).
    pub fn a(&self, zone: Zone) -> &[Real] {
        let n = self.n();
        &self.a_zone[zone as usize - 1][..n * n]
    }
    /// The conventional KF's state matrix, the cascade with the backlash as identity.
    pub fn a_kf(&self) -> &[Real] {
        let n = self.n();
        &self.a_kf[..n * n]
    }
    /// B = [B11; 0].
    pub fn b(&self) -> &[Real] {
        &self.b[..self.n()]
    }
    /// C = [[Cy1, 0], [0, C2]], p x n: the p1 L1-side rows first ([0, C2] when
    /// p1 = 0, eq. (10)).
    pub fn c(&self) -> &[Real] {
        &self.c[..self.p * self.n()]
    }
    /// eta_1 (zone 1).
    pub fn eta1(&self) -> &[Real] {
        &self.eta1[..self.n()]
    }
    /// The vector that multiplies v(k-1) in eta_2 (zone 2): [0; B22].
    pub fn eta2(&self) -> &[Real] {
        &self.eta2[..self.n()]
    }
    /// eta_3 (zone 3).
    pub fn eta3(&self) -> &[Real] {
        &self.eta3[..self.n()]
    }
    /// Q, n x n.
    pub fn q(&self) -> &[Real] {
        let n = self.n();
        &self.q[..n * n]
    }
    /// R, p x p.
    pub fn r(&self) -> &[Real] {
        &self.r[..self.p * self.p]
    }
    /// A lower-triangular factor L of Q (L L' = Q; a zero column where Q is singular),
    /// n x n: the process noise of the square-root filters.
    pub fn q_factor(&self) -> &[Real] {
        let n = self.n();
        &self.lq[..n * n]
    }
    /// The Cholesky factor of R, p x p.
    pub fn r_factor(&self) -> &[Real] {
        &self.lr[..self.p * self.p]
    }
    /// The spectral radii of A11 (L1) and A22 (L2): a block is asymptotically stable
    /// when its radius is below 1. Computed on demand (by repeated squaring, to a few
    /// digits), for the messages of [`Error::Diverged`].
    pub fn spectral_radii(&self) -> [Real; 2] {
        let mut work = [0.0; 2 * MS * MS];
        let (n1, n2) = (self.n1, self.n2);
        [
            linalg::spectral_radius(&self.a11[..n1 * n1], n1, &mut work[..2 * n1 * n1]),
            linalg::spectral_radius(&self.a22[..n2 * n2], n2, &mut work[..2 * n2 * n2]),
        ]
    }
}

#[cfg(all(test, not(feature = "f32")))]
pub(crate) mod tests {
    use super::*;

    /// paper-sim, notes §8 (eqs. 15-21).
    pub(crate) fn paper_sim() -> Model {
        let q = {
            let mut q = [0.0; 16];
            for i in 0..4 {
                q[i * 4 + i] = 0.005;
            }
            q
        };
        Model::new(&ModelSpec {
            n1: 2,
            n2: 2,
            p: 1,
            p1: 0,
            a11: &[0.25, 0.0, 0.1, 0.75],
            b11: &[0.05, 0.0],
            c1: &[0.4, 0.5],
            backlash: Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 },
            a22: &[0.5, 0.0, 0.3, 0.4],
            b22: &[0.9, 0.0],
            cy1: &[],
            c2: &[0.3, 0.2],
            offset: &[0.0],
            q: &q,
            r: &[0.0002],
        })
        .unwrap()
    }

    fn close(a: &[Real], b: &[Real]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn paper_check_values() {
        // paper section 4, eq. (20) and the lines after it
        let m = paper_sim();
        assert!(close(&m.a(Zone::Rising)[8..12], &[0.288, 0.36, 0.5, 0.0]));
        assert!(close(&m.a(Zone::Falling)[8..12], &[0.36, 0.45, 0.5, 0.0]));
        assert!(close(&m.a(Zone::Memory)[8..12], &[0.0, 0.0, 0.5, 0.0]));
        assert!(close(m.eta1(), &[0.0, 0.0, -0.0072, 0.0]));
        assert!(close(m.eta3(), &[0.0, 0.0, 0.027, 0.0]));
        assert!(close(m.eta2(), &[0.0, 0.0, 0.9, 0.0]));
        assert!(close(m.c(), &[0.0, 0.0, 0.3, 0.2]));
    }

    #[test]
    fn rejects_bad_specs() {
        let good = paper_sim();
        let q = good.q;
        let spec = ModelSpec {
            n1: 2,
            n2: 2,
            p: 1,
            p1: 0,
            a11: &[0.25, 0.0, 0.1, 0.75],
            b11: &[0.05, 0.0],
            c1: &[0.4, 0.5],
            backlash: good.backlash,
            a22: &[0.5, 0.0, 0.3, 0.4],
            b22: &[0.9, 0.0],
            cy1: &[],
            c2: &[0.3, 0.2],
            offset: &[0.0],
            q: &q[..16],
            r: &[0.0002],
        };
        assert!(Model::new(&spec).is_ok());
        let e = Model::new(&ModelSpec { c2: &[0.3], ..spec }).unwrap_err();
        assert_eq!(e, Error::Dimension { field: "C2", expected: 2, got: 1 });
        let e = Model::new(&ModelSpec { r: &[0.0], ..spec }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "R", .. }));
        let e = Model::new(&ModelSpec { n1: 15, ..spec }).unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }));
        let e = Model::new(&ModelSpec { b11: &[Real::INFINITY, 0.0], ..spec }).unwrap_err();
        assert_eq!(e, Error::NonFinite { field: "B11", index: 0 });
        let e = Model::new(&ModelSpec { offset: &[], ..spec }).unwrap_err();
        assert_eq!(e, Error::Dimension { field: "offset", expected: 1, got: 0 });
        // a motor-encoder row: p = 2, p1 = 1, Cy1 1 x n1, C2 1 x n2
        let two = ModelSpec { p: 2, p1: 1, cy1: &[0.4, 0.5], offset: &[1.5, -2.0], r: &[0.0002, 0.0, 0.0, 0.0002], ..spec };
        let m = Model::new(&two).unwrap();
        assert!(close(m.c(), &[0.4, 0.5, 0.0, 0.0, 0.0, 0.0, 0.3, 0.2]));
        assert_eq!((m.p(), m.p1()), (2, 1));
        assert!(close(m.offset(), &[1.5, -2.0]));
        assert!(close(&m.debias(&[2.0, 0.0])[..2], &[0.5, 2.0]));
        let e = Model::new(&ModelSpec { cy1: &[0.4], ..two }).unwrap_err();
        assert_eq!(e, Error::Dimension { field: "Cy1", expected: 2, got: 1 });
        let e = Model::new(&ModelSpec { c2: &[0.3, 0.2, 0.1, 0.0], ..two }).unwrap_err();
        assert_eq!(e, Error::Dimension { field: "C2", expected: 2, got: 4 });
        let e = Model::new(&ModelSpec { p1: 3, ..two }).unwrap_err();
        assert!(matches!(e, Error::Invalid { field: "p1", .. }));
        // only a motor encoder: p = p1 = 1, no L2 rows
        let motor = ModelSpec { p: 1, p1: 1, cy1: &[0.4, 0.5], c2: &[], ..spec };
        assert!(close(Model::new(&motor).unwrap().c(), &[0.4, 0.5, 0.0, 0.0]));
    }
}
