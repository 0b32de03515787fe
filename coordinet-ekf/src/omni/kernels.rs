//! The prediction and pose-update kernels of the 15-state model, written out for its structure:
//! what `omni::in_place` runs for [`CoordinetEkf`](crate::CoordinetEkf).
//!
//! The generic kernels (`kalman::kernels`) take the Jacobian's sparsity pattern and the measured
//! indices at run time; on a Cortex-M built for size (`opt-level = "s"`, which does not unroll
//! loops) the index indirection and the short variable-length loops cost ~8 instructions per
//! multiply-add. These kernels hard-code the structure instead:
//! - **Prediction** `J·P·Jᵀ + diag(q)` reads the Jacobian from [`OmniJacobian`] (its 40
//!   non-trivial entries) and writes out every term of every row: no index tables, no 15×15 `J`,
//!   no multiplications by the Jacobian's unit diagonal. `W = P·Jᵀ` is formed only for the nine
//!   rows of `J` that are not rows of the identity, and only the lower triangle of `J·W` is
//!   evaluated and mirrored.
//! - **Pose update** (`H = [I₆ | 0]`): `C = P·Hᵀ` is the first six entries of each column of `P`
//!   (no gather), `S = P[0:6, 0:6] + R`, and every inner product has length 6 and is written out,
//!   as are the 6×6 `L·D·Lᵀ` of `S` and the Mahalanobis distance (constant indices: no zeroed or
//!   copied factor arrays). `P⁺`'s lower triangle is evaluated row by row and mirrored, so `P⁺` is
//!   exactly symmetric by construction (that is the explicit symmetrisation). When `R` has the
//!   structure `measurement::pose_covariance` gives it (diagonal translation block, rotation block,
//!   no cross terms; checked at run time), `K·R` skips its exact zeros, which leaves the result
//!   unchanged (see the comment there).
//!
//! Each kernel performs *the same floating-point operations in the same order* as its generic
//! counterpart (`kalman::kernels::sparse_jpjt`, `kalman::kernels::selected_update`) —
//! multiplications by an exact `1` dropped, which is exact — so the unit tests require
//! bit-for-bit equal results, besides the tolerance comparison with the dense nalgebra references
//! (`Ekf::predict`, `Ekf::update`). Results are written into caller-owned storage: no 15×15
//! temporaries are returned by value.

use nalgebra::RealField;

use crate::omni::{Mat15, OmniJacobian, STATE_SIZE};

const N: usize = STATE_SIZE;

/// `Σ a[m]·b[m]` over 6 terms, summed left to right (the generic kernels' loop order).
#[inline(always)]
fn dot6<T: RealField + Copy>(a: &[T; 6], b: &[T; 6]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
}

/// `c − Σ a[m]·b[m]`, subtracted left to right.
#[inline(always)]
fn sub_dot6<T: RealField + Copy>(c: T, a: &[T; 6], b: &[T; 6]) -> T {
    c - a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3] - a[4] * b[4] - a[5] * b[5]
}

/// `out ← J·P·Jᵀ + diag(q)` for the symmetric `p` (lower triangle evaluated, mirrored), `J` given by
/// `j`. Equal bit for bit to `kalman::kernels::sparse_jpjt` with `j.to_matrix()` and
/// [`JACOBIAN_PATTERN`](crate::omni::JACOBIAN_PATTERN). The reference form of
/// [`predict_covariance_in_place`] (a copy, then the same operations).
#[cfg(test)]
pub(crate) fn predict_covariance<T: RealField + Copy>(
    p: &Mat15<T>,
    j: &OmniJacobian<T>,
    q: &[T; N],
    out: &mut Mat15<T>,
) {
    *out = *p;
    predict_covariance_in_place(out, j, q);
}

/// `P ← J·P·Jᵀ + diag(q)` in place, for an exactly symmetric `p`: the same operations in the same
/// order as `kalman::kernels::sparse_jpjt`, so the same result bit for bit.
///
/// In place because of the Jacobian's structure: rows 9..15 of `J` (angular rates, accelerations)
/// are rows of the identity, so every entry of `J·P·Jᵀ` is a combination of `W = P·Jᵀ`'s first nine
/// columns (computed first, from the old `P`, into a 9×15 temporary), except the block
/// `[9..15, 9..15]`, which is `P`'s own (`+ q` on the diagonal) and stays where it is (its lower
/// triangle mirrored). Nothing else of the old `P` is read after `W` is formed.
pub(crate) fn predict_covariance_in_place<T: RealField + Copy>(p: &mut Mat15<T>, j: &OmniJacobian<T>, q: &[T; N]) {
    let (d, rv, ra) = (&j.dpos_dangle, &j.r_dt, &j.r_half_dt2);
    let dt = j.dt;
    // W = P·Jᵀ, columns 0..9 (columns 9..15 of W are those of P): W[:, i] = Σ_k J[i, k]·P[:, k]
    // in the pattern's order.
    // One flat zeroed block viewed as 9 rows (`[[T; N]; 9]` is cleared with one `memset` call
    // per row).
    let mut w_storage = [T::zero(); 9 * N];
    let (w, _) = w_storage.as_chunks_mut::<N>();
    let p_old: &Mat15<T> = p;
    for r in 0..N {
        let pr = |k: usize| p_old[k][r];
        let (p3, p4, p5, p6, p7, p8) = (pr(3), pr(4), pr(5), pr(6), pr(7), pr(8));
        let (p12, p13, p14) = (pr(12), pr(13), pr(14));
        for row in 0..2 {
            w[row][r] = pr(row)
                + d[row][0] * p3
                + d[row][1] * p4
                + d[row][2] * p5
                + rv[row][0] * p6
                + rv[row][1] * p7
                + rv[row][2] * p8
                + ra[row][0] * p12
                + ra[row][1] * p13
                + ra[row][2] * p14;
        }
        // Row z has no yaw term.
        w[2][r] = pr(2)
            + d[2][0] * p3
            + d[2][1] * p4
            + rv[2][0] * p6
            + rv[2][1] * p7
            + rv[2][2] * p8
            + ra[2][0] * p12
            + ra[2][1] * p13
            + ra[2][2] * p14;
        let (p9, p10, p11) = (pr(9), pr(10), pr(11));
        w[3][r] = j.roll[0] * p3 + j.roll[1] * p4 + dt * p9 + j.roll[2] * p10 + j.roll[3] * p11;
        w[4][r] = j.pitch[0] * p3 + p4 + j.pitch[1] * p10 + j.pitch[2] * p11;
        w[5][r] = j.yaw[0] * p3 + j.yaw[1] * p4 + p5 + j.yaw[2] * p10 + j.yaw[3] * p11;
        w[6][r] = p6 + dt * p12;
        w[7][r] = p7 + dt * p13;
        w[8][r] = p8 + dt * p14;
    }
    // J·W, entries (r, i) with r >= i; column i of W is w[i] (i < 9) or p[i] (kept in place).
    let mut set = |r: usize, i: usize, v: T| {
        p[i][r] = v;
        p[r][i] = v;
    };
    for row in 0..3 {
        for (i, c) in w.iter().enumerate().take(row + 1) {
            let mut v = c[row] + d[row][0] * c[3] + d[row][1] * c[4];
            if row < 2 {
                v += d[row][2] * c[5];
            }
            let v = v
                + rv[row][0] * c[6]
                + rv[row][1] * c[7]
                + rv[row][2] * c[8]
                + ra[row][0] * c[12]
                + ra[row][1] * c[13]
                + ra[row][2] * c[14];
            set(row, i, v);
        }
    }
    for (i, c) in w.iter().enumerate().take(4) {
        set(3, i, j.roll[0] * c[3] + j.roll[1] * c[4] + dt * c[9] + j.roll[2] * c[10] + j.roll[3] * c[11]);
    }
    for (i, c) in w.iter().enumerate().take(5) {
        set(4, i, j.pitch[0] * c[3] + c[4] + j.pitch[1] * c[10] + j.pitch[2] * c[11]);
    }
    for (i, c) in w.iter().enumerate().take(6) {
        set(5, i, j.yaw[0] * c[3] + j.yaw[1] * c[4] + c[5] + j.yaw[2] * c[10] + j.yaw[3] * c[11]);
    }
    for row in 6..9 {
        for (i, c) in w.iter().enumerate().take(row + 1) {
            set(row, i, c[row] + dt * c[row + 6]);
        }
    }
    for row in 9..N {
        for (i, c) in w.iter().enumerate() {
            set(row, i, c[row]);
        }
    }
    // Entries (row, 9..=row) of rows 9..15 are the old P's lower triangle, already in place;
    // mirrored as the out-of-place form does (a no-op for the exactly symmetric P the filter
    // commits).
    #[allow(clippy::needless_range_loop)] // a transposed copy: p[row][i] ← p[i][row]
    for row in 9..N {
        for i in 9..row {
            p[row][i] = p[i][row];
        }
    }
    for i in 0..N {
        p[i][i] += q[i];
    }
}

/// `kalman::kernels::ldlt` of the innovation covariance `S = P[0:6, 0:6] + (R + Rᵀ)/2` (lower
/// triangle `S[i, j] = C[i][j] + (R[j][i] + R[i][j])·½`, `i ≥ j`, formed as
/// `kalman::kernels::selected_update` forms it), written out pivot by pivot: the same operations
/// in the same order, so the same factors bit for bit (`ldlt6_equals_generic` checks it). With constant indices only, `S`, `L`
/// and `L·D` live in registers and on the stack as scalars: no zero-initialisation and no copies of
/// the factors (which cost as much as the factorisation in the generic form).
#[inline(always)]
fn innovation_ldlt6<T: RealField + Copy>(c: &[[T; 6]], r: &[[T; 6]; 6]) -> Option<([[T; 6]; 6], [T; 6])> {
    let half: T = nalgebra::convert(0.5);
    let mut l = [[T::zero(); 6]; 6];
    // ld[i][k] = L[i][k]·D[k] (the raw `v` of `kalman::kernels::ldlt`).
    let mut ld = [[T::zero(); 6]; 6];
    let mut inv_d = [T::zero(); 6];
    // `acc − Σₖ l[i][k]·ld[j][k]` over the listed `k`, subtracted left to right.
    macro_rules! sub_dot {
        ($acc:expr, $i:literal, $j:literal, [$($k:literal)*]) => {{
            #[allow(unused_mut)] // pivot 0 subtracts nothing
            let mut acc = $acc;
            $(acc -= l[$i][$k] * ld[$j][$k];)*
            acc
        }};
    }
    macro_rules! pivot {
        ($j:literal; $ks:tt; $($i:literal)*) => {{
            let d = sub_dot!(c[$j][$j] + (r[$j][$j] + r[$j][$j]) * half, $j, $j, $ks);
            if !(d > T::zero() && d.is_finite()) {
                return None;
            }
            let inv = T::one() / d;
            inv_d[$j] = inv;
            $({
                let v = sub_dot!(c[$i][$j] + (r[$j][$i] + r[$i][$j]) * half, $i, $j, $ks);
                ld[$i][$j] = v;
                l[$i][$j] = v * inv;
            })*
        }};
    }
    pivot!(0; []; 1 2 3 4 5);
    pivot!(1; [0]; 2 3 4 5);
    pivot!(2; [0 1]; 3 4 5);
    pivot!(3; [0 1 2]; 4 5);
    pivot!(4; [0 1 2 3]; 5);
    pivot!(5; [0 1 2 3 4];);
    Some((l, inv_d))
}

/// Whether every entry of `r` outside the translation diagonal and the rotation block
/// (`r[3..6][3..6]`) is exactly zero: a sum of absolute values, zero if and only if every term is
/// (a sum of non-negative numbers never rounds to zero unless all are zero; NaN or ±∞ make it
/// non-zero).
fn pose_noise_is_block_structured<T: RealField + Copy>(r: &[[T; 6]; 6]) -> bool {
    let a = |col: usize, row: usize| r[col][row].abs();
    let translation = (a(0, 1) + a(0, 2)) + (a(1, 0) + a(1, 2)) + (a(2, 0) + a(2, 1));
    let cross_lower = (a(0, 3) + a(0, 4) + a(0, 5)) + (a(1, 3) + a(1, 4) + a(1, 5)) + (a(2, 3) + a(2, 4) + a(2, 5));
    let cross_upper = (a(3, 0) + a(3, 1) + a(3, 2)) + (a(4, 0) + a(4, 1) + a(4, 2)) + (a(5, 0) + a(5, 1) + a(5, 2));
    translation + cross_lower + cross_upper == T::zero()
}

/// `kalman::kernels::mahalanobis_sq` for the 6×6 factors, written out (same operations, same order).
#[inline(always)]
fn mahalanobis_sq6<T: RealField + Copy>(l: &[[T; 6]; 6], inv_d: &[T; 6], b: &[T; 6]) -> T {
    let y0 = b[0];
    let y1 = b[1] - l[1][0] * y0;
    let y2 = b[2] - l[2][0] * y0 - l[2][1] * y1;
    let y3 = b[3] - l[3][0] * y0 - l[3][1] * y1 - l[3][2] * y2;
    let y4 = b[4] - l[4][0] * y0 - l[4][1] * y1 - l[4][2] * y2 - l[4][3] * y3;
    let y5 = b[5] - l[5][0] * y0 - l[5][1] * y1 - l[5][2] * y2 - l[5][3] * y3 - l[5][4] * y4;
    T::zero()
        + y0 * y0 * inv_d[0]
        + y1 * y1 * inv_d[1]
        + y2 * y2 * inv_d[2]
        + y3 * y3 * inv_d[3]
        + y4 * y4 * inv_d[4]
        + y5 * y5 * inv_d[5]
}

/// Solves `L·D·Lᵀ·x = b` in place for the 6×6 factors of `kalman::kernels::ldlt`, with
/// `kalman::kernels::ldlt_solve`'s operations in its order.
#[inline(always)]
fn ldlt_solve6<T: RealField + Copy>(l: &[[T; 6]; 6], inv_d: &[T; 6], b: &mut [T; 6]) {
    let [b0, b1, b2, b3, b4, b5] = *b;
    let b1 = b1 - l[1][0] * b0;
    let b2 = b2 - l[2][0] * b0 - l[2][1] * b1;
    let b3 = b3 - l[3][0] * b0 - l[3][1] * b1 - l[3][2] * b2;
    let b4 = b4 - l[4][0] * b0 - l[4][1] * b1 - l[4][2] * b2 - l[4][3] * b3;
    let b5 = b5 - l[5][0] * b0 - l[5][1] * b1 - l[5][2] * b2 - l[5][3] * b3 - l[5][4] * b4;
    let (b0, b1, b2, b3, b4, b5) =
        (b0 * inv_d[0], b1 * inv_d[1], b2 * inv_d[2], b3 * inv_d[3], b4 * inv_d[4], b5 * inv_d[5]);
    let b4 = b4 - l[5][4] * b5;
    let b3 = b3 - l[4][3] * b4 - l[5][3] * b5;
    let b2 = b2 - l[3][2] * b3 - l[4][2] * b4 - l[5][2] * b5;
    let b1 = b1 - l[2][1] * b2 - l[3][1] * b3 - l[4][1] * b4 - l[5][1] * b5;
    let b0 = b0 - l[1][0] * b1 - l[2][0] * b2 - l[3][0] * b3 - l[4][0] * b4 - l[5][0] * b5;
    *b = [b0, b1, b2, b3, b4, b5];
}

/// What [`pose_update_in_place`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PoseUpdate<T> {
    /// `νᵀ·S⁻¹·ν`.
    pub mahalanobis_sq: T,
    /// Whether the gate passed (then the state and covariance hold the corrected candidate).
    pub accepted: bool,
}

/// The Joseph-form update for a measurement of the first six states (`H = [I₆ | 0]`, the pose):
/// `kalman::kernels::selected_update` with `idx = [0, 1, 2, 3, 4, 5]`, the same operations in the
/// same order. Writes the candidate into `x_out`, `p_out` only if the gate passes; `None` if
/// `S = P[0:6, 0:6] + R` is not positive definite.
#[cfg(test)]
pub(crate) fn pose_update<T: RealField + Copy>(
    x: &[T; N],
    p: &Mat15<T>,
    nu: &[T; 6],
    r: &[[T; 6]; 6],
    gate: Option<T>,
    x_out: &mut [T; N],
    p_out: &mut Mat15<T>,
) -> Option<PoseUpdate<T>> {
    let (mut xc, mut pc) = (*x, *p);
    let update = pose_update_in_place(&mut xc, &mut pc, nu, r, gate)?;
    if update.accepted {
        (*x_out, *p_out) = (xc, pc);
    }
    Some(update)
}

/// The Joseph-form pose update of `pose_update` (its out-of-place form, for the tests) in place:
/// `x`, `p` become the corrected candidate if the gate passes and are untouched otherwise (and when
/// `S` is not positive definite). Every entry of `P⁺` depends on the old `P` only through `C`
/// (copied first) and through the same entry `P[i, j]`, read just before it is overwritten (lower
/// triangle; the mirrored upper entries are never read).
pub(crate) fn pose_update_in_place<T: RealField + Copy>(
    x: &mut [T; N],
    p: &mut Mat15<T>,
    nu: &[T; 6],
    r: &[[T; 6]; 6],
    gate: Option<T>,
) -> Option<PoseUpdate<T>> {
    // C = P·Hᵀ, rows c[j][m] = P[j, m] (column m, row j).
    // `C` and `K` live in flat zeroed blocks viewed as rows: `array::from_fn` would build each in
    // a temporary and copy it, and a `[[T; 6]; N]` is zeroed with one `memset` call per row.
    let mut c_storage = [T::zero(); 6 * N];
    let (c, _) = c_storage.as_chunks_mut::<6>();
    for (j, cj) in c.iter_mut().enumerate() {
        *cj = [p[0][j], p[1][j], p[2][j], p[3][j], p[4][j], p[5][j]];
    }
    let c: &[[T; 6]] = c;
    let (l, inv_d) = innovation_ldlt6(c, r)?;
    let mahalanobis_sq = mahalanobis_sq6(&l, &inv_d, nu);
    if let Some(threshold) = gate
        && !(mahalanobis_sq <= threshold)
    {
        return Some(PoseUpdate { mahalanobis_sq, accepted: false });
    }
    // K rows: k[j] = S⁻¹·C[j].
    let mut k_storage = [T::zero(); 6 * N];
    let (k, _) = k_storage.as_chunks_mut::<6>();
    for (kj, cj) in k.iter_mut().zip(c) {
        let mut row = *cj;
        ldlt_solve6(&l, &inv_d, &mut row);
        *kj = row;
    }
    let k: &[[T; 6]] = k;
    for jj in 0..N {
        x[jj] += dot6(&k[jj], nu);
    }
    // B = K·R − A·Hᵀ with A·Hᵀ[i][m] = C[i][m] − K[i]·C[m].
    // `R` as `measurement::pose_covariance` builds it (diagonal translation block, rotation block,
    // zero cross terms) lets `K·R` skip the products with its exact zeros: each skipped term of
    // the dense `dot6` is `k·(±0) = ±0` added to the running sum, which changes neither a non-zero
    // sum nor (up to the sign of a zero) a zero one, so the result is the dense one (`==`). A
    // non-finite `k` would make that term NaN, but then `P⁺[i, i]` is non-finite on both paths and
    // the commit check rejects it either way.
    let block = pose_noise_is_block_structured(r);
    let b: [[T; 6]; N] = core::array::from_fn(|i| {
        let (ki, ci) = (&k[i], &c[i]);
        let kr: [T; 6] = if block {
            let rot = |m: usize| ki[3] * r[m][3] + ki[4] * r[m][4] + ki[5] * r[m][5];
            [ki[0] * r[0][0], ki[1] * r[1][1], ki[2] * r[2][2], rot(3), rot(4), rot(5)]
        } else {
            core::array::from_fn(|m| dot6(ki, &r[m]))
        };
        core::array::from_fn(|m| kr[m] - sub_dot6(ci[m], ki, &c[m]))
    });
    // P⁺ = A + B·Kᵀ, lower triangle, mirrored (A rounded exactly as in B). Row by row (`i` outer),
    // so `K[i]` and `B[i]` stay in registers across the row and the columns, `C` and `K` rows are
    // walked by iterators (no index arithmetic); each entry is still computed by the same
    // operations in the same order, and only from its own old value (written after reading). Row
    // `i` of the lower triangle is collected in `row` and copied into the upper half (column `i`,
    // rows `0..=i`, not read again) afterwards.
    let mut row = [T::zero(); N];
    for i in 0..N {
        let (ki, bi) = (&k[i], &b[i]);
        for (((col, cj), kj), out) in p.iter_mut().zip(c).zip(k).zip(row.iter_mut()).take(i + 1) {
            let v = sub_dot6(col[i], ki, cj) + dot6(bi, kj);
            col[i] = v;
            *out = v;
        }
        for (dst, &v) in p[i].iter_mut().zip(&row).take(i + 1) {
            *dst = v;
        }
    }
    Some(PoseUpdate { mahalanobis_sq, accepted: true })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kalman::kernels as generic_kernels;
    use crate::omni::{JACOBIAN_PATTERN, transition, transition_compact};
    use coordinet_tests::rng::XorShift;
    use nalgebra::{SMatrix, SVector};

    type M15 = SMatrix<f64, N, N>;

    fn random_spd(rng: &mut XorShift, scale: f64) -> M15 {
        let a = M15::from_fn(|_, _| rng.normal() * scale);
        a * a.transpose() + M15::identity() * 1e-3
    }

    fn random_state(rng: &mut XorShift) -> SVector<f64, N> {
        let mut x = SVector::<f64, N>::from_fn(|_, _| rng.normal() * 3.0);
        x[3] = rng.uniform(-3.1, 3.1);
        x[4] = rng.uniform(-1.55, 1.55);
        x[5] = rng.uniform(-3.1, 3.1);
        x
    }

    /// Case `k` of a sweep: covariance scales 0.01, 1 and 30 in turn, and a state.
    fn random_case(rng: &mut XorShift, k: usize) -> (M15, SVector<f64, N>) {
        let p = random_spd(rng, [0.01, 1.0, 30.0][k % 3]);
        (p, random_state(rng))
    }

    /// `a·aᵀ + 10⁻³·I` with `a` normal times `scale`: a pose measurement noise.
    fn random_r(rng: &mut XorShift, scale: f64) -> SMatrix<f64, 6, 6> {
        let a = SMatrix::<f64, 6, 6>::from_fn(|_, _| rng.normal() * scale);
        a * a.transpose() + SMatrix::identity() * 1e-3
    }

    /// Bit-for-bit equality (`==`, so `+0 == −0`).
    fn same<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) -> bool {
        a.iter().zip(b.iter()).all(|(u, v)| u == v)
    }

    fn check_predict(p: &M15, x: &SVector<f64, N>, dt: f64) {
        let (_, jc) = transition_compact(x, dt, 1e-2);
        let jm = jc.to_matrix();
        assert_eq!(transition(x, dt, 1e-2).1, jm);
        let q = SVector::<f64, N>::from_fn(|i, _| 0.01 * (1 + i) as f64 * dt);
        let mut fast = M15::zeros();
        predict_covariance(&p.data.0, &jc, &q.data.0[0], &mut fast.data.0);
        let generic = generic_kernels::sparse_jpjt(p, &jm, &JACOBIAN_PATTERN, &q);
        assert!(same(&fast, &generic), "fast prediction differs from the generic kernel");
        let dense = jm * p * jm.transpose() + M15::from_diagonal(&q);
        let scale = dense.abs().max();
        assert!((fast - dense).abs().max() <= 1e-12 * scale);
        assert_eq!(fast, fast.transpose());
    }

    fn check_update(p: &M15, x: &SVector<f64, N>, r: &SMatrix<f64, 6, 6>, nu: &SVector<f64, 6>, gate: Option<f64>) {
        let idx = [0, 1, 2, 3, 4, 5];
        let generic = generic_kernels::selected_update(x, p, nu, &idx, r, gate);
        let mut xf = SVector::<f64, N>::zeros();
        let mut pf = M15::zeros();
        let fast =
            pose_update(&x.data.0[0], &p.data.0, &nu.data.0[0], &r.data.0, gate, &mut xf.data.0[0], &mut pf.data.0);
        let (Some(g), Some(f)) = (generic, fast) else { panic!("S not positive definite") };
        assert_eq!(g.mahalanobis_sq, f.mahalanobis_sq);
        assert_eq!(g.corrected.is_some(), f.accepted);
        if let Some((xg, pg)) = g.corrected {
            assert!(same(&xg, &xf) && same(&pg, &pf), "fast update differs from the generic kernel");
            // And the dense nalgebra Joseph form.
            let mut h = SMatrix::<f64, 6, N>::zeros();
            for (m, &i) in idx.iter().enumerate() {
                h[(m, i)] = 1.0;
            }
            let mut dense = crate::Ekf::new(*x, *p).unwrap();
            dense.update(nu, &h, r, None).unwrap();
            let scale = p.abs().max();
            assert!((dense.covariance() - pf).abs().max() <= 1e-9 * scale);
            assert!((dense.state() - xf).abs().max() <= 1e-9 * (1.0 + x.abs().max() + nu.abs().max()));
        }
    }

    #[test]
    fn predict_matches_generic_and_dense() {
        let mut rng = XorShift::new(21);
        for k in 0..200 {
            let (p, x) = random_case(&mut rng, k);
            check_predict(&p, &x, rng.uniform(0.001, 0.2));
        }
        // Near gimbal lock (guarded cos p).
        let mut x = random_state(&mut rng);
        x[4] = core::f64::consts::FRAC_PI_2 - 1e-4;
        check_predict(&random_spd(&mut rng, 1.0), &x, 0.1);
    }

    #[test]
    fn pose_update_matches_generic_and_dense() {
        let mut rng = XorShift::new(22);
        for k in 0..200 {
            let (p, x) = random_case(&mut rng, k);
            let r = random_r(&mut rng, 0.3);
            let nu = SVector::<f64, 6>::from_fn(|_, _| rng.normal());
            check_update(&p, &x, &r, &nu, None);
            check_update(&p, &x, &r, &nu, Some(3.0));
            // The filter's `R`: diagonal translation, rotation block (the structured `K·R`).
            let mut rb = SMatrix::<f64, 6, 6>::zeros();
            for i in 0..3 {
                rb[(i, i)] = r[(i, i)];
            }
            rb.fixed_view_mut::<3, 3>(3, 3).copy_from(&r.fixed_view::<3, 3>(3, 3));
            assert!(pose_noise_is_block_structured(&rb.data.0));
            check_update(&p, &x, &rb, &nu, None);
        }
    }

    #[test]
    fn block_structure_detection() {
        let mut r = [[0.0f32; 6]; 6];
        for (i, col) in r.iter_mut().enumerate() {
            col[i] = 1.0;
        }
        r[3][4] = 0.3;
        r[4][3] = 0.3;
        r[5][3] = -0.1;
        assert!(pose_noise_is_block_structured(&r));
        r[1][0] = -0.0;
        assert!(pose_noise_is_block_structured(&r));
        for (col, row, v) in [(1, 0, 1e-30), (0, 4, -2.0), (5, 2, f32::NAN), (3, 1, f32::INFINITY), (2, 1, 1e-45)] {
            let mut bad = r;
            bad[col][row] = v;
            assert!(!pose_noise_is_block_structured(&bad), "({col}, {row}) = {v}");
        }
    }

    /// The written-out 6×6 factorisation and Mahalanobis distance are the generic ones bit for bit,
    /// including the verdict on indefinite and non-finite `S`.
    #[test]
    fn ldlt6_equals_generic() {
        let mut rng = XorShift::new(23);
        for k in 0..300 {
            let p = random_spd(&mut rng, [0.01, 1.0, 30.0][k % 3]);
            let c: [[f64; 6]; N] = core::array::from_fn(|j| core::array::from_fn(|m| p[(j, m)]));
            let a = SMatrix::<f64, 6, 6>::from_fn(|_, _| rng.normal());
            // SPD, indefinite and non-finite R (R is not symmetrised by the caller).
            let mut r = a * a.transpose() + SMatrix::identity() * [1e-3, -40.0, 0.5][k % 3];
            r[(1, 0)] += 0.25;
            if k % 50 == 7 {
                r[(4, 2)] = f64::NAN;
            }
            let s = SMatrix::<f64, 6, 6>::from_fn(|a, b| {
                let (a, b) = if a >= b { (a, b) } else { (b, a) };
                c[a][b] + (r[(a, b)] + r[(b, a)]) * 0.5
            });
            let generic = generic_kernels::ldlt(&s);
            let fast = innovation_ldlt6(&c, &r.data.0);
            assert_eq!(generic.is_some(), fast.is_some(), "case {k}");
            if let (Some((lg, dg)), Some((lf, df))) = (generic, fast) {
                assert!(lg == lf && dg == df, "case {k}: factors differ");
                let nu: [f64; 6] = core::array::from_fn(|_| rng.normal());
                assert_eq!(generic_kernels::mahalanobis_sq(&lg, &dg, &nu), mahalanobis_sq6(&lf, &df, &nu));
            }
        }
    }

    #[test]
    fn pose_update_reports_non_positive_definite_s() {
        let p = [[0.0f32; N]; N];
        let r = [[0.0f32; 6]; 6];
        let (mut xo, mut po) = ([0.0f32; N], [[0.0f32; N]; N]);
        assert!(pose_update(&[0.0; N], &p, &[1.0; 6], &r, None, &mut xo, &mut po).is_none());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Any state, step and SPD covariance: the fast prediction is the generic one, bit for bit.
        #[test]
        fn prop_predict_equals_generic(seed in 0u64..u64::MAX, dt in 1e-4f64..1.0, scale in 1e-3f64..100.0) {
            let mut rng = XorShift::new(seed);
            let p = random_spd(&mut rng, scale);
            let x = random_state(&mut rng);
            check_predict(&p, &x, dt);
        }

        /// Any SPD covariance, measurement noise and innovation: the fast pose update is the generic
        /// one, bit for bit, and the dense Joseph form to rounding.
        #[test]
        fn prop_pose_update_equals_generic(seed in 0u64..u64::MAX, scale in 1e-3f64..100.0, rs in 1e-3f64..10.0) {
            let mut rng = XorShift::new(seed);
            let p = random_spd(&mut rng, scale);
            let x = random_state(&mut rng);
            let r = random_r(&mut rng, rs);
            let nu = SVector::<f64, 6>::from_fn(|_, _| rng.normal() * scale);
            check_update(&p, &x, &r, &nu, Some(22.458));
        }
    }
}
