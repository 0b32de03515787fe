//! The generic core [`Ekf`] specialised to the 15-state model: the in-place prediction and pose
//! update that [`CoordinetEkf`](crate::CoordinetEkf) runs, and the one-pass invariant check.
//!
//! Each computes the same result, bit for bit, as the generic path it replaces (the unit tests
//! require it): the prediction as [`Ekf::predict_sparse_with`] with
//! [`JACOBIAN_PATTERN`](crate::omni::JACOBIAN_PATTERN) and the full Jacobian, the pose update as
//! [`Ekf::update_selected_with`] with the indices `0..6`. Unlike
//! those, they work **in place** (no 15×15 candidate to clear and copy back), so they are not
//! commit-or-nothing on their own: when the result fails the invariant it is left in the filter,
//! and the caller discards it. `CoordinetEkf` does (a failed prediction resets the filter,
//! `update_coordinet` restores the snapshot it takes before predicting), which keeps its public
//! commit-or-nothing guarantee. Errors found before anything is written (non-finite input, a
//! non-positive-definite `S`, a gate rejection) leave the filter unchanged.

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::{EkfError, Quantity};
use crate::kalman::{Correction, Ekf};
use crate::numeric::all_finite;
use crate::omni::kernels;
use crate::omni::spd_check::is_symmetric_positive_definite_15;
use crate::omni::{OmniJacobian, STATE_SIZE};

impl<T: RealField + Copy> Ekf<T, STATE_SIZE> {
    /// The prediction with the compact Jacobian of [`transition_compact`](crate::omni::transition_compact),
    /// then `post`, **without its invariant check**: the check is deferred, not skipped. The caller
    /// must run [`Ekf::check_omni`] on this result, or on a later result computed from it, before
    /// anything is committed; `CoordinetEkf::update_coordinet` lets the check of the corrected
    /// covariance prove the prediction too (one factorisation per cycle).
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] for a non-finite input; the filter is then unchanged.
    pub(crate) fn predict_omni_check_deferred(
        &mut self,
        x_pred: &SVector<T, STATE_SIZE>,
        jacobian: &OmniJacobian<T>,
        q_diag: &SVector<T, STATE_SIZE>,
        post: impl FnOnce(&mut SVector<T, STATE_SIZE>, &mut SMatrix<T, STATE_SIZE, STATE_SIZE>),
    ) -> Result<(), EkfError> {
        if !all_finite(x_pred.as_slice()) || !jacobian.all_finite() || !all_finite(q_diag.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::ProcessModel));
        }
        kernels::predict_covariance_in_place(&mut self.p.data.0, jacobian, &q_diag.data.0[0]);
        self.x = *x_pred;
        post(&mut self.x, &mut self.p);
        Ok(())
    }

    /// The gated Joseph-form update with the pose measurement (`H = [I₆ | 0]`), then `post` and
    /// [`Ekf::check_omni`] if the gate passed.
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] for a non-finite input, [`EkfError::NotPositiveDefinite`] for a
    /// non-positive-definite `S` (the filter is then unchanged) or a corrected result that fails
    /// the invariant (left in the filter for the caller to discard, see the module docs).
    pub(crate) fn update_pose_in_place(
        &mut self,
        innovation: &SVector<T, 6>,
        r: &SMatrix<T, 6, 6>,
        gate: Option<T>,
        post: impl FnOnce(&mut SVector<T, STATE_SIZE>, &mut SMatrix<T, STATE_SIZE, STATE_SIZE>),
    ) -> Result<Correction<T>, EkfError> {
        if !all_finite(innovation.as_slice()) || !all_finite(r.as_slice()) {
            return Err(EkfError::NonFinite(Quantity::MeasurementModel));
        }
        let update = kernels::pose_update_in_place(
            &mut self.x.data.0[0],
            &mut self.p.data.0,
            &innovation.data.0[0],
            &r.data.0,
            gate,
        )
        .ok_or(EkfError::NotPositiveDefinite)?;
        let mahalanobis_sq = update.mahalanobis_sq;
        if !update.accepted {
            return Ok(Correction { mahalanobis_sq, accepted: false });
        }
        post(&mut self.x, &mut self.p);
        self.check_omni()?;
        Ok(Correction { mahalanobis_sq, accepted: true })
    }

    /// The invariant of [`Ekf`] (finite state; finite, exactly symmetric, positive definite
    /// covariance) on the filter's own state, in one pass: the factorisation of
    /// [`is_symmetric_positive_definite_15`] also proves every entry of `P` finite (see its
    /// module), so `P` is not scanned separately.
    ///
    /// # Errors
    /// [`EkfError::NotPositiveDefinite`] if the invariant does not hold.
    pub(crate) fn check_omni(&self) -> Result<(), EkfError> {
        if !all_finite(self.x.as_slice()) || !is_symmetric_positive_definite_15(&self.p.data.0) {
            return Err(EkfError::NotPositiveDefinite);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numeric::symmetrised;
    use crate::omni::{JACOBIAN_PATTERN, transition_compact};
    use coordinet_tests::rng::XorShift;

    fn random_spd(rng: &mut XorShift) -> SMatrix<f64, STATE_SIZE, STATE_SIZE> {
        let a = SMatrix::<f64, STATE_SIZE, STATE_SIZE>::from_fn(|_, _| rng.normal());
        symmetrised(&(a * a.transpose() + SMatrix::identity() * 0.1))
    }

    /// The in-place paths equal the generic commit-or-nothing ones bit for bit when they succeed,
    /// and leave the filter unchanged on a gate rejection, a non-positive-definite `S` and
    /// non-finite input (only a failed final check leaves the result for the caller to discard).
    #[test]
    fn in_place_paths_match_generic_and_keep_filter_on_early_errors() {
        let mut rng = XorShift::new(41);
        for seed in 0..20 {
            let p = random_spd(&mut rng);
            let x = SVector::<f64, STATE_SIZE>::from_fn(|_, _| rng.normal());
            let ekf = Ekf::new(x, p).unwrap();
            // Prediction.
            let (f, j) = transition_compact(&x, rng.uniform(0.01, 0.2), 0.01);
            let q = SVector::<f64, STATE_SIZE>::from_fn(|_, _| rng.uniform(0.0, 0.05));
            let (mut fast, mut generic) = (ekf.clone(), ekf.clone());
            fast.predict_omni_check_deferred(&f, &j, &q, |_, _| {}).unwrap();
            fast.check_omni().unwrap();
            generic.predict_sparse(&f, &j.to_matrix(), &JACOBIAN_PATTERN, &q).unwrap();
            assert_eq!(fast, generic, "seed {seed}: prediction");
            let mut bad = f;
            bad[3] = f64::NAN;
            let mut same = ekf.clone();
            assert!(same.predict_omni_check_deferred(&bad, &j, &q, |_, _| {}).is_err());
            assert_eq!(same, ekf);
            // Pose update.
            let a = SMatrix::<f64, 6, 6>::from_fn(|_, _| rng.normal() * 0.3);
            let r = a * a.transpose() + SMatrix::identity() * 1e-3;
            let nu = SVector::<f64, 6>::from_fn(|_, _| rng.normal());
            let (mut fast, mut generic) = (ekf.clone(), ekf.clone());
            let cf = fast.update_pose_in_place(&nu, &r, None, |_, _| {}).unwrap();
            let cg = generic.update_selected(&nu, &[0, 1, 2, 3, 4, 5], &r, None).unwrap();
            assert_eq!(cf, cg);
            assert_eq!(fast, generic, "seed {seed}: update");
            let mut same = ekf.clone();
            let far = nu * 1e4;
            assert!(!same.update_pose_in_place(&far, &r, Some(22.458), |_, _| {}).unwrap().accepted);
            assert_eq!(same, ekf);
            let not_pd = -SMatrix::<f64, 6, 6>::identity() * 1e9;
            assert_eq!(same.update_pose_in_place(&nu, &not_pd, None, |_, _| {}), Err(EkfError::NotPositiveDefinite));
            assert_eq!(same, ekf);
            let mut nan_r = r;
            nan_r[(2, 2)] = f64::NAN;
            assert!(same.update_pose_in_place(&nu, &nan_r, None, |_, _| {}).is_err());
            assert_eq!(same, ekf);
        }
    }

    /// A failed check is reported, and a deferred check catches what the prediction produced.
    #[test]
    fn check_omni_rejects_what_the_invariant_forbids() {
        let mut ekf = Ekf::<f32, STATE_SIZE>::new(SVector::zeros(), SMatrix::identity()).unwrap();
        assert!(ekf.check_omni().is_ok());
        ekf.x[7] = f32::INFINITY;
        assert_eq!(ekf.check_omni(), Err(EkfError::NotPositiveDefinite));
        ekf.x[7] = 0.0;
        ekf.p[(4, 9)] = 0.5;
        assert_eq!(ekf.check_omni(), Err(EkfError::NotPositiveDefinite), "asymmetric");
        ekf.p[(9, 4)] = 0.5;
        assert!(ekf.check_omni().is_ok());
        let (f, j) = transition_compact(&ekf.x, 0.1, 0.01);
        let negative = SVector::<f32, STATE_SIZE>::from_element(-10.0);
        ekf.predict_omni_check_deferred(&f, &j, &negative, |_, _| {}).unwrap();
        assert_eq!(ekf.check_omni(), Err(EkfError::NotPositiveDefinite));
    }
}
