//! The sandwich system and its switched pseudo-linear model, eqs. (1), (2), (8)-(11),
//! notes §1 and §3.

use crate::backlash::{Backlash, Zone};
use crate::error::Error;
use crate::linalg;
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
    /// Number of measured outputs.
    pub p: usize,
    /// L1 state matrix A11, n1 x n1.
    pub a11: &'a [f64],
    /// L1 input vector B11, n1.
    pub b11: &'a [f64],
    /// L1 output row C1, n1 (o = C1 x1).
    pub c1: &'a [f64],
    /// The backlash between L1 and L2.
    pub backlash: Backlash,
    /// L2 state matrix A22, n2 x n2.
    pub a22: &'a [f64],
    /// L2 input vector B22, n2.
    pub b22: &'a [f64],
    /// L2 output matrix C2, p x n2.
    pub c2: &'a [f64],
    /// Process noise covariance Q on the whole state, n x n (n = n1 + n2).
    pub q: &'a [f64],
    /// Measurement noise covariance R, p x p.
    pub r: &'a [f64],
}

/// A checked sandwich system with its switched model precomputed (notes §3, §6).
#[derive(Debug, Clone)]
pub struct Model {
    pub(crate) n1: usize,
    pub(crate) n2: usize,
    pub(crate) p: usize,
    pub(crate) backlash: Backlash,
    // the blocks, compact row-major
    pub(crate) a11: [f64; MS * MS],
    pub(crate) b11: [f64; MS],
    pub(crate) c1: [f64; MS],
    pub(crate) a22: [f64; MS * MS],
    pub(crate) b22: [f64; MS],
    pub(crate) c2: [f64; MO * MS],
    // the switched model on x = [x1; x2], n x n etc.
    pub(crate) a_zone: [[f64; MS * MS]; 3],
    pub(crate) a_kf: [f64; MS * MS],
    pub(crate) b: [f64; MS],
    pub(crate) c: [f64; MO * MS],
    pub(crate) eta1: [f64; MS],
    pub(crate) eta2: [f64; MS],
    pub(crate) eta3: [f64; MS],
    pub(crate) q: [f64; MS * MS],
    pub(crate) r: [f64; MO * MO],
    // lower-triangular factors L L' of Q (zero columns where Q is singular) and of R
    pub(crate) lq: [f64; MS * MS],
    pub(crate) lr: [f64; MO * MO],
}

fn check_len(field: &'static str, a: &[f64], expected: usize) -> Result<(), Error> {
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
        let n = n1 + n2;
        if n1 == 0 {
            return Err(Error::Invalid { field: "n1", reason: "must be at least 1" });
        }
        if n2 == 0 {
            return Err(Error::Invalid { field: "n2", reason: "must be at least 1" });
        }
        if p == 0 {
            return Err(Error::Invalid { field: "p", reason: "must be at least 1" });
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
        check_len("C2", spec.c2, p * n2)?;
        check_len("Q", spec.q, n * n)?;
        check_len("R", spec.r, p * p)?;
        let bl = spec.backlash;
        let backlash = Backlash::new(bl.m1, bl.m2, bl.d1, bl.d2, bl.v0)?;
        if linalg::relative_asymmetry(spec.q, n) > 1e-12 {
            return Err(Error::Invalid { field: "Q", reason: "must be symmetric" });
        }
        if (0..n).any(|i| spec.q[i * n + i] < 0.0) {
            return Err(Error::Invalid { field: "Q", reason: "must have a non-negative diagonal" });
        }
        if linalg::relative_asymmetry(spec.r, p) > 1e-12 {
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
            backlash,
            a11: [0.0; MS * MS],
            b11: [0.0; MS],
            c1: [0.0; MS],
            a22: [0.0; MS * MS],
            b22: [0.0; MS],
            c2: [0.0; MO * MS],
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
        m.c2[..p * n2].copy_from_slice(spec.c2);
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
        // B = [B11; 0], C = [0, C2], eq. (10)
        m.b[..n1].copy_from_slice(spec.b11);
        for i in 0..p {
            for j in 0..n2 {
                m.c[i * n + n1 + j] = spec.c2[i * n2 + j];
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
    /// Number of outputs p.
    pub fn p(&self) -> usize {
        self.p
    }
    /// The backlash.
    pub fn backlash(&self) -> &Backlash {
        &self.backlash
    }
    /// A_i of zone `zone` (n x n, row-major), eq. (11).
    pub fn a(&self, zone: Zone) -> &[f64] {
        let n = self.n();
        &self.a_zone[zone as usize - 1][..n * n]
    }
    /// The conventional KF's state matrix, the cascade with the backlash as identity.
    pub fn a_kf(&self) -> &[f64] {
        let n = self.n();
        &self.a_kf[..n * n]
    }
    /// B = [B11; 0].
    pub fn b(&self) -> &[f64] {
        &self.b[..self.n()]
    }
    /// C = [0, C2], p x n.
    pub fn c(&self) -> &[f64] {
        &self.c[..self.p * self.n()]
    }
    /// eta_1 (zone 1).
    pub fn eta1(&self) -> &[f64] {
        &self.eta1[..self.n()]
    }
    /// The vector that multiplies v(k-1) in eta_2 (zone 2): [0; B22].
    pub fn eta2(&self) -> &[f64] {
        &self.eta2[..self.n()]
    }
    /// eta_3 (zone 3).
    pub fn eta3(&self) -> &[f64] {
        &self.eta3[..self.n()]
    }
    /// Q, n x n.
    pub fn q(&self) -> &[f64] {
        let n = self.n();
        &self.q[..n * n]
    }
    /// R, p x p.
    pub fn r(&self) -> &[f64] {
        &self.r[..self.p * self.p]
    }
    /// A lower-triangular factor L of Q (L L' = Q; a zero column where Q is singular),
    /// n x n: the process noise of the square-root filters.
    pub fn q_factor(&self) -> &[f64] {
        let n = self.n();
        &self.lq[..n * n]
    }
    /// The Cholesky factor of R, p x p.
    pub fn r_factor(&self) -> &[f64] {
        &self.lr[..self.p * self.p]
    }
    /// The spectral radii of A11 (L1) and A22 (L2): a block is asymptotically stable
    /// when its radius is below 1. Computed on demand (by repeated squaring, to a few
    /// digits), for the messages of [`Error::Diverged`].
    pub fn spectral_radii(&self) -> [f64; 2] {
        let mut work = [0.0; 2 * MS * MS];
        let (n1, n2) = (self.n1, self.n2);
        [
            linalg::spectral_radius(&self.a11[..n1 * n1], n1, &mut work[..2 * n1 * n1]),
            linalg::spectral_radius(&self.a22[..n2 * n2], n2, &mut work[..2 * n2 * n2]),
        ]
    }
}

#[cfg(test)]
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
            a11: &[0.25, 0.0, 0.1, 0.75],
            b11: &[0.05, 0.0],
            c1: &[0.4, 0.5],
            backlash: Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 },
            a22: &[0.5, 0.0, 0.3, 0.4],
            b22: &[0.9, 0.0],
            c2: &[0.3, 0.2],
            q: &q,
            r: &[0.0002],
        })
        .unwrap()
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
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
            a11: &[0.25, 0.0, 0.1, 0.75],
            b11: &[0.05, 0.0],
            c1: &[0.4, 0.5],
            backlash: good.backlash,
            a22: &[0.5, 0.0, 0.3, 0.4],
            b22: &[0.9, 0.0],
            c2: &[0.3, 0.2],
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
        let e = Model::new(&ModelSpec { b11: &[f64::INFINITY, 0.0], ..spec }).unwrap_err();
        assert_eq!(e, Error::NonFinite { field: "B11", index: 0 });
    }
}
