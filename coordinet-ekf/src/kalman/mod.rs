//! The generic fixed-size extended Kalman filter core.
//!
//! [`Ekf<T, N>`] holds a state `x ∈ Tᴺ` and its covariance `P ∈ Tᴺˣᴺ` and knows nothing about what
//! the states mean: the motion model supplies the predicted state and its Jacobian, the measurement
//! model supplies the innovation (so it can wrap angles) and its Jacobian. Its hot loops are the
//! array kernels of the private `kalman::kernels` module; the 15-state model's in-place
//! specialisation of this core is in [`crate::omni`].
//!
//! # Numerics
//! - **Prediction**: `P ← J·P·Jᵀ + Q`, then explicit symmetrisation `P ← (P + Pᵀ)/2`.
//!   [`Ekf::predict_sparse`] computes the same product from a row sparsity pattern of `J` (a motion
//!   model's Jacobian is mostly zeros: the omnidirectional one has 58 non-zeros of 225);
//!   [`Ekf::predict`] is the dense reference it is tested against.
//! - **Correction**: the innovation covariance `S = H·P·Hᵀ + R` is factorised by Cholesky (never
//!   inverted; the kernels use the square-root-free `L·D·Lᵀ` form); the squared Mahalanobis
//!   distance `d² = νᵀ·S⁻¹·ν` and the gain `K = P·Hᵀ·S⁻¹` come from triangular solves with that
//!   factor. The covariance uses the **Joseph form** `P ← (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ`, which
//!   stays symmetric positive semi-definite for any gain and is far less sensitive to rounding than
//!   `(I − K·H)·P`, then is symmetrised. [`Ekf::update_selected`] is the same update for a
//!   measurement that observes a subset of the states directly (`H` a selection matrix, as in
//!   robot_localization): it reads `H·P` and `P·Hᵀ` as rows and columns of `P` instead of
//!   multiplying by `H`; [`Ekf::update`] is the dense reference.
//! - **Commit or nothing**: every public operation computes into temporaries and checks that the new
//!   state is finite and the new covariance finite, symmetric and positive definite before writing
//!   it; otherwise it returns an [`EkfError`] and the filter is unchanged.

pub(crate) mod kernels;

use nalgebra::{Cholesky, RealField, SMatrix, SVector};

use crate::error::{EkfError, Quantity};
use crate::numeric::{all_finite, is_symmetric_positive_definite, symmetrised};

/// The outcome of one correction: the gate decision and the squared Mahalanobis distance.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Correction<T> {
    /// `d² = νᵀ·S⁻¹·ν` of the innovation `ν` under the innovation covariance `S`.
    pub mahalanobis_sq: T,
    /// Whether the measurement passed the gate and was applied.
    pub accepted: bool,
}

/// A fixed-size extended Kalman filter: state, covariance and the predict/correct equations.
///
/// Invariant: `x` is finite, `P` is finite, exactly symmetric and positive definite (its Cholesky
/// factorisation succeeds). Finiteness and definiteness are checked at construction and before
/// every commit; exact symmetry holds by construction (`new` symmetrises, every operation
/// symmetrises or mirrors its result).
///
/// # Example
/// A 1-D constant-velocity filter observing position:
/// ```
/// use coordinet_ekf::Ekf;
/// use nalgebra::{Matrix1, Matrix1x2, Matrix2, Vector1, Vector2};
///
/// let mut ekf = Ekf::<f64, 2>::new(Vector2::new(0.0, 1.0), Matrix2::identity()).unwrap();
/// let dt = 0.1;
/// let f = Matrix2::new(1.0, dt, 0.0, 1.0);
/// let x_pred = f * ekf.state();
/// ekf.predict(&x_pred, &f, &(Matrix2::identity() * 1e-3)).unwrap();
/// let h = Matrix1x2::new(1.0, 0.0);
/// let innovation = Vector1::new(0.12) - h * ekf.state();
/// let c = ekf.update(&innovation, &h, &Matrix1::new(0.01), Some(10.83)).unwrap();
/// assert!(c.accepted && c.mahalanobis_sq < 1.0);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf<T: RealField + Copy, const N: usize> {
    pub(crate) x: SVector<T, N>,
    pub(crate) p: SMatrix<T, N, N>,
}

impl<T: RealField + Copy, const N: usize> Ekf<T, N> {
    /// A filter with state `x` and covariance `p` (symmetrised).
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] if an entry is not finite; [`EkfError::NotPositiveDefinite`] if `p` is
    /// not symmetric positive definite (Cholesky fails).
    pub fn new(x: SVector<T, N>, p: SMatrix<T, N, N>) -> Result<Self, EkfError> {
        if !all_finite(x.as_slice()) || !all_finite(p.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::ProcessModel));
        }
        let p = symmetrised(&p);
        if !kernels::is_positive_definite(&p) {
            return Err(EkfError::NotPositiveDefinite);
        }
        Ok(Ekf { x, p })
    }

    /// The state estimate.
    pub fn state(&self) -> &SVector<T, N> {
        &self.x
    }

    /// The state covariance (exactly symmetric).
    pub fn covariance(&self) -> &SMatrix<T, N, N> {
        &self.p
    }

    /// Whether the covariance is exactly symmetric, finite, and positive definite (its Cholesky
    /// factorisation succeeds). `O(N³)`: meant for tests and diagnostics.
    #[must_use]
    pub fn is_symmetric_positive_definite(&self) -> bool {
        is_symmetric_positive_definite(&self.p)
    }

    /// Replaces the state, keeping the covariance (for example to wrap angles).
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] if an entry is not finite; the filter is then unchanged.
    pub fn set_state(&mut self, x: SVector<T, N>) -> Result<(), EkfError> {
        if !all_finite(x.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::ProcessModel));
        }
        self.x = x;
        Ok(())
    }

    /// Prediction with a dense Jacobian: `x ← x_pred`, `P ← J·P·Jᵀ + Q` (symmetrised).
    ///
    /// `q` is the process noise already scaled for the step (robot_localization uses `Δt·Q`).
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] for a non-finite input, [`EkfError::NotPositiveDefinite`] if the result
    /// is not finite or has a non-positive diagonal. The filter is then unchanged.
    pub fn predict(
        &mut self,
        x_pred: &SVector<T, N>,
        jacobian: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
    ) -> Result<(), EkfError> {
        if !all_finite(x_pred.as_slice()) || !all_finite(jacobian.as_slice()) || !all_finite(q.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::ProcessModel));
        }
        let p = symmetrised(&(jacobian * self.p * jacobian.transpose() + q));
        self.commit(*x_pred, p)
    }

    /// Prediction with a sparse Jacobian and diagonal process noise:
    /// `x ← x_pred`, `P ← J·P·Jᵀ + diag(q_diag)` (symmetrised).
    ///
    /// `pattern[i]` lists the columns where row `i` of `jacobian` may be non-zero (including the
    /// diagonal if it is non-zero); every other entry of `jacobian` is treated as zero. The result
    /// equals [`Ekf::predict`] with the same (zero-completed) Jacobian up to rounding, which the unit
    /// tests check.
    ///
    /// # Errors
    /// As [`Ekf::predict`]; [`EkfError::InvalidConfig`] if a pattern index is `>= N`.
    pub fn predict_sparse(
        &mut self,
        x_pred: &SVector<T, N>,
        jacobian: &SMatrix<T, N, N>,
        pattern: &[&[usize]; N],
        q_diag: &SVector<T, N>,
    ) -> Result<(), EkfError> {
        self.predict_sparse_with(x_pred, jacobian, pattern, q_diag, |_, _| {})
    }

    /// [`Ekf::predict_sparse`] with a model-specific `post` step (wrap angles, apply constraints)
    /// run on the candidate state and covariance *before* the invariant is checked and committed.
    /// `post` must keep the covariance symmetric.
    ///
    /// # Errors
    /// As [`Ekf::predict_sparse`].
    pub fn predict_sparse_with(
        &mut self,
        x_pred: &SVector<T, N>,
        jacobian: &SMatrix<T, N, N>,
        pattern: &[&[usize]; N],
        q_diag: &SVector<T, N>,
        post: impl FnOnce(&mut SVector<T, N>, &mut SMatrix<T, N, N>),
    ) -> Result<(), EkfError> {
        if pattern.iter().any(|row| row.iter().any(|&k| k >= N)) {
            return Err(EkfError::InvalidConfig("Jacobian pattern index out of range"));
        }
        if !all_finite(x_pred.as_slice()) || !all_finite(jacobian.as_slice()) || !all_finite(q_diag.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::ProcessModel));
        }
        let mut p = kernels::sparse_jpjt(&self.p, jacobian, pattern, q_diag);
        let mut x = *x_pred;
        post(&mut x, &mut p);
        self.commit(x, p)
    }

    /// Correction with a dense measurement Jacobian `h` (the reference implementation).
    ///
    /// `innovation` is `z − h(x)` as computed by the measurement model (angle components wrapped),
    /// `r` the measurement noise covariance (symmetric positive semi-definite; `S = H·P·Hᵀ + R` must be
    /// positive definite). With `gate = Some(threshold)` the update is applied only if
    /// `d² <= threshold`; otherwise the filter is unchanged and `accepted` is false.
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] for a non-finite input; [`EkfError::NotPositiveDefinite`] if `S` is not
    /// positive definite or the result is not finite. The filter is then unchanged.
    pub fn update<const M: usize>(
        &mut self,
        innovation: &SVector<T, M>,
        h: &SMatrix<T, M, N>,
        r: &SMatrix<T, M, M>,
        gate: Option<T>,
    ) -> Result<Correction<T>, EkfError> {
        if !all_finite(innovation.as_slice()) || !all_finite(h.as_slice()) || !all_finite(r.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::MeasurementModel));
        }
        let pht = self.p * h.transpose();
        let s = symmetrised(&(h * pht + r));
        let chol = Cholesky::new(s).ok_or(EkfError::NotPositiveDefinite)?;
        let mahalanobis_sq = innovation.dot(&chol.solve(innovation));
        if !passes(mahalanobis_sq, gate) {
            return Ok(Correction { mahalanobis_sq, accepted: false });
        }
        // K = P·Hᵀ·S⁻¹, i.e. Kᵀ = S⁻¹·(P·Hᵀ)ᵀ since S is symmetric.
        let k = chol.solve(&pht.transpose()).transpose();
        let x = self.x + k * innovation;
        let i_kh = SMatrix::<T, N, N>::identity() - k * h;
        let p = symmetrised(&(i_kh * self.p * i_kh.transpose() + k * r * k.transpose()));
        self.commit(x, p)?;
        Ok(Correction { mahalanobis_sq, accepted: true })
    }

    /// Correction for a measurement that observes states `indices` directly (`H` the selection
    /// matrix with `H[m, indices[m]] = 1`): the same Joseph-form update as [`Ekf::update`], computed
    /// from rows and columns of `P`.
    ///
    /// With `C = P·Hᵀ = P[:, indices]` and `A = (I − K·H)·P = P − K·Cᵀ`, the Joseph form is
    /// `A·(I − K·H)ᵀ + K·R·Kᵀ = A + (K·R − A[:, indices])·Kᵀ`.
    ///
    /// # Errors
    /// As [`Ekf::update`]; [`EkfError::InvalidConfig`] if an index is `>= N`.
    pub fn update_selected<const M: usize>(
        &mut self,
        innovation: &SVector<T, M>,
        indices: &[usize; M],
        r: &SMatrix<T, M, M>,
        gate: Option<T>,
    ) -> Result<Correction<T>, EkfError> {
        self.update_selected_with(innovation, indices, r, gate, |_, _| {})
    }

    /// [`Ekf::update_selected`] with a model-specific `post` step run on the corrected candidate
    /// before the invariant is checked and committed (not run when the gate rejects). `post` must
    /// keep the covariance symmetric.
    ///
    /// # Errors
    /// As [`Ekf::update_selected`].
    pub fn update_selected_with<const M: usize>(
        &mut self,
        innovation: &SVector<T, M>,
        indices: &[usize; M],
        r: &SMatrix<T, M, M>,
        gate: Option<T>,
        post: impl FnOnce(&mut SVector<T, N>, &mut SMatrix<T, N, N>),
    ) -> Result<Correction<T>, EkfError> {
        if indices.iter().any(|&i| i >= N) {
            return Err(EkfError::InvalidConfig("measurement index out of range"));
        }
        if !all_finite(innovation.as_slice()) || !all_finite(r.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::MeasurementModel));
        }
        let update = kernels::selected_update(&self.x, &self.p, innovation, indices, r, gate)
            .ok_or(EkfError::NotPositiveDefinite)?;
        let mahalanobis_sq = update.mahalanobis_sq;
        let Some((mut x, mut p)) = update.corrected else {
            return Ok(Correction { mahalanobis_sq, accepted: false });
        };
        post(&mut x, &mut p);
        self.commit(x, p)?;
        Ok(Correction { mahalanobis_sq, accepted: true })
    }

    /// Writes `x`, `p` if they satisfy the invariant of [`Ekf`], else reports failure and keeps the
    /// old ones. Exact symmetry is not re-tested here: every caller symmetrises or mirrors its
    /// result, and a `post` step must keep it.
    fn commit(&mut self, x: SVector<T, N>, p: SMatrix<T, N, N>) -> Result<(), EkfError> {
        let diag_ok = (0..N).all(|i| p[(i, i)] > T::zero());
        if !all_finite(x.as_slice()) || !all_finite(p.as_slice()) || !diag_ok {
            return Err(EkfError::NotPositiveDefinite);
        }
        // Mathematically guaranteed by the Joseph form and J·P·Jᵀ + Q, but rounding (f32, badly
        // conditioned P) can lose it; this O(N³/6) check (L·D·Lᵀ: every pivot positive) is what
        // makes the invariant unconditional.
        if !kernels::is_positive_definite(&p) {
            return Err(EkfError::NotPositiveDefinite);
        }
        self.x = x;
        self.p = p;
        Ok(())
    }
}

/// Whether `d²` passes the gate (`None`: always). A NaN distance never passes.
fn passes<T: RealField + Copy>(mahalanobis_sq: T, gate: Option<T>) -> bool {
    match gate {
        None => true,
        Some(threshold) => mahalanobis_sq <= threshold,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_tests::rng::XorShift;
    use nalgebra::{Matrix3, SMatrix, Vector3};

    fn random_spd<const N: usize>(seed: u64) -> SMatrix<f64, N, N> {
        let mut rng = XorShift::new(seed);
        let a = SMatrix::<f64, N, N>::from_fn(|_, _| rng.normal());
        a * a.transpose() + SMatrix::<f64, N, N>::identity() * 0.1
    }

    #[test]
    fn new_rejects_bad_covariance() {
        let x = Vector3::zeros();
        assert_eq!(Ekf::<f64, 3>::new(x, -Matrix3::identity()).unwrap_err(), EkfError::NotPositiveDefinite);
        let mut p = Matrix3::identity();
        p[(1, 1)] = f64::NAN;
        assert_eq!(Ekf::<f64, 3>::new(x, p).unwrap_err(), EkfError::NonFinite(Quantity::ProcessModel));
    }

    #[test]
    fn sparse_predict_matches_dense() {
        let mut rng = XorShift::new(7);
        let pattern: [&[usize]; 5] = [&[0, 2, 4], &[1], &[1, 2], &[3, 0], &[4, 3, 1]];
        for seed in 0..50 {
            let p0 = random_spd::<5>(seed);
            let mut j = SMatrix::<f64, 5, 5>::zeros();
            for (i, row) in pattern.iter().enumerate() {
                for &k in row.iter() {
                    j[(i, k)] = rng.normal();
                }
            }
            let q = SVector::<f64, 5>::from_fn(|_, _| rng.uniform(0.01, 1.0));
            let x = SVector::<f64, 5>::from_fn(|_, _| rng.normal());
            let mut dense = Ekf::new(x, p0).unwrap();
            let mut sparse = dense.clone();
            dense.predict(&x, &j, &SMatrix::from_diagonal(&q)).unwrap();
            sparse.predict_sparse(&x, &j, &pattern, &q).unwrap();
            let err = (dense.covariance() - sparse.covariance()).abs().max();
            assert!(err < 1e-10 * dense.covariance().abs().max(), "seed {seed}: {err}");
            assert_eq!(*sparse.covariance(), sparse.covariance().transpose());
        }
    }

    #[test]
    fn selected_update_matches_dense_joseph() {
        let mut rng = XorShift::new(11);
        let indices = [4usize, 0, 2];
        for seed in 0..50 {
            let p0 = random_spd::<6>(seed + 100);
            let x = SVector::<f64, 6>::from_fn(|_, _| rng.normal());
            let r = random_spd::<3>(seed + 200);
            let nu = Vector3::from_fn(|_, _| rng.normal());
            let mut h = SMatrix::<f64, 3, 6>::zeros();
            for (m, &i) in indices.iter().enumerate() {
                h[(m, i)] = 1.0;
            }
            let mut dense = Ekf::new(x, p0).unwrap();
            let mut sel = dense.clone();
            let cd = dense.update(&nu, &h, &r, None).unwrap();
            let cs = sel.update_selected(&nu, &indices, &r, None).unwrap();
            assert!((cd.mahalanobis_sq - cs.mahalanobis_sq).abs() < 1e-9 * (1.0 + cd.mahalanobis_sq));
            assert!((dense.state() - sel.state()).abs().max() < 1e-9);
            let scale = dense.covariance().abs().max();
            assert!((dense.covariance() - sel.covariance()).abs().max() < 1e-9 * scale, "seed {seed}");
            assert!(sel.is_symmetric_positive_definite());
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// The fast selected-state Joseph update equals the dense reference for any SPD `P`, `R`,
        /// any innovation and any choice of measured states.
        #[test]
        fn prop_selected_update_equals_dense(
            a in proptest::collection::vec(-3.0f64..3.0, 36),
            b in proptest::collection::vec(-3.0f64..3.0, 4),
            nu in proptest::collection::vec(-10.0f64..10.0, 2),
            i0 in 0usize..6,
            step in 1usize..6,
        ) {
            let idx = [i0, (i0 + step) % 6];
            let am = SMatrix::<f64, 6, 6>::from_iterator(a);
            let p = am * am.transpose() + SMatrix::identity() * 0.05;
            let bm = SMatrix::<f64, 2, 2>::from_iterator(b);
            let r = bm * bm.transpose() + SMatrix::identity() * 0.05;
            let nu = SVector::<f64, 2>::from_iterator(nu);
            let mut h = SMatrix::<f64, 2, 6>::zeros();
            h[(0, idx[0])] = 1.0;
            h[(1, idx[1])] = 1.0;
            let mut dense = Ekf::new(SVector::zeros(), p).unwrap();
            let mut sel = dense.clone();
            let cd = dense.update(&nu, &h, &r, None).unwrap();
            let cs = sel.update_selected(&nu, &idx, &r, None).unwrap();
            proptest::prop_assert!((cd.mahalanobis_sq - cs.mahalanobis_sq).abs() <= 1e-8 * (1.0 + cd.mahalanobis_sq));
            let scale = p.abs().max();
            proptest::prop_assert!((dense.covariance() - sel.covariance()).abs().max() <= 1e-8 * scale);
            proptest::prop_assert!((dense.state() - sel.state()).abs().max() <= 1e-8 * (1.0 + nu.abs().max()));
        }

        /// The sparse prediction equals the dense one for a random sparsity pattern.
        #[test]
        fn prop_sparse_predict_equals_dense(
            a in proptest::collection::vec(-3.0f64..3.0, 16),
            jv in proptest::collection::vec(-2.0f64..2.0, 16),
            mask in proptest::collection::vec(proptest::bool::ANY, 16),
        ) {
            let am = SMatrix::<f64, 4, 4>::from_iterator(a);
            let p = am * am.transpose() + SMatrix::identity() * 0.05;
            let mut rows: [[usize; 4]; 4] = [[0; 4]; 4];
            let mut lens = [0usize; 4];
            let mut j = SMatrix::<f64, 4, 4>::zeros();
            for r in 0..4 {
                for c in 0..4 {
                    if mask[r * 4 + c] {
                        j[(r, c)] = jv[r * 4 + c];
                        rows[r][lens[r]] = c;
                        lens[r] += 1;
                    }
                }
            }
            let pattern: [&[usize]; 4] = [&rows[0][..lens[0]], &rows[1][..lens[1]], &rows[2][..lens[2]], &rows[3][..lens[3]]];
            let q = SVector::<f64, 4>::from_element(0.1);
            let mut dense = Ekf::new(SVector::zeros(), p).unwrap();
            let mut sparse = dense.clone();
            dense.predict(&SVector::zeros(), &j, &SMatrix::from_diagonal(&q)).unwrap();
            sparse.predict_sparse(&SVector::zeros(), &j, &pattern, &q).unwrap();
            let scale = dense.covariance().abs().max();
            proptest::prop_assert!((dense.covariance() - sparse.covariance()).abs().max() <= 1e-10 * scale);
        }
    }

    #[test]
    fn scalar_update_matches_textbook() {
        // 1-D: P = 4, R = 1, ν = 2 → S = 5, K = 0.8, x = 1.6, P = 0.8, d² = 0.8.
        let mut ekf = Ekf::<f64, 1>::new(SVector::zeros(), nalgebra::Matrix1::new(4.0)).unwrap();
        let c = ekf.update_selected(&SVector::from([2.0]), &[0], &nalgebra::Matrix1::new(1.0), Some(10.0)).unwrap();
        assert!(c.accepted);
        assert!((c.mahalanobis_sq - 0.8).abs() < 1e-12);
        assert!((ekf.state()[0] - 1.6).abs() < 1e-12);
        assert!((ekf.covariance()[(0, 0)] - 0.8).abs() < 1e-12);
    }

    #[test]
    fn gate_rejects_and_leaves_filter_unchanged() {
        let mut ekf = Ekf::<f32, 2>::new(SVector::zeros(), SMatrix::identity()).unwrap();
        let before = ekf.clone();
        let c = ekf.update_selected(&SVector::from([100.0]), &[1], &nalgebra::Matrix1::new(1.0), Some(10.83)).unwrap();
        assert!(!c.accepted);
        assert!((c.mahalanobis_sq - 5000.0).abs() < 1e-2);
        assert_eq!(ekf, before);
    }

    #[test]
    fn errors_leave_filter_unchanged() {
        let mut ekf = Ekf::<f32, 2>::new(SVector::zeros(), SMatrix::identity()).unwrap();
        let before = ekf.clone();
        let nan = SVector::from([f32::NAN]);
        assert!(ekf.update_selected(&nan, &[0], &nalgebra::Matrix1::new(1.0), None).is_err());
        assert!(ekf.update_selected(&SVector::from([1.0]), &[2], &nalgebra::Matrix1::new(1.0), None).is_err());
        // R = −1 makes S = 0: not positive definite.
        let e = ekf.update_selected(&SVector::from([1.0]), &[0], &nalgebra::Matrix1::new(-1.0), None);
        assert_eq!(e.unwrap_err(), EkfError::NotPositiveDefinite);
        let big = SMatrix::<f32, 2, 2>::identity() * 1e30;
        assert_eq!(
            ekf.predict(&SVector::zeros(), &big, &SMatrix::identity()).unwrap_err(),
            EkfError::NotPositiveDefinite
        );
        assert_eq!(ekf, before);
    }
}
