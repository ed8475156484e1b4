//! Small dense linear algebra on row-major slices with explicit dimensions.
//!
//! Nothing here allocates; callers pass scratch space. Sizes are small (a few states),
//! so plain loops are the fastest thing to do.

pub use crate::real::{sqrt, PIVOT_RTOL};
use crate::real::Real;
use crate::real::{ln, exp, NEGLIGIBLE_SQUARE, PSD_NEG_TOL, SQUARE_RANGE};

/// `out = A x` with A `rows x cols`.
#[inline(always)]
pub fn mat_vec(a: &[Real], rows: usize, cols: usize, x: &[Real], out: &mut [Real]) {
    for i in 0..rows {
        let row = &a[i * cols..(i + 1) * cols];
        let mut s = 0.0;
        for j in 0..cols {
            s += row[j] * x[j];
        }
        out[i] = s;
    }
}

/// `out = A P A' + Q` for `n x n` matrices, P and Q symmetric. Written as row updates
/// (`row += a * other_row`) so that the inner loops run over contiguous memory and
/// vectorise; the upper triangle is then mirrored, so `out` is exactly symmetric.
/// `tmp` (n x n) receives P A' (= (A P)' as P is symmetric).
#[inline(always)]
pub fn congruence_plus(a: &[Real], p: &[Real], q: &[Real], n: usize, tmp: &mut [Real], out: &mut [Real]) {
    // tmp = P A', row l: tmp[l][j] = sum_m P[l][m] A[j][m] -- an inner product per
    // entry; with P symmetric this is column l of A P, so tmp' = A P.
    for l in 0..n {
        let prow = &p[l * n..l * n + n];
        for j in 0..n {
            let arow = &a[j * n..j * n + n];
            let mut s = 0.0;
            for m in 0..n {
                s += prow[m] * arow[m];
            }
            tmp[l * n + j] = s;
        }
    }
    // out = A tmp + Q as row updates: out[i][:] = Q[i][:] + sum_l A[i][l] tmp[l][:]
    for i in 0..n {
        let orow = &mut out[i * n..i * n + n];
        orow.copy_from_slice(&q[i * n..i * n + n]);
        for l in 0..n {
            let ail = a[i * n + l];
            let trow = &tmp[l * n..l * n + n];
            for j in 0..n {
                orow[j] += ail * trow[j];
            }
        }
    }
    mirror_upper(out, n);
}

/// Copies the upper triangle of the `n x n` matrix onto the lower one.
#[inline(always)]
pub fn mirror_upper(s: &mut [Real], n: usize) {
    for i in 1..n {
        for j in 0..i {
            s[i * n + j] = s[j * n + i];
        }
    }
}

/// Cholesky factor of the symmetric `m x m` matrix `s`: lower-triangular `l` with
/// L L' = S. Returns false when S is not (numerically) positive definite.
#[inline(always)]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(sum > 0.0)` also rejects NaN
pub fn cholesky(s: &[Real], m: usize, l: &mut [Real]) -> bool {
    for i in 0..m {
        for j in 0..=i {
            let mut sum = s[i * m + j];
            for k in 0..j {
                sum -= l[i * m + k] * l[j * m + k];
            }
            if i == j {
                if !(sum > 0.0) {
                    return false;
                }
                l[i * m + i] = sqrt(sum);
            } else {
                l[i * m + j] = sum / l[j * m + j];
            }
        }
        for j in i + 1..m {
            l[i * m + j] = 0.0;
        }
    }
    true
}


/// A lower-triangular `s` with s s' = p for a symmetric positive semidefinite `p`
/// (m x m): Cholesky, with a column set to zero where its pivot is (numerically) zero,
/// at most [`PIVOT_RTOL`] times the largest diagonal entry. Returns false when `p` is
/// clearly not positive semidefinite: a pivot below -1e-10 times the largest diagonal
/// entry (or NaN), or a zero pivot whose column is not zero.
#[inline(always)]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(d >= ..)` also rejects NaN
pub fn psd_factor(p: &[Real], m: usize, s: &mut [Real]) -> bool {
    let mut scale: Real = 0.0;
    for i in 0..m {
        scale = scale.max(p[i * m + i].abs());
    }
    let tol = PIVOT_RTOL * scale;
    for j in 0..m {
        let mut d = p[j * m + j];
        for k in 0..j {
            d -= s[j * m + k] * s[j * m + k];
        }
        if !(d >= -PSD_NEG_TOL * scale) {
            return false;
        }
        if d > tol {
            let l = sqrt(d);
            s[j * m + j] = l;
            for i in j + 1..m {
                let mut v = p[i * m + j];
                for k in 0..j {
                    v -= s[i * m + k] * s[j * m + k];
                }
                s[i * m + j] = v / l;
            }
        } else {
            // a zero pivot: for p >= 0 the rest of its column is zero too (|p_ij|^2 <=
            // p_ii p_jj on the Schur complement), else p is indefinite
            for i in j + 1..m {
                let mut v = p[i * m + j];
                for k in 0..j {
                    v -= s[i * m + k] * s[j * m + k];
                }
                if !(v * v <= PSD_NEG_TOL * scale * scale) {
                    return false;
                }
            }
            for i in j..m {
                s[i * m + j] = 0.0;
            }
        }
        for k in j + 1..m {
            s[j * m + k] = 0.0;
        }
    }
    true
}

/// Solves L L' z = b in place (`b` becomes z) for one right-hand side of length m.
#[inline(always)]
pub fn cholesky_solve(l: &[Real], m: usize, b: &mut [Real]) {
    // forward: L y = b
    for i in 0..m {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * m + k] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
    // backward: L' z = y
    for i in (0..m).rev() {
        let mut s = b[i];
        for k in i + 1..m {
            s -= l[k * m + i] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
}

/// Lower-triangularises the `rows x cols` matrix `a` (row stride `stride`, cols >= rows)
/// in place by orthogonal transformations from the right (Householder reflections, one
/// per row): afterwards its first `rows` columns hold the lower-triangular L with
/// L L' = A A', and the other columns are zero. The diagonal may have either sign (a
/// column's sign is invisible in L L'; |L_ii| is the Cholesky factor's diagonal). This is
/// the square-root form of a sum of covariances: for A = [F1, F2, ...] with
/// P = F1 F1' + F2 F2' + ..., L is a Cholesky factor of P, computed without forming P,
/// so it cannot lose positive semidefiniteness to rounding.
///
/// A row whose remaining part (after the reflections of the rows above) is exactly
/// zero, or for rows `i >= trunc_from` has a squared norm at most `tol`, is taken as
/// linearly dependent on the rows above: its remaining part is set to zero and column
/// i of L is zero, as in a Cholesky factorisation that skips a zero pivot. No column is
/// consumed for it, so the rows below keep all their freedom. `pool` is scratch (at
/// least `rows` entries).
#[inline(always)]
pub fn tria(a: &mut [Real], rows: usize, cols: usize, stride: usize, trunc_from: usize, tol: Real, pool: &mut [usize]) {
    // The common case first: every row has a remaining part to reflect, so row i folds
    // its norm into column i (with the dimensions constants at the call site, these
    // loops unroll). At the first row that is zero or dependent, or whose squares leave
    // the range of a double, the general loop below takes over from it.
    let mut i = 0;
    while i < rows {
        let ri = i * stride;
        let row = &a[ri + i..ri + cols];
        let x0 = row[0];
        let rest2 = dot(&row[1..], &row[1..]);
        let nrm2 = x0 * x0 + rest2;
        if !(nrm2 > SQUARE_RANGE.0 && nrm2 < SQUARE_RANGE.1) || (i >= trunc_from && nrm2 <= tol) {
            break;
        }
        reflect(a, rows, cols, stride, i, i, x0, rest2, 1.0);
        pool[i] = i;
        i += 1;
    }
    if i == rows {
        return;
    }
    for r in 0..i {
        pool[r] = r;
    }
    tria_general(a, rows, cols, stride, trunc_from, tol, pool, i);
}

/// The inner product of two slices of equal length, with two partial sums (so that the
/// additions of a short row do not wait on one another).
#[inline(always)]
fn dot(a: &[Real], b: &[Real]) -> Real {
    let (mut s0, mut s1) = (0.0, 0.0);
    let mut pa = a.chunks_exact(2);
    let mut pb = b.chunks_exact(2);
    for (x, y) in (&mut pa).zip(&mut pb) {
        s0 += x[0] * y[0];
        s1 += x[1] * y[1];
    }
    for (x, y) in pa.remainder().iter().zip(pb.remainder()) {
        s0 += x * y;
    }
    s0 + s1
}

/// Row `i` of `a`, whose remaining part (columns c..cols) is x = [x0, rest] with
/// |rest|^2 = `rest2` (the row scaled by 1 / `unscale`), folded into column c by a
/// Householder reflection applied to the rows below; column c of row i becomes
/// -sign(x0) `unscale` |x| and the rest of the row zero.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn reflect(a: &mut [Real], rows: usize, cols: usize, stride: usize, i: usize, c: usize, x0: Real, rest2: Real,
           unscale: Real) {
    let ri = i * stride;
    if rest2 <= NEGLIGIBLE_SQUARE * x0 * x0 {
        // [x0, 0, ..] to rounding: the rest is below x0's last digit, so drop it (a
        // perturbation the size of rounding) rather than reflect along it
        for j in c + 1..cols {
            a[ri + j] = 0.0;
        }
        a[ri + c] = x0 * unscale;
        return;
    }
    let nrm = sqrt(x0 * x0 + rest2);
    // H = I - beta v v', v = x - alpha e_c with alpha = -sign(x0) nrm, maps x to
    // alpha e_c; v_c = x0 + sign(x0) nrm adds numbers of one sign (no cancellation),
    // v'v = 2 nrm (nrm + |x0|). No branch and one division: the step is short, and
    // what it waits on (a square root, a division) is on its critical path.
    let alpha = -nrm.copysign(x0);
    let v0 = x0 - alpha;
    let beta = 1.0 / (nrm * (nrm + x0.abs()));
    // row i and the rows below as slices (no bounds checks in the inner loops)
    let (upper, lower) = a.split_at_mut((i + 1) * stride);
    let xi = &mut upper[ri + c..ri + cols];
    {
        let rest = &xi[1..];
        for r in 0..rows - i - 1 {
            let row = &mut lower[r * stride + c..r * stride + cols];
            let (first, tail) = row.split_first_mut().expect("c < cols");
            let t = (*first * v0 + dot(tail, rest)) * beta;
            *first -= t * v0;
            for (a, b) in tail.iter_mut().zip(rest) {
                *a -= t * b;
            }
        }
    }
    xi[0] = alpha * unscale;
    for v in xi[1..].iter_mut() {
        *v = 0.0;
    }
}

/// [`tria`] from row `start` on (rows above it done, each in its own column), for
/// rows that may be skipped and squares that may leave the range of a double.
#[allow(clippy::too_many_arguments)]
fn tria_general(a: &mut [Real], rows: usize, cols: usize, stride: usize, trunc_from: usize, tol: Real,
                pool: &mut [usize], start: usize) {
    // c: the next column that a row's reflection may fold its norm into; pool[i] is
    // the column that holds L's column i (or usize::MAX where that column is zero)
    let mut c = start;
    let mut moved = false;
    for i in start..rows {
        let ri = i * stride;
        let mut x0 = if c < cols { a[ri + c] } else { 0.0 };
        let mut rest2 = 0.0;
        for j in c + 1..cols {
            rest2 += a[ri + j] * a[ri + j];
        }
        let mut nrm2 = x0 * x0 + rest2;
        let mut zero = nrm2 == 0.0;
        // Far from 1 the squares can underflow (a covariance that shrinks for ever, Q = 0)
        // or overflow: then reflect the row scaled by its largest entry instead (the
        // reflection depends on the row's direction only), and scale its norm back.
        let mut unscale = 1.0;
        if !(nrm2 > SQUARE_RANGE.0 && nrm2 < SQUARE_RANGE.1) && c < cols {
            let mut smax: Real = 0.0;
            for j in c..cols {
                smax = smax.max(a[ri + j].abs());
            }
            zero = smax == 0.0;
            if smax > 0.0 && smax.is_finite() {
                for j in c..cols {
                    a[ri + j] /= smax;
                }
                x0 = a[ri + c];
                rest2 = 0.0;
                for j in c + 1..cols {
                    rest2 += a[ri + j] * a[ri + j];
                }
                // the true squared norm, for the test below (it may underflow to 0:
                // then it is below any positive tolerance, as it should be)
                nrm2 = (x0 * x0 + rest2) * smax * smax;
                unscale = smax;
            }
        }
        if zero || (i >= trunc_from && nrm2 <= tol) || c == cols {
            for j in c..cols {
                a[ri + j] = 0.0;
            }
            pool[i] = usize::MAX;
            moved = true;
            continue;
        }
        if c != i {
            moved = true;
        }
        pool[i] = c;
        reflect(a, rows, cols, stride, i, c, x0, rest2, unscale);
        c += 1;
    }
    if !moved {
        return;
    }
    // some row was skipped: move column pool[i] to column i (pool[i] <= i; the sources
    // increase with i, so going down from the last column reads every source before it
    // is overwritten) and zero the skipped columns. Every row r is zero right of column
    // pool[r] since its own reflection (or its truncation), and the moves write at and
    // below the diagonal only, so L is lower triangular and the columns from `rows` on
    // are zero.
    for i in (0..rows).rev() {
        let src = pool[i];
        if src == usize::MAX {
            for r in i..rows {
                a[r * stride + i] = 0.0;
            }
        } else if src != i {
            for r in i..rows {
                a[r * stride + i] = a[r * stride + src];
            }
        }
    }
}

/// The spectral radius (largest |eigenvalue|) of the `n x n` matrix `a` by Gelfand's
/// formula rho = lim ||A^k||^(1/k), with k = 2^40 reached by 40 squarings, each one
/// normalised (so nothing overflows) and its log-norm accumulated. Accurate to a few
/// digits for the small matrices of a model (the error decays like (n k)^(1/k)); for
/// messages, not for numerics. `work` holds 2 n^2 entries.
pub fn spectral_radius(a: &[Real], n: usize, work: &mut [Real]) -> Real {
    let (b, t) = work.split_at_mut(n * n);
    let frob = |m: &[Real]| sqrt(m.iter().map(|v| v * v).sum::<Real>());
    let f0 = frob(&a[..n * n]);
    if !(f0 > 0.0) || !f0.is_finite() {
        return if f0 == 0.0 { 0.0 } else { Real::NAN };
    }
    for i in 0..n * n {
        b[i] = a[i] / f0;
    }
    // A^(2^j) = B_j e^(s_j), ||B_j|| = 1; rho = lim e^(s_j / 2^j)
    let mut log_rho = ln(f0);
    let mut weight = 1.0;
    for _ in 0..40 {
        for i in 0..n {
            for j in 0..n {
                let mut s = 0.0;
                for l in 0..n {
                    s += b[i * n + l] * b[l * n + j];
                }
                t[i * n + j] = s;
            }
        }
        let f = frob(t);
        if f == 0.0 {
            return 0.0;
        }
        weight *= 0.5;
        log_rho += weight * ln(f);
        for i in 0..n * n {
            b[i] = t[i] / f;
        }
    }
    exp(log_rho)
}

/// Largest absolute asymmetry |S_ij - S_ji| relative to the largest |S_ij| (0 for S = 0).
pub fn relative_asymmetry(s: &[Real], m: usize) -> Real {
    let mut scale: Real = 0.0;
    let mut worst: Real = 0.0;
    for i in 0..m {
        for j in 0..m {
            scale = scale.max(s[i * m + j].abs());
            worst = worst.max((s[i * m + j] - s[j * m + i]).abs());
        }
    }
    if scale == 0.0 {
        0.0
    } else {
        worst / scale
    }
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves() {
        let s = [4.0, 2.0, 2.0, 3.0];
        let mut l = [0.0; 4];
        assert!(cholesky(&s, 2, &mut l));
        assert_eq!(l, [2.0, 0.0, 1.0, 2.0_f64.sqrt()]);
        // S z = b with b = S [1, -2] = [0, -4]
        let mut b = [0.0, -4.0];
        cholesky_solve(&l, 2, &mut b);
        assert!((b[0] - 1.0).abs() < 1e-15 && (b[1] + 2.0).abs() < 1e-15);
        assert!(!cholesky(&[1.0, 2.0, 2.0, 1.0], 2, &mut l));
        assert!(!cholesky(&[f64::NAN], 1, &mut l));
    }

    fn product(l: &[f64], rows: usize, stride: usize, cols: usize) -> [f64; 36] {
        let mut p = [0.0; 36];
        for i in 0..rows {
            for j in 0..rows {
                p[i * rows + j] = (0..cols).map(|k| l[i * stride + k] * l[j * stride + k]).sum();
            }
        }
        p
    }

    #[test]
    fn tria_gives_the_cholesky_factor_of_a_a_transposed() {
        // A (3 x 5): L with L L' = A A', lower triangular, equal to the Cholesky factor
        // of A A' once each column has the sign that makes its diagonal positive
        let a0 = [1.0, 2.0, -1.0, 0.5, 3.0, -2.0, 0.0, 1.0, 1.0, 0.25, 4.0, -1.0, 2.0, 0.0, -3.0];
        let mut a = a0;
        let mut pool = [0usize; 3];
        tria(&mut a, 3, 5, 5, 3, 0.0, &mut pool);
        for j in 0..3 {
            if a[j * 5 + j] < 0.0 {
                for i in j..3 {
                    a[i * 5 + j] = -a[i * 5 + j];
                }
            }
        }
        let want = product(&a0, 3, 5, 5);
        let mut chol = [0.0; 9];
        assert!(cholesky(&want[..9], 3, &mut chol));
        for i in 0..3 {
            for j in 0..5 {
                let v = a[i * 5 + j];
                if j > i {
                    assert_eq!(v, 0.0);
                } else {
                    assert!((v - chol[i * 3 + j]).abs() < 1e-13, "L[{i}][{j}] = {v}, Cholesky {}", chol[i * 3 + j]);
                }
            }
        }
    }

    #[test]
    fn tria_skips_a_dependent_row_as_cholesky_skips_a_zero_pivot() {
        // row 1 is twice row 0: column 1 of L is zero and row 2 keeps its freedom
        let a0 = [1.0, 2.0, 0.0, 2.0, 4.0, 0.0, 0.5, -1.0, 3.0];
        let mut a = a0;
        let mut pool = [0usize; 3];
        tria(&mut a, 3, 3, 3, 1, 1e-20, &mut pool);
        assert_eq!((a[4], a[7]), (0.0, 0.0));
        assert!(a[8] != 0.0);
        let got = product(&a, 3, 3, 3);
        let want = product(&a0, 3, 3, 3);
        for i in 0..9 {
            assert!((got[i] - want[i]).abs() < 1e-13);
        }
        // an exactly zero row is skipped without a tolerance
        let mut z = [0.0, 0.0, 1.0, 2.0];
        tria(&mut z, 2, 2, 2, 2, 0.0, &mut pool);
        assert_eq!(z.map(f64::abs), [0.0, 0.0, 0.0, 5.0f64.sqrt()]);
    }

    #[test]
    fn tria_does_not_underflow_or_overflow() {
        // rows of 1e-200 and 1e200: their squares are out of range, the factor is not
        for scale in [1e-200, 1e200] {
            let a0 = [3.0, 4.0, 0.0, 1.0, 1.0, 1.0];
            let mut a = a0.map(|v| v * scale);
            let mut pool = [0usize; 2];
            tria(&mut a, 2, 3, 3, 2, 0.0, &mut pool);
            assert!((a[0].abs() / scale - 5.0).abs() < 1e-14);
            // row 1: its projection on (3, 4, 0) / 5 is 7/5, the rest sqrt(3 - 49/25)
            assert!((a[3].abs() / scale - 1.4).abs() < 1e-14);
            assert!((a[4].abs() / scale - (3.0f64 - 1.96).sqrt()).abs() < 1e-14);
        }
    }

    #[test]
    fn psd_factor_refuses_an_indefinite_matrix() {
        let mut s = [0.0; 4];
        assert!(psd_factor(&[4.0, 2.0, 2.0, 1.0], 2, &mut s));
        assert_eq!(s[3], 0.0);
        assert!(!psd_factor(&[1.0, 2.0, 2.0, 1.0], 2, &mut s));
        assert!(!psd_factor(&[0.0, 1.0, 1.0, 1.0], 2, &mut s));
        assert!(psd_factor(&[0.0; 4], 2, &mut s));
    }

    #[test]
    fn spectral_radius_of_known_matrices() {
        let mut w = [0.0; 8];
        // lower triangular: the diagonal; a rotation by 0.3 rad scaled by 0.9; a
        // Jordan block (polynomial growth, radius 0.5); nilpotent
        let r = spectral_radius(&[0.25, 0.0, 0.1, 2.75], 2, &mut w);
        assert!((r - 2.75).abs() < 1e-4, "{r}");
        let (c, s) = (0.9 * libm::cos(0.3), 0.9 * libm::sin(0.3));
        assert!((spectral_radius(&[c, -s, s, c], 2, &mut w) - 0.9).abs() < 1e-6);
        assert!((spectral_radius(&[0.5, 1.0, 0.0, 0.5], 2, &mut w) - 0.5).abs() < 1e-4);
        assert_eq!(spectral_radius(&[0.0, 1.0, 0.0, 0.0], 2, &mut w), 0.0);
    }

    #[test]
    fn congruence_is_symmetric_and_right() {
        let a = [1.0, 2.0, 0.0, 1.0];
        let p = [2.0, 1.0, 1.0, 3.0];
        let q = [0.5, 0.0, 0.0, 0.5];
        let mut t = [0.0; 4];
        let mut out = [0.0; 4];
        congruence_plus(&a, &p, &q, 2, &mut t, &mut out);
        // A P A' = [[2+4+12, 1+6], [7, 3]] -> [[18, 7], [7, 3]]
        assert_eq!(out, [18.5, 7.0, 7.0, 3.5]);
    }
}
