//! The paper's losses and metrics: closed-form values, invariances and the no-NaN edge cases.

use crate::rng::XorShift;
use crate::{Case, Failure, ensure, ensure_close};
use coordinet_core::geom::{Pose, quat_from_rpy, rotation_distance_matrix, so3_exp};
use coordinet_core::loss::*;
use coordinet_core::metrics::*;
use nalgebra::{UnitQuaternion, Vector3};

/// The cases of this suite.
pub static CASES: &[Case] = &[
    Case { name: "loss::terms_and_nll", run: terms_and_nll },
    Case { name: "loss::geodesic_matches_paper_matrix_form", run: geodesic_matches_paper },
    Case { name: "loss::batch_forms", run: batch_forms },
    Case { name: "metrics::statistics", run: statistics },
    Case { name: "metrics::smoothness", run: smoothness_cases },
];

fn terms_and_nll() -> Result<(), Failure> {
    let q = quat_from_rpy(0.1f32, -0.2, 0.3);
    let r = q * so3_exp(&Vector3::new(0.0, 0.05, 0.0));
    let l = PoseLossTerms::new(&Vector3::new(1.0f32, 2.0, 3.0), &q, &Vector3::new(1.5, 1.0, 3.25), &r);
    ensure_close!(l.terms[0], 0.5, 1e-6, "L_Tx");
    ensure_close!(l.terms[1], 1.0, 1e-6, "L_Ty");
    ensure_close!(l.terms[2], 0.25, 1e-6, "L_Tz");
    ensure_close!(l.terms[3], 0.05, 1e-6, "L_R");
    // Closed form with s = [0, ln 2, −1, 2]: Σ L e^{−s} + s.
    let s = [0.0f32, core::f32::consts::LN_2, -1.0, 2.0];
    let expected =
        0.5 + 1.0 / 2.0 + 0.25 * libm::expf(1.0) + 0.05 * libm::expf(-2.0) + (core::f32::consts::LN_2 - 1.0 + 2.0);
    ensure_close!(l.nll(&s), expected, 1e-5, "heteroscedastic NLL");
    // Minimised at s = ln L.
    let best = l.terms.map(libm::logf);
    let at_best = heteroscedastic_nll(&l.terms, &best);
    for i in 0..4 {
        let mut worse = best;
        worse[i] += 0.05;
        ensure!(heteroscedastic_nll(&l.terms, &worse) > at_best, "term {} not minimal at ln L", i);
    }
    // q and −q give the same rotation loss.
    let neg = UnitQuaternion::new_unchecked(-r.into_inner());
    ensure!(rotation_geodesic(&q, &neg) == rotation_geodesic(&q, &r), "q ≡ −q");
    Ok(())
}

fn geodesic_matches_paper() -> Result<(), Failure> {
    let mut rng = XorShift::new(11);
    for i in 0..1000 {
        let a = quat_from_rpy(rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1));
        let b = quat_from_rpy(rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1));
        let d = rotation_geodesic(&a, &b);
        let m = rotation_distance_matrix(a.to_rotation_matrix().matrix(), b.to_rotation_matrix().matrix());
        // acos's conditioning: error ≈ ε / sin(d).
        let tol = 1e-15 / libm::sin(d).max(1e-6) + 1e-13;
        ensure_close!(d, m, tol.max(3e-8), "case {}", i);
    }
    Ok(())
}

fn batch_forms() -> Result<(), Failure> {
    let terms = [[0.5f64, 0.2, 0.1, 0.02], [3.0, 1.0, 0.5, 0.1]];
    let s = [[0.1, 0.2, -0.3, -2.0], [1.0, 0.0, -0.5, -1.5]];
    let h = heteroscedastic_batch_loss(&terms, &s).ok_or_else(|| fail("empty"))?;
    let expect = (heteroscedastic_nll(&terms[0], &s[0]) + heteroscedastic_nll(&terms[1], &s[1])) / 2.0;
    ensure_close!(h, expect, 1e-15, "batch heteroscedastic");
    let shared = [0.3, -0.1, 0.0, -1.0];
    let k = homoscedastic_batch_loss(&terms, &shared).ok_or_else(|| fail("empty"))?;
    let h2 = heteroscedastic_batch_loss(&terms, &[shared, shared]).ok_or_else(|| fail("empty"))?;
    ensure_close!(k, h2, 1e-15, "homoscedastic = heteroscedastic with one shared s");
    ensure!(homoscedastic_batch_loss::<f64>(&[], &shared).is_none(), "empty batch must be None");
    ensure!(heteroscedastic_batch_loss(&terms, &s[..1]).is_none(), "length mismatch must be None");
    Ok(())
}

fn fail(msg: &'static str) -> Failure {
    Failure::new(file!(), line!(), format_args!("{}", msg))
}

fn statistics() -> Result<(), Failure> {
    let mut v = [4.0f32, 1.0, 3.0, 2.0, 100.0];
    let s = ErrorStats::from_values(&mut v).ok_or_else(|| fail("stats"))?;
    ensure!(s.count == 5 && s.median == 3.0 && s.max == 100.0, "stats {:?}", s);
    ensure_close!(s.mean, 22.0, 1e-6, "mean");
    ensure!(median::<f32>(&mut []).is_none() && mean::<f32>(&[]).is_none(), "empty → None");
    ensure!(mean(&[1.0f32, f32::NAN]).is_none() && median(&mut [f32::NAN]).is_none(), "NaN → None");
    let a = Pose::new(Vector3::new(0.0f32, 0.0, 0.0), quat_from_rpy(0.0, 0.0, 0.0));
    let b = Pose::new(Vector3::new(3.0f32, 4.0, 12.0), quat_from_rpy(0.0, 0.0, 0.5));
    ensure_close!(translation_error(&a.translation, &b.translation), 13.0, 1e-5, "translation error");
    ensure_close!(rotation_error_deg(&a.rotation, &b.rotation), 0.5f64.to_degrees(), 1e-4, "rotation error");
    Ok(())
}

fn smoothness_cases() -> Result<(), Failure> {
    let v = |x: f32, y: f32| Vector3::new(x, y, 0.0);
    let line = [v(0.0, 0.0), v(1.0, 0.0), v(2.5, 0.0), v(3.0, 0.0)];
    ensure!(smoothness(&line, 0.0) == Some(0.0), "straight line must score 0");
    let turn = [v(0.0, 0.0), v(1.0, 0.0), v(2.0, 0.0), v(2.0, 1.0)];
    let s = smoothness(&turn, 0.0).ok_or_else(|| fail("turn"))?;
    ensure_close!(s, core::f32::consts::SQRT_2 / 2.0, 1e-6, "right-angle turn");
    // Two identical consecutive positions: merged, no NaN, same score.
    let repeated = [turn[0], turn[1], turn[1], turn[2], turn[3], turn[3]];
    let r = smoothness(&repeated, 0.0).ok_or_else(|| fail("repeated"))?;
    ensure!(r.is_finite() && r == s, "repeated positions changed the score: {} vs {}", r, s);
    // Jitter below min_step is ignored.
    let jitter = [turn[0], turn[1], v(1.0005, 0.0), turn[2], turn[3]];
    ensure!(smoothness(&jitter, 0.01) == Some(s), "sub-threshold jitter changed the score");
    ensure!(smoothness(&[turn[0]; 4], 0.0).is_none(), "stationary → None");
    ensure!(smoothness(&turn[..2], 0.0).is_none(), "two points → None");
    let reversal = [v(0.0, 0.0), v(1.0, 0.0), v(0.0, 0.0)];
    ensure!(smoothness(&reversal, 0.0) == Some(2.0), "reversal scores 2");
    Ok(())
}
