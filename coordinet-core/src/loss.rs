//! The paper's training losses (section 3.2), defined once for the training side and the vehicle.
//!
//! CoordiNet predicts a translation `T = [Tx, Ty, Tz]`, a unit quaternion and four log-variances
//! `s = log σ²` for `[Tx, Ty, Tz, R]`. The per-term losses are
//! - `L_Tx, L_Ty, L_Tz`: L1 error of each translation component ([`translation_l1`]);
//! - `L_R`: geodesic rotation distance in radians ([`rotation_geodesic`]; the paper writes it as
//!   `acos((tr(M_pred·M_gt⁻¹) − 1)/2)`, see [`crate::geom::rotation_distance_matrix`]);
//!
//! and they are combined by the negative log-likelihood
//! `L_σ = Σ_{i ∈ {Tx,Ty,Tz,R}} L_i·exp(−s_i) + s_i` ([`heteroscedastic_nll`]), where `s` is predicted
//! per image (heteroscedastic). With `s` a free learned parameter shared by all images it is the
//! homoscedastic "learnable weights" loss of Kendall and Cipolla ([`homoscedastic_batch_loss`]).
//!
//! These are plain arithmetic: non-finite inputs propagate to a non-finite result, which the caller
//! can test with `is_finite`.

use crate::geom::{RealField, UnitQuaternion, Vector3, rotation_distance};

/// The four per-term losses `[L_Tx, L_Ty, L_Tz, L_R]` of one prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseLossTerms<T> {
    /// `[L_Tx, L_Ty, L_Tz, L_R]`: metres, metres, metres, radians.
    pub terms: [T; 4],
}

impl<T: RealField + Copy> PoseLossTerms<T> {
    /// Per-term losses of a predicted pose against ground truth.
    pub fn new(t_pred: &Vector3<T>, q_pred: &UnitQuaternion<T>, t_gt: &Vector3<T>, q_gt: &UnitQuaternion<T>) -> Self {
        let [lx, ly, lz] = translation_l1(t_pred, t_gt);
        PoseLossTerms { terms: [lx, ly, lz, rotation_geodesic(q_pred, q_gt)] }
    }

    /// `Σ L_i·exp(−s_i) + s_i` for log-variances `s = [s_Tx, s_Ty, s_Tz, s_R]`.
    pub fn nll(&self, log_var: &[T; 4]) -> T {
        heteroscedastic_nll(&self.terms, log_var)
    }
}

/// Per-axis L1 translation losses `[|ΔTx|, |ΔTy|, |ΔTz|]`.
pub fn translation_l1<T: RealField + Copy>(t_pred: &Vector3<T>, t_gt: &Vector3<T>) -> [T; 3] {
    let d = t_pred - t_gt;
    [d[0].abs(), d[1].abs(), d[2].abs()]
}

/// Geodesic rotation loss `L_R` in radians, in [0, π]; identical for `q` and `−q`.
pub fn rotation_geodesic<T: RealField + Copy>(q_pred: &UnitQuaternion<T>, q_gt: &UnitQuaternion<T>) -> T {
    rotation_distance(q_pred, q_gt)
}

/// The heteroscedastic negative log-likelihood `Σ_i L_i·exp(−s_i) + s_i` (paper equation 2).
///
/// Each term is minimised at `s_i = log L_i`, where it equals `1 + log L_i`.
pub fn heteroscedastic_nll<T: RealField + Copy>(terms: &[T; 4], log_var: &[T; 4]) -> T {
    terms.iter().zip(log_var).fold(T::zero(), |acc, (&l, &s)| acc + l * (-s).exp() + s)
}

/// Mean over a batch of the heteroscedastic NLL, each sample with its own predicted `s`.
///
/// Returns `None` for an empty batch or slices of different lengths.
pub fn heteroscedastic_batch_loss<T: RealField + Copy>(terms: &[[T; 4]], log_var: &[[T; 4]]) -> Option<T> {
    if terms.is_empty() || terms.len() != log_var.len() {
        return None;
    }
    let sum = terms.iter().zip(log_var).fold(T::zero(), |acc, (l, s)| acc + heteroscedastic_nll(l, s));
    Some(sum / nalgebra::convert(terms.len() as f64))
}

/// Mean over a batch of the homoscedastic (learned-weight) loss: one free log-variance per term,
/// shared by every sample, `mean_b Σ_i L_{b,i}·exp(−ŝ_i) + ŝ_i`.
///
/// Returns `None` for an empty batch.
pub fn homoscedastic_batch_loss<T: RealField + Copy>(terms: &[[T; 4]], learned_log_var: &[T; 4]) -> Option<T> {
    if terms.is_empty() {
        return None;
    }
    let sum = terms.iter().fold(T::zero(), |acc, l| acc + heteroscedastic_nll(l, learned_log_var));
    Some(sum / nalgebra::convert(terms.len() as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::quat_from_rpy;

    #[test]
    fn nll_is_minimised_at_log_of_the_loss() {
        let terms = [0.5f64, 2.0, 1.5, 0.02];
        let best = terms.map(f64::ln);
        let at_best = heteroscedastic_nll(&terms, &best);
        let expected: f64 = terms.iter().map(|l| 1.0 + l.ln()).sum();
        assert!((at_best - expected).abs() < 1e-12);
        for i in 0..4 {
            for d in [-0.1, 0.1] {
                let mut s = best;
                s[i] += d;
                assert!(heteroscedastic_nll(&terms, &s) > at_best);
            }
        }
    }

    #[test]
    fn terms_from_poses() {
        let q = quat_from_rpy(0.1f64, 0.2, 0.3);
        let r = q * quat_from_rpy(0.0, 0.0, 0.25);
        let l = PoseLossTerms::new(&Vector3::new(1.0, 2.0, 3.0), &q, &Vector3::new(0.5, 2.5, 3.0), &r);
        assert_eq!(l.terms[..3], [0.5, 0.5, 0.0]);
        assert!((l.terms[3] - 0.25).abs() < 1e-12);
        // With s = 0 the NLL is the plain sum of the terms.
        assert!((l.nll(&[0.0; 4]) - (1.0 + 0.25)).abs() < 1e-12);
    }

    #[test]
    fn homoscedastic_equals_heteroscedastic_with_shared_s() {
        let terms = [[0.1f64, 0.2, 0.3, 0.4], [1.0, 2.0, 3.0, 0.5]];
        let s = [0.3, -0.2, 0.1, -1.0];
        let h = heteroscedastic_batch_loss(&terms, &[s, s]).unwrap();
        let k = homoscedastic_batch_loss(&terms, &s).unwrap();
        assert!((h - k).abs() < 1e-15);
        assert_eq!(homoscedastic_batch_loss::<f64>(&[], &s), None);
        assert_eq!(heteroscedastic_batch_loss(&terms, &[s]), None);
    }
}
