//! The hot loops of the generic core [`Ekf<T, N>`](crate::Ekf) on plain arrays, for any state and
//! measurement size.
//!
//! nalgebra's generic views and `gemm` are convenient but, on a Cortex-M built for size, cost
//! several times the arithmetic they do. These kernels work directly on the column-major storage
//! of `SMatrix` (`m.data.0[column][row]`) with constant loop bounds, compute only the lower
//! triangle of symmetric results and mirror it (an explicit symmetrisation that is exact), and use
//! the known structure: a sparse Jacobian, a selection-matrix measurement. Every kernel has a dense
//! nalgebra reference in the parent module (`Ekf::predict`, `Ekf::update`), and the unit tests and
//! the conformance suite hold them equal. The 15-state model's written-out kernels
//! (`omni::kernels`) are held bit for bit equal to these.

use nalgebra::{RealField, SMatrix, SVector};

/// The `L·D·Lᵀ` factorisation (Cholesky without square roots) of the symmetric matrix `a` (only its
/// lower triangle is read): unit lower-triangular `L` stored row-major (`l[i][k]`, `k < i`) and the
/// reciprocals of the pivots `D`. `None` unless every pivot is finite and positive, i.e. unless `a`
/// is positive definite. Square roots are avoided because on a single-precision Cortex-M without
/// a `sqrt` instruction in `libm` each one costs ~100 instructions. Always inlined: returned by
/// value from a call, the factors are copied out with `memcpy` (~500 instructions for 6×6 on a
/// Cortex-M7, a third of the factorisation itself).
#[inline(always)]
pub(crate) fn ldlt<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Option<([[T; N]; N], [T; N])> {
    let a = &a.data.0;
    let mut l = [[T::zero(); N]; N];
    // ld[i][k] = L[i][k]·D[k], so the inner loops are plain dot products.
    let mut ld = [[T::zero(); N]; N];
    let mut inv_d = [T::zero(); N];
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * ld[j][k];
        }
        if !(d > T::zero() && d.is_finite()) {
            return None;
        }
        let inv = T::one() / d;
        inv_d[j] = inv;
        for i in j + 1..N {
            // a is symmetric: row i of column j is a[j][i].
            let mut v = a[j][i];
            for k in 0..j {
                v -= l[i][k] * ld[j][k];
            }
            ld[i][j] = v;
            l[i][j] = v * inv;
        }
    }
    Some((l, inv_d))
}

/// Whether the symmetric matrix `a` (lower triangle read) is positive definite: the pivots of
/// [`ldlt`]'s factorisation (the same algorithm; `L·D` is re-formed per pivot row instead of
/// stored, and the inner products are unrolled by four in [`dot`]), without returning the factors
/// (this check runs on every commit of a 15×15 covariance).
/// `ldlt_and_pd_check_agree` holds it equal to `ldlt(a).is_some()`.
pub(crate) fn is_positive_definite<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> bool {
    let a = &a.data.0;
    // Row-major L (unit diagonal implicit); row j of L·D is formed once per pivot in `ldj`.
    let mut l = [[T::zero(); N]; N];
    let mut ldj = [T::zero(); N];
    let mut d = [T::zero(); N];
    for j in 0..N {
        let lj = &l[j];
        for k in 0..j {
            ldj[k] = lj[k] * d[k];
        }
        let dj = a[j][j] - dot(&lj[..j], &ldj[..j]);
        if !(dj > T::zero() && dj.is_finite()) {
            return false;
        }
        d[j] = dj;
        let inv = T::one() / dj;
        for i in j + 1..N {
            let v = a[j][i] - dot(&l[i][..j], &ldj[..j]);
            l[i][j] = v * inv;
        }
    }
    true
}

/// `Σ a[k]·b[k]` (equal lengths), four terms per iteration.
#[inline(always)]
fn dot<T: RealField + Copy>(a: &[T], b: &[T]) -> T {
    let (ac, ar) = a.as_chunks::<4>();
    let (bc, br) = b.as_chunks::<4>();
    let mut s = T::zero();
    for (x, y) in ac.iter().zip(bc) {
        s += x[0] * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3];
    }
    for (x, y) in ar.iter().zip(br) {
        s += *x * *y;
    }
    s
}

/// Solves `L·D·Lᵀ·x = b` in place given the factors from [`ldlt`].
pub(crate) fn ldlt_solve<T: RealField + Copy, const N: usize>(l: &[[T; N]; N], inv_d: &[T; N], b: &mut [T; N]) {
    for i in 0..N {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i][k] * b[k];
        }
        b[i] = v;
    }
    for i in 0..N {
        b[i] *= inv_d[i];
    }
    for i in (0..N).rev() {
        let mut v = b[i];
        for k in i + 1..N {
            v -= l[k][i] * b[k];
        }
        b[i] = v;
    }
}

/// `bᵀ·(L·D·Lᵀ)⁻¹·b = Σ yᵢ²/Dᵢ` with `L·y = b`, by one forward substitution.
pub(crate) fn mahalanobis_sq<T: RealField + Copy, const N: usize>(l: &[[T; N]; N], inv_d: &[T; N], b: &[T; N]) -> T {
    let mut y = [T::zero(); N];
    let mut sum = T::zero();
    for i in 0..N {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i][k] * y[k];
        }
        y[i] = v;
        sum += v * v * inv_d[i];
    }
    sum
}

/// `J·P·Jᵀ + diag(q)` for symmetric `P` and a Jacobian whose row `i` is non-zero only in the
/// columns `pattern[i]` (indices must be `< N`; checked by the caller). Lower triangle computed,
/// upper mirrored.
pub(crate) fn sparse_jpjt<T: RealField + Copy, const N: usize>(
    p: &SMatrix<T, N, N>,
    j: &SMatrix<T, N, N>,
    pattern: &[&[usize]; N],
    q: &SVector<T, N>,
) -> SMatrix<T, N, N> {
    let (pd, jd) = (&p.data.0, &j.data.0);
    // W = P·Jᵀ column by column: W[:, i] = Σ_k J[i, k]·P[:, k] (P symmetric, columns contiguous).
    let mut w = [[T::zero(); N]; N];
    for i in 0..N {
        for &k in pattern[i] {
            let a = jd[k][i];
            let (wc, pc) = (&mut w[i], &pd[k]);
            for r in 0..N {
                wc[r] += a * pc[r];
            }
        }
    }
    // P' = J·W, entries (r, i) with r >= i: Σ_k J[r, k]·W[k, i].
    let mut out = SMatrix::<T, N, N>::zeros();
    let o = &mut out.data.0;
    for i in 0..N {
        let wc = &w[i];
        for r in i..N {
            let mut s = T::zero();
            for &k in pattern[r] {
                s += jd[k][r] * wc[k];
            }
            o[i][r] = s;
            o[r][i] = s;
        }
        o[i][i] += q[i];
    }
    out
}

/// The result of [`selected_update`]: squared Mahalanobis distance and, if the gate passed, the
/// corrected state and covariance.
pub(crate) struct SelectedUpdate<T: RealField + Copy, const N: usize> {
    pub mahalanobis_sq: T,
    pub corrected: Option<(SVector<T, N>, SMatrix<T, N, N>)>,
}

/// The Joseph-form update for a measurement of states `idx` (`H` a selection matrix), see
/// [`Ekf::update_selected`](crate::Ekf::update_selected). `None` if `S` is not positive definite
/// (or an index is not below `N`, which the caller rules out).
///
/// With `C = P·Hᵀ` (rows `C[j] = P[j, idx]`), `K = C·S⁻¹`, `A = P − K·Cᵀ = (I − K·H)·P`:
/// `P⁺ = A·(I − K·H)ᵀ + K·R·Kᵀ = A + (K·R − A·Hᵀ)·Kᵀ`, which is symmetric for any `K`, so only its
/// lower triangle is evaluated (exactly as written, not simplified with the optimal-gain identity)
/// and mirrored.
pub(crate) fn selected_update<T: RealField + Copy, const N: usize, const M: usize>(
    x: &SVector<T, N>,
    p: &SMatrix<T, N, N>,
    nu: &SVector<T, M>,
    idx: &[usize; M],
    r: &SMatrix<T, M, M>,
    gate: Option<T>,
) -> Option<SelectedUpdate<T, N>> {
    let pd = &p.data.0;
    let rd = &r.data.0;
    // C rows: c[j][m] = P[j, idx[m]] = column idx[m], row j. Every `idx[m] < N` (the caller
    // checks it; `None` here replaces the bounds-check panic).
    let mut c = [[T::zero(); M]; N];
    for (m, &i) in idx.iter().enumerate() {
        let col = pd.get(i)?;
        for j in 0..N {
            c[j][m] = col[j];
        }
    }
    // The rows C[idx[a]] (= (H·P·Hᵀ)[a]), read where `c[idx[a]]` is needed.
    let mut hc = [[T::zero(); M]; M];
    for (h, &i) in hc.iter_mut().zip(idx) {
        *h = *c.get(i)?;
    }
    // S = H·P·Hᵀ + R, lower triangle (symmetrised R).
    let mut s = SMatrix::<T, M, M>::zeros();
    let half: T = nalgebra::convert(0.5);
    for a in 0..M {
        for b in 0..=a {
            let v = hc[a][b] + (rd[b][a] + rd[a][b]) * half;
            s.data.0[b][a] = v;
            s.data.0[a][b] = v;
        }
    }
    let (l, inv_diag) = ldlt(&s)?;
    let nu_a: [T; M] = nu.data.0[0];
    let mahalanobis_sq = mahalanobis_sq(&l, &inv_diag, &nu_a);
    if let Some(threshold) = gate
        && !(mahalanobis_sq <= threshold)
    {
        return Some(SelectedUpdate { mahalanobis_sq, corrected: None });
    }
    // K rows: k[j] = S⁻¹·C[j] (S symmetric).
    let mut k = c;
    for row in k.iter_mut() {
        ldlt_solve(&l, &inv_diag, row);
    }
    let mut xn = *x;
    for j in 0..N {
        let mut v = T::zero();
        for m in 0..M {
            v += k[j][m] * nu_a[m];
        }
        xn[j] += v;
    }
    // A·Hᵀ (full columns idx of A = P − K·Cᵀ): ah[i][m] = P[i, idx[m]] − K[i]·C[idx[m]].
    // B = K·R − A·Hᵀ.
    let mut b = [[T::zero(); M]; N];
    for i in 0..N {
        for m in 0..M {
            let mut a_im = c[i][m];
            for l2 in 0..M {
                a_im -= k[i][l2] * hc[m][l2];
            }
            let mut kr = T::zero();
            for l2 in 0..M {
                kr += k[i][l2] * rd[m][l2];
            }
            b[i][m] = kr - a_im;
        }
    }
    // P⁺ = A + B·Kᵀ, lower triangle, mirrored.
    let mut out = SMatrix::<T, N, N>::zeros();
    let o = &mut out.data.0;
    for j in 0..N {
        let pc = &pd[j];
        for i in j..N {
            // A[i, j] first, rounded exactly as in B (same operations, same order): the Joseph
            // form then cancels A's rounding error to first order (the error enters as δA·(I − K·H)ᵀ).
            let mut a = pc[i];
            for m in 0..M {
                a -= k[i][m] * c[j][m];
            }
            let mut v = T::zero();
            for m in 0..M {
                v += b[i][m] * k[j][m];
            }
            let v = a + v;
            o[j][i] = v;
            o[i][j] = v;
        }
    }
    Some(SelectedUpdate { mahalanobis_sq, corrected: Some((xn, out)) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ldlt_and_pd_check_agree() {
        let mut rng = coordinet_tests::rng::XorShift::new(10);
        for k in 0..300 {
            let a = SMatrix::<f64, 15, 15>::from_fn(|_, _| rng.normal());
            // SPD, indefinite (shifted by −λ), and nearly singular matrices.
            let shift = [0.1, -1.0, -5.0, 1e-12][k % 4];
            let s = a * a.transpose() + SMatrix::identity() * shift;
            assert_eq!(is_positive_definite(&s), ldlt(&s).is_some(), "case {k}");
            assert_eq!(is_positive_definite(&s), nalgebra::Cholesky::new(s).is_some(), "case {k}");
            let sf = s.map(|v| v as f32);
            assert_eq!(is_positive_definite(&sf), ldlt(&sf).is_some(), "f32 case {k}");
        }
        let mut m = SMatrix::<f32, 15, 15>::identity();
        m[(9, 3)] = f32::INFINITY;
        m[(3, 9)] = f32::INFINITY;
        assert!(!is_positive_definite(&m));
        m[(9, 3)] = f32::NAN;
        m[(3, 9)] = f32::NAN;
        assert!(!is_positive_definite(&m));
    }

    #[test]
    fn ldlt_and_solve_match_nalgebra() {
        let mut rng = coordinet_tests::rng::XorShift::new(9);
        for _ in 0..100 {
            let a = SMatrix::<f64, 7, 7>::from_fn(|_, _| rng.normal());
            let s = a * a.transpose() + SMatrix::identity() * 0.01;
            let (l, inv) = ldlt(&s).unwrap();
            // L·D·Lᵀ reproduces s.
            let lm = SMatrix::<f64, 7, 7>::from_fn(|i, k| {
                if i == k {
                    1.0
                } else if k < i {
                    l[i][k]
                } else {
                    0.0
                }
            });
            let dm = SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from(inv.map(|v| 1.0 / v)));
            assert!((lm * dm * lm.transpose() - s).abs().max() < 1e-10 * s.abs().max());
            let b = SVector::<f64, 7>::from_fn(|_, _| rng.normal());
            let mut x = b.data.0[0];
            ldlt_solve(&l, &inv, &mut x);
            let want = nalgebra::Cholesky::new(s).unwrap().solve(&b);
            let scale = want.abs().max();
            for i in 0..7 {
                assert!((x[i] - want[i]).abs() < 1e-8 * (1.0 + scale));
            }
            let d2 = mahalanobis_sq(&l, &inv, &b.data.0[0]);
            assert!((d2 - b.dot(&want)).abs() < 1e-8 * (1.0 + d2));
        }
        // Not positive definite, and NaN, both fail.
        assert!(!is_positive_definite(&(-SMatrix::<f32, 3, 3>::identity())));
        let mut semi = SMatrix::<f64, 3, 3>::from_element(1.0);
        semi[(2, 2)] = 2.0;
        assert!(!is_positive_definite(&semi));
        assert!(is_positive_definite(&SMatrix::<f32, 4, 4>::identity()));
        let mut m = SMatrix::<f32, 3, 3>::identity();
        m[(2, 2)] = f32::NAN;
        assert!(ldlt(&m).is_none());
    }
}
