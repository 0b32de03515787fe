//! Property tests of the geometry layer (host only; the deterministic subset also runs on target
//! through the `coordinet-tests` conformance suite).

use coordinet_core::geom::*;
use core::f64::consts::PI;
use nalgebra::{Vector3, Vector6};
use proptest::prelude::*;

fn vec3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Uniform-ish random rotations from a normalised 4-vector (rejecting tiny norms).
fn quat() -> impl Strategy<Value = UnitQuaternion<f64>> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)
        .prop_filter("norm", |(x, y, z, w)| x * x + y * y + z * z + w * w > 1e-3)
        .prop_map(|(x, y, z, w)| quat_from_xyzw([x, y, z, w]).unwrap())
}

/// Rotation vectors with angle in [0, π − margin], including tiny angles.
fn rotvec(margin: f64) -> impl Strategy<Value = Vector3<f64>> {
    (vec3(1.0).prop_filter("axis", |v| v.norm() > 1e-3), prop_oneof![0.0..(PI - margin), 1e-9..1e-3])
        .prop_map(|(axis, angle)| axis.normalize() * angle)
}

fn pose() -> impl Strategy<Value = Pose<f64>> {
    (vec3(100.0), quat()).prop_map(|(t, q)| Pose::new(t, q))
}

fn same_rotation(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, tol: f64) -> bool {
    rotation_distance(a, b) <= tol
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn so3_exp_log_round_trips(q in quat(), phi in rotvec(1e-6)) {
        prop_assert!(same_rotation(&so3_exp(&so3_log(&q)), &q, 1e-12));
        prop_assert!((so3_log(&so3_exp(&phi)) - phi).norm() <= 1e-12 * (1.0 + phi.norm()));
    }

    #[test]
    fn se3_exp_log_round_trips(p in pose(), rho in vec3(50.0), phi in rotvec(1e-6)) {
        let back = Pose::exp(&p.log());
        prop_assert!((back.translation - p.translation).norm() <= 1e-9);
        prop_assert!(same_rotation(&back.rotation, &p.rotation, 1e-12));
        let xi = Vector6::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2]);
        // log∘exp: near θ = π the V⁻¹ coefficient is ill-conditioned, so the bound scales with |ρ|.
        prop_assert!((Pose::exp(&xi).log() - xi).norm() <= 1e-9 * (1.0 + xi.norm()), "{xi:?}");
    }

    #[test]
    fn retract_and_local_are_inverse(a in pose(), b in pose()) {
        let d = a.local(&b);
        let b2 = a.retract(&d);
        prop_assert!((b2.translation - b.translation).norm() <= 1e-8);
        prop_assert!(same_rotation(&b2.rotation, &b.rotation, 1e-10));
    }

    #[test]
    fn compose_inverse_identities(a in pose(), b in pose(), c in pose(), p in vec3(10.0)) {
        let id = a.compose(&a.inverse());
        prop_assert!(id.translation.norm() <= 1e-10);
        prop_assert!(rotation_distance(&id.rotation, &UnitQuaternion::identity()) <= 1e-12);
        let l = (a * b) * c;
        let r = a * (b * c);
        prop_assert!((l.translation - r.translation).norm() <= 1e-9);
        prop_assert!(same_rotation(&l.rotation, &r.rotation, 1e-12));
        let inv = (a * b).inverse();
        let inv2 = b.inverse() * a.inverse();
        prop_assert!((inv.translation - inv2.translation).norm() <= 1e-9);
        prop_assert!(((a * b) * p - a * (b * p)).norm() <= 1e-9);
        prop_assert!((a.relative_to(&b).translation - (a.inverse() * b).translation).norm() <= 1e-9);
        let m = Pose::from_matrix4(&a.to_matrix4(), 1e-9).unwrap();
        prop_assert!((m.translation - a.translation).norm() <= 1e-12);
        prop_assert!(same_rotation(&m.rotation, &a.rotation, 1e-12));
        let m = Pose::from_matrix3x4(&a.to_matrix3x4(), 1e-9).unwrap();
        prop_assert!(same_rotation(&m.rotation, &a.rotation, 1e-12));
        let iso: nalgebra::Isometry3<f64> = a.into();
        prop_assert!((iso * nalgebra::Point3::from(p)).coords.relative_eq(&(a * p), 1e-12, 1e-12));
    }

    #[test]
    fn geodesic_is_a_metric(a in quat(), b in quat(), c in quat()) {
        let ab = rotation_distance(&a, &b);
        prop_assert!((0.0..=PI).contains(&ab));
        prop_assert!((ab - rotation_distance(&b, &a)).abs() <= 1e-12);
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        prop_assert_eq!(ab, rotation_distance(&a, &neg));
        prop_assert!(rotation_distance(&a, &c) <= ab + rotation_distance(&b, &c) + 1e-12);
        prop_assert!(rotation_distance(&a, &a) <= 1e-15);
    }

    #[test]
    fn geodesic_equals_rotation_vector_angle(a in quat(), phi in rotvec(0.0)) {
        let b = a * so3_exp(&phi);
        prop_assert!((rotation_distance(&a, &b) - phi.norm()).abs() <= 1e-12);
    }

    #[test]
    fn matrix_form_of_the_paper_agrees(a in quat(), b in quat()) {
        let d = rotation_distance(&a, &b);
        let m = rotation_distance_matrix(a.to_rotation_matrix().matrix(), b.to_rotation_matrix().matrix());
        // acos is ill-conditioned near 0 and π: error ≈ ε/sin(d).
        let tol = 1e-14 / d.sin().max(1e-7) + 1e-12;
        prop_assert!((d - m).abs() <= tol.max(2e-8), "{d} vs {m}");
    }

    #[test]
    fn rpy_round_trip(roll in -PI..PI, pitch in -1.5..1.5f64, yaw in -PI..PI) {
        let q = quat_from_rpy(roll, pitch, yaw);
        let [r, p, y] = quat_to_rpy(&q);
        prop_assert!(wrap_angle(r - roll).abs() <= 1e-10 && (p - pitch).abs() <= 1e-10 && wrap_angle(y - yaw).abs() <= 1e-10);
        let nalg = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        prop_assert!(same_rotation(&q, &nalg, 1e-12));
    }

    #[test]
    fn rpy_reconstructs_any_rotation(q in quat()) {
        let [r, p, y] = quat_to_rpy(&q);
        prop_assert!(r.is_finite() && p.is_finite() && y.is_finite());
        prop_assert!(same_rotation(&quat_from_rpy(r, p, y), &q, 1e-14));
    }

    #[test]
    fn slerp_is_geodesic_and_total(a in quat(), b in quat(), t in 0.0..1.0f64) {
        let s = slerp(&a, &b, t);
        let d = rotation_distance(&a, &b);
        prop_assert!((rotation_distance(&a, &s) - t * d).abs() <= 1e-9);
        prop_assert!((rotation_distance(&s, &b) - (1.0 - t) * d).abs() <= 1e-9);
        prop_assert!(same_rotation(&slerp(&a, &b, 0.0), &a, 1e-12));
        prop_assert!(same_rotation(&slerp(&a, &b, 1.0), &b, 1e-9));
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        prop_assert!(same_rotation(&slerp(&a, &neg, t), &s, 1e-9));
    }

    #[test]
    fn canonical_hemisphere_is_unique(q in quat()) {
        let c = canonical_hemisphere(&q);
        let n = canonical_hemisphere(&UnitQuaternion::new_unchecked(-q.into_inner()));
        prop_assert_eq!(c, n);
        prop_assert!(c.w >= 0.0);
    }

    #[test]
    fn wrap_angle_is_periodic(a in -1e4..1e4f64) {
        let w = wrap_angle(a);
        prop_assert!(w > -PI && w <= PI);
        prop_assert!(((a - w) / (2.0 * PI) - ((a - w) / (2.0 * PI)).round()).abs() < 1e-9);
    }
}

/// Sophus/manif-style near-π checks: the logarithm keeps full accuracy where `acos` would not.
#[test]
fn near_pi_rotations() {
    for &delta in &[0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3] {
        for axis in [Vector3::x(), Vector3::y(), Vector3::new(1.0, -2.0, 0.5).normalize()] {
            let angle = PI - delta;
            let q = so3_exp(&(axis * angle));
            let phi = so3_log(&q);
            assert!((phi.norm() - angle).abs() <= 1e-12, "{delta}: {}", phi.norm());
            assert!(same_rotation(&so3_exp(&phi), &q, 1e-12));
            assert!((rotation_distance(&UnitQuaternion::identity(), &q) - angle).abs() <= 1e-12);
            let p = Pose::new(Vector3::new(1.0, 2.0, 3.0), q);
            let back = Pose::exp(&p.log());
            assert!((back.translation - p.translation).norm() <= 1e-9, "{delta}");
            // f32 keeps the angle to ~1 ulp of π, which acos(w) cannot do.
            let qf: UnitQuaternion<f32> = nalgebra::convert(q);
            let df = rotation_distance(&UnitQuaternion::identity(), &qf) as f64;
            assert!((df - angle).abs() <= 1e-6, "{delta}: {df}");
        }
    }
}

#[test]
fn near_identity_rotations() {
    for &angle in &[0.0, 1e-15, 1e-10, 1e-7, 1e-5, 1e-4, 1.0001e-4, 1e-2, 0.0999, 0.1, 0.1001] {
        let phi = Vector3::new(0.3, -0.4, 0.5).normalize() * angle;
        let q = so3_exp(&phi);
        assert!((so3_log(&q) - phi).norm() <= 1e-15 + 1e-12 * angle);
        let xi = Vector6::new(1.0, -2.0, 3.0, phi[0], phi[1], phi[2]);
        assert!((Pose::exp(&xi).log() - xi).norm() <= 1e-12, "{angle}");
        let qf = so3_exp(&nalgebra::convert::<_, Vector3<f32>>(phi));
        let df = rotation_distance(&UnitQuaternion::identity(), &qf) as f64;
        assert!((df - angle).abs() <= 5e-7 * angle, "{angle}: {df}");
    }
}

#[test]
fn gimbal_lock_gives_no_nan() {
    for pitch in [PI / 2.0, -PI / 2.0, PI / 2.0 - 1e-9, -PI / 2.0 + 1e-12] {
        for yaw in [-2.0, 0.0, 0.7] {
            let q = quat_from_rpy(0.3, pitch, yaw);
            let [r, p, y] = quat_to_rpy(&q);
            assert!(r.is_finite() && p.is_finite() && y.is_finite());
            assert!(same_rotation(&quat_from_rpy(r, p, y), &q, 1e-14), "{pitch} {yaw}");
            let qf: UnitQuaternion<f32> = nalgebra::convert(q);
            let [r, p, y] = quat_to_rpy(&qf);
            assert!(rotation_distance(&quat_from_rpy(r, p, y), &qf) <= 1e-6);
        }
    }
}

#[test]
fn bad_inputs_are_rejected() {
    assert!(quat_from_xyzw([0.0, 0.0, 0.0, 0.0]).is_none());
    assert!(quat_from_xyzw([f64::NAN, 0.0, 0.0, 1.0]).is_none());
    assert!(quat_from_xyzw([f64::INFINITY, 0.0, 0.0, 1.0]).is_none());
    assert!(Pose::from_xyz_xyzw([f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).is_none());
    let mut m = nalgebra::Matrix3::<f64>::identity();
    m[(0, 0)] = -1.0; // a reflection, det = −1
    assert!(quat_from_matrix(&m, 1e-6).is_none());
    m[(0, 0)] = 2.0;
    assert!(quat_from_matrix(&m, 1e-6).is_none());
    let mut h = Pose::<f64>::identity().to_matrix4();
    h[(3, 0)] = 0.5;
    assert!(Pose::from_matrix4(&h, 1e-6).is_none());
}
