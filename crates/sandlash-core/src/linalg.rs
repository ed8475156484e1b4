//! Small dense linear algebra on row-major slices with explicit dimensions.
//!
//! Nothing here allocates; callers pass scratch space. Sizes are small (a few states),
//! so plain loops are the fastest thing to do.

/// Square root that works with and without `std`.
#[inline(always)]
pub fn sqrt(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrt(x)
    }
}

/// `out = A x` with A `rows x cols`.
#[inline(always)]
pub fn mat_vec(a: &[f64], rows: usize, cols: usize, x: &[f64], out: &mut [f64]) {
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
pub fn congruence_plus(a: &[f64], p: &[f64], q: &[f64], n: usize, tmp: &mut [f64], out: &mut [f64]) {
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
pub fn mirror_upper(s: &mut [f64], n: usize) {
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
pub fn cholesky(s: &[f64], m: usize, l: &mut [f64]) -> bool {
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

/// Solves L L' z = b in place (`b` becomes z) for one right-hand side of length m.
#[inline(always)]
pub fn cholesky_solve(l: &[f64], m: usize, b: &mut [f64]) {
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

/// Largest absolute asymmetry |S_ij - S_ji| relative to the largest |S_ij| (0 for S = 0).
pub fn relative_asymmetry(s: &[f64], m: usize) -> f64 {
    let mut scale: f64 = 0.0;
    let mut worst: f64 = 0.0;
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

#[cfg(test)]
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
