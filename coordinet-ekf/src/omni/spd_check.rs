//! The invariant check of a 15×15 covariance: finite, exactly symmetric and positive definite,
//! in one pass, specialised to the state size.
//!
//! [`is_symmetric_positive_definite_15`] runs the square-root-free `L·D·Lᵀ` factorisation of
//! `kalman::kernels::ldlt` — the same floating-point operations in the same order, so its verdict
//! is `ldlt(a).is_some()` exactly (the tests require it) — with the inner products written out per
//! pivot (a Cortex-M built for size does not unroll loops, and the generic variable-length inner
//! loops cost several instructions per multiply-add), `L` and `L·D` packed into one 15×15 scratch
//! array (`L` below the diagonal, `L·D` transposed above it), and the exact symmetry test
//! `a[i, j] == a[j, i]` folded into the loop that reads the lower triangle.
//!
//! # Why this one check implies "every entry is finite"
//! - **Lower triangle and diagonal.** Every entry `a[i, j]` (`i > j`) enters `v = a[i, j] − Σ …`, and
//!   `L[i, j] = v / D[j]`. With every earlier pivot finite and positive, a non-finite `a[i, j]`
//!   makes `v` and `L[i, j]` non-finite; the pivot `D[i] = a[i, i] − Σₖ L[i, k]·v[i, k]` subtracts
//!   terms `v²/D[k]`, each `≥ 0`, `+∞` or NaN, so `D[i]` is `−∞` or NaN and fails `D[i] > 0 ∧ finite`.
//!   A non-finite diagonal entry makes its own pivot non-finite. Overflow inside the factorisation
//!   fails the same way (a conservative rejection, as in the generic check).
//! - **Upper triangle.** `a[j, i] == a[i, j]` for every pair, which is false for a NaN and, with the
//!   lower entry finite, forbids ±∞.
//!
//! So the check needs no separate finiteness scan of the 225 entries: it is strictly stronger than
//! the generic commit's `all_finite(P) ∧ diagonal > 0 ∧ is_positive_definite(P)` (it also verifies
//! exact symmetry, which the generic commit takes from construction) and cheaper.

use nalgebra::RealField;

use crate::omni::{Mat15, STATE_SIZE};

/// Whether `a` (`SMatrix` storage order, `a[column][row]`) is finite, exactly symmetric and
/// positive definite: every pivot of its `L·D·Lᵀ` factorisation (lower triangle read) is finite and
/// positive. Same verdict as `kalman::kernels::ldlt(a).is_some()` on a symmetric `a`, plus the
/// symmetry and finiteness guarantees explained in the module docs.
pub(crate) fn is_symmetric_positive_definite_15<T: RealField + Copy>(a: &Mat15<T>) -> bool {
    const N: usize = STATE_SIZE;
    // m[i][k], k < i: L[i, k]. m[k][i], k < i: (L·D)[i, k] = the raw v of `kalman::kernels::ldlt`.
    let mut m = [[T::zero(); N]; N];
    // `acc − Σₖ row[k]·ld[k]` over the listed `k`, subtracted left to right (ldlt's order).
    macro_rules! sub_dot {
        ($acc:expr, $row:expr, $ld:ident, [$($k:literal)*]) => {{
            #[allow(unused_mut)] // pivot 0 subtracts nothing
            let mut acc = $acc;
            $(acc -= $row[$k] * $ld[$k];)*
            acc
        }};
    }
    // One pivot `$j`, written out: `$ks` the earlier columns 0..$j, then each row `$i` below it.
    // Constant indices only, so the scratch array is split into scalars and never initialised.
    macro_rules! pivot {
        ($j:literal; $ks:tt; $($i:literal)*) => {{
            // Row j of L·D (ldlt's ld[j][..j]).
            #[allow(unused_variables)]
            let ld = column!(m, $j, $ks);
            let d = sub_dot!(a[$j][$j], m[$j], ld, $ks);
            if !(d > T::zero() && d.is_finite()) {
                return false;
            }
            #[allow(unused_variables)] // the last pivot has no rows below it
            let inv = T::one() / d;
            $({
                // a[$j][$i] is A[$i, $j] (lower), a[$i][$j] is A[$j, $i] (upper).
                let v = a[$j][$i];
                if v != a[$i][$j] {
                    return false;
                }
                let v = sub_dot!(v, m[$i], ld, $ks);
                m[$j][$i] = v;
                m[$i][$j] = v * inv;
            })*
        }};
    }
    // `[m[k][j] for k in ks]`.
    macro_rules! column {
        ($m:ident, $j:literal, [$($k:literal)*]) => {
            [$($m[$k][$j]),*] as [T; $j]
        };
    }
    pivot!(0; []; 1 2 3 4 5 6 7 8 9 10 11 12 13 14);
    pivot!(1; [0]; 2 3 4 5 6 7 8 9 10 11 12 13 14);
    pivot!(2; [0 1]; 3 4 5 6 7 8 9 10 11 12 13 14);
    pivot!(3; [0 1 2]; 4 5 6 7 8 9 10 11 12 13 14);
    pivot!(4; [0 1 2 3]; 5 6 7 8 9 10 11 12 13 14);
    pivot!(5; [0 1 2 3 4]; 6 7 8 9 10 11 12 13 14);
    pivot!(6; [0 1 2 3 4 5]; 7 8 9 10 11 12 13 14);
    pivot!(7; [0 1 2 3 4 5 6]; 8 9 10 11 12 13 14);
    pivot!(8; [0 1 2 3 4 5 6 7]; 9 10 11 12 13 14);
    pivot!(9; [0 1 2 3 4 5 6 7 8]; 10 11 12 13 14);
    pivot!(10; [0 1 2 3 4 5 6 7 8 9]; 11 12 13 14);
    pivot!(11; [0 1 2 3 4 5 6 7 8 9 10]; 12 13 14);
    pivot!(12; [0 1 2 3 4 5 6 7 8 9 10 11]; 13 14);
    pivot!(13; [0 1 2 3 4 5 6 7 8 9 10 11 12]; 14);
    pivot!(14; [0 1 2 3 4 5 6 7 8 9 10 11 12 13];);
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kalman::kernels;
    use coordinet_tests::rng::XorShift;
    use nalgebra::SMatrix;

    type M15 = SMatrix<f64, STATE_SIZE, STATE_SIZE>;

    fn check(a: &M15) -> bool {
        is_symmetric_positive_definite_15(&a.data.0)
    }

    fn check32(a: &M15) -> bool {
        is_symmetric_positive_definite_15(&a.map(|v| v as f32).data.0)
    }

    /// `a·aᵀ + shift·I` with `a` random normal: SPD for `shift > 0`, indefinite for large negative
    /// shifts, near-singular for tiny ones.
    fn shifted_gram(rng: &mut XorShift, shift: f64) -> M15 {
        let a = M15::from_fn(|_, _| rng.normal());
        let s = a * a.transpose() + M15::identity() * shift;
        // Exactly symmetric (the product is symmetric only up to rounding).
        s.upper_triangle() + s.upper_triangle().transpose() - M15::from_diagonal(&s.diagonal())
    }

    /// The verdict is exactly the generic `L·D·Lᵀ`'s (same operations) and, away from rounding
    /// ties, nalgebra's Cholesky, for SPD, indefinite and near-singular matrices, f64 and f32.
    #[test]
    fn agrees_with_ldlt_and_cholesky() {
        let mut rng = XorShift::new(31);
        let (mut accepted, mut rejected) = (0, 0);
        for k in 0..600 {
            let shift = [0.1, -1.0, -5.0, 1e-12, -1e-12, 1e-3][k % 6];
            let s = shifted_gram(&mut rng, shift);
            let verdict = check(&s);
            assert_eq!(verdict, kernels::ldlt(&s).is_some(), "case {k}");
            if shift.abs() > 1e-6 {
                assert_eq!(verdict, nalgebra::Cholesky::new(s).is_some(), "case {k}");
            }
            let sf = s.map(|v| v as f32);
            assert_eq!(check32(&s), kernels::ldlt(&sf).is_some(), "f32 case {k}");
            if verdict { accepted += 1 } else { rejected += 1 }
        }
        assert!(accepted > 150 && rejected > 150, "{accepted} accepted, {rejected} rejected");
    }

    /// A rank-deficient Gram matrix (14 random vectors in 15 dimensions) plus a tiny ridge straddles
    /// the boundary: the check must agree with the generic factorisation on both sides.
    #[test]
    fn near_singular_agrees_with_ldlt() {
        let mut rng = XorShift::new(32);
        for k in 0..400 {
            let b = SMatrix::<f64, STATE_SIZE, 14>::from_fn(|_, _| rng.normal());
            let g = b * b.transpose();
            let ridge = [1e-14, 1e-10, -1e-14, 0.0][k % 4];
            let s = g + M15::identity() * ridge;
            let s = (s + s.transpose()) * 0.5;
            assert_eq!(check(&s), kernels::ldlt(&s).is_some(), "case {k}");
            let sf = s.map(|v| v as f32);
            assert_eq!(check32(&s), kernels::ldlt(&sf).is_some(), "f32 case {k}");
        }
    }

    #[test]
    fn rejects_non_finite_asymmetric_and_indefinite() {
        let mut rng = XorShift::new(33);
        let base = shifted_gram(&mut rng, 0.5);
        assert!(check(&base) && check32(&base));
        for i in 0..STATE_SIZE {
            for j in 0..STATE_SIZE {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    // One entry only (then also asymmetric), and the symmetric pair.
                    let mut m = base;
                    m[(i, j)] = bad;
                    assert!(!check(&m) && !check32(&m), "({i}, {j}) = {bad}");
                    m[(j, i)] = bad;
                    assert!(!check(&m) && !check32(&m), "({i}, {j}) and ({j}, {i}) = {bad}");
                }
                if i != j {
                    // Asymmetric by one ulp in either triangle.
                    let mut m = base;
                    m[(i, j)] = m[(i, j)] * (1.0 + f64::EPSILON) + f64::MIN_POSITIVE;
                    assert!(!check(&m), "asymmetric at ({i}, {j})");
                    let mut m = base.map(|v| v as f32);
                    m[(i, j)] = m[(i, j)] * (1.0 + f32::EPSILON) + f32::MIN_POSITIVE;
                    assert!(!is_symmetric_positive_definite_15(&m.data.0), "f32 asymmetric at ({i}, {j})");
                }
            }
            // A non-positive diagonal entry.
            let mut m = base;
            m[(i, i)] = 0.0;
            assert!(!check(&m));
            m[(i, i)] = -1.0;
            assert!(!check(&m));
        }
        assert!(!check(&M15::zeros()));
        assert!(!check(&-M15::identity()));
        assert!(check(&M15::identity()));
        // Entries near the overflow threshold: rejected (conservatively) or accepted, but never with
        // a non-finite pivot.
        let huge = M15::identity() * f64::MAX;
        assert!(check(&huge));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// Random symmetric matrices of every kind (SPD, indefinite, near-singular, scaled over many
        /// orders of magnitude): the verdict is the generic factorisation's, in f64 and f32.
        #[test]
        fn prop_equals_generic_ldlt(seed in 0u64..u64::MAX, shift in -2.0f64..2.0, exp in -20i32..20) {
            let mut rng = XorShift::new(seed);
            let s = shifted_gram(&mut rng, shift) * 10f64.powi(exp);
            proptest::prop_assert_eq!(check(&s), kernels::ldlt(&s).is_some());
            let sf = s.map(|v| v as f32);
            proptest::prop_assert_eq!(check32(&s), kernels::ldlt(&sf).is_some());
        }
    }
}
