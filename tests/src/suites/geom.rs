//! Geometry identities over deterministic pseudo-random inputs, in f32 and f64, plus the edge cases
//! (near identity, near π, gimbal lock, `q ≡ −q`) that firmware most often gets wrong.

use crate::rng::XorShift;
use crate::{Case, Failure, ensure, ensure_close};
use coordinet_core::geom::*;
use core::f64::consts::PI;
use nalgebra::{Vector3, Vector6};

/// The cases of this suite.
pub static CASES: &[Case] = &[
    Case { name: "geom::so3_round_trips_f64", run: so3_round_trips::<f64> },
    Case { name: "geom::so3_round_trips_f32", run: so3_round_trips::<f32> },
    Case { name: "geom::se3_round_trips_f64", run: se3_round_trips::<f64> },
    Case { name: "geom::se3_round_trips_f32", run: se3_round_trips::<f32> },
    Case { name: "geom::compose_inverse_f64", run: compose_inverse::<f64> },
    Case { name: "geom::compose_inverse_f32", run: compose_inverse::<f32> },
    Case { name: "geom::geodesic_metric_f32", run: geodesic_metric::<f32> },
    Case { name: "geom::rpy_and_gimbal_f32", run: rpy_and_gimbal::<f32> },
    Case { name: "geom::near_pi_f32", run: near_pi::<f32> },
    Case { name: "geom::near_pi_f64", run: near_pi::<f64> },
    Case { name: "geom::slerp_total_f32", run: slerp_total::<f32> },
    Case { name: "geom::wrap_angle", run: wrap },
];

const ROUNDS: usize = 500;

fn c<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert(v)
}

fn f<T: RealField + Copy>(v: T) -> f64 {
    nalgebra::try_convert(v).unwrap_or(f64::NAN)
}

/// Working precision: 1e-12 for f64, 1e-5 for f32.
fn tol<T: RealField + Copy>() -> f64 {
    if core::mem::size_of::<T>() == 4 { 2e-6 } else { 1e-12 }
}

fn random_quat<T: RealField + Copy>(rng: &mut XorShift) -> UnitQuaternion<T> {
    loop {
        let v = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
        if let Some(q) = quat_from_xyzw(v.map(c::<T>)) {
            return q;
        }
    }
}

fn random_vec<T: RealField + Copy>(rng: &mut XorShift, scale: f64) -> Vector3<T> {
    Vector3::new(c(rng.uniform(-scale, scale)), c(rng.uniform(-scale, scale)), c(rng.uniform(-scale, scale)))
}

fn random_rotvec<T: RealField + Copy>(rng: &mut XorShift, max_angle: f64) -> Vector3<T> {
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
    let angle =
        if rng.unit_f64() < 0.2 { libm::pow(10.0, rng.uniform(-9.0, -2.0)) } else { rng.uniform(0.0, max_angle) };
    (axis * angle).map(c::<T>)
}

fn so3_round_trips<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(1);
    for i in 0..ROUNDS {
        let q = random_quat::<T>(&mut rng);
        let d = f(rotation_distance(&so3_exp(&so3_log(&q)), &q));
        ensure!(d <= tol::<T>(), "round {}: exp(log(q)) off by {:e}", i, d);
        let phi = random_rotvec::<T>(&mut rng, PI - 1e-3);
        let back = so3_log(&so3_exp(&phi));
        let d = f((back - phi).norm());
        ensure!(d <= tol::<T>() * (1.0 + f(phi.norm())), "round {}: log(exp(phi)) off by {:e}", i, d);
    }
    Ok(())
}

fn se3_round_trips<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(2);
    for i in 0..ROUNDS {
        let p = Pose::new(random_vec::<T>(&mut rng, 50.0), random_quat(&mut rng));
        let back = Pose::exp(&p.log());
        let d = f((back.translation - p.translation).norm()) / 50.0;
        ensure!(d <= tol::<T>() * 10.0, "round {}: exp(log(T)) translation off by {:e} (relative)", i, d);
        ensure!(f(rotation_distance(&back.rotation, &p.rotation)) <= tol::<T>(), "round {}: rotation", i);
        let phi = random_rotvec::<T>(&mut rng, PI - 1e-3);
        let rho = random_vec::<T>(&mut rng, 10.0);
        let xi = Vector6::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2]);
        let d = f((Pose::exp(&xi).log() - xi).norm()) / (1.0 + f(xi.norm()));
        // The V⁻¹ of the log amplifies rounding by ~1/(π − θ) next to π.
        ensure!(d <= tol::<T>() * 2e3, "round {}: log(exp(xi)) off by {:e} (relative)", i, d);
    }
    Ok(())
}

fn compose_inverse<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(3);
    for i in 0..ROUNDS {
        let a = Pose::new(random_vec::<T>(&mut rng, 100.0), random_quat(&mut rng));
        let b = Pose::new(random_vec::<T>(&mut rng, 100.0), random_quat(&mut rng));
        let p = random_vec::<T>(&mut rng, 10.0);
        let id = a * a.inverse();
        ensure!(f(id.translation.norm()) <= tol::<T>() * 300.0, "round {}: a·a⁻¹ translation", i);
        ensure!(f(rotation_distance(&id.rotation, &UnitQuaternion::identity())) <= tol::<T>(), "round {}", i);
        let d = f(((a * b) * p - a * (b * p)).norm());
        ensure!(d <= tol::<T>() * 300.0, "round {}: (ab)p vs a(bp) off by {:e}", i, d);
        let r = a.relative_to(&b);
        let d = f(((a * r).translation - b.translation).norm());
        ensure!(d <= tol::<T>() * 300.0, "round {}: a·(a⁻¹b) ≠ b by {:e}", i, d);
        let m = Pose::from_matrix4(&a.to_matrix4(), c(1e-4));
        ensure!(m.is_some_and(|m| f(rotation_distance(&m.rotation, &a.rotation)) <= tol::<T>()), "round {}: 4×4", i);
    }
    Ok(())
}

fn geodesic_metric<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(4);
    for i in 0..ROUNDS {
        let (a, b, cq) = (random_quat::<T>(&mut rng), random_quat::<T>(&mut rng), random_quat::<T>(&mut rng));
        let ab = f(rotation_distance(&a, &b));
        ensure!((0.0..=PI + 1e-6).contains(&ab), "round {}: distance {} out of range", i, ab);
        ensure_close!(ab, f(rotation_distance(&b, &a)), tol::<T>(), "round {}: symmetry", i);
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        ensure!(f(rotation_distance(&a, &neg)) == ab, "round {}: q and -q differ", i);
        let tri = f(rotation_distance(&a, &cq)) - ab - f(rotation_distance(&b, &cq));
        ensure!(tri <= tol::<T>(), "round {}: triangle inequality violated by {:e}", i, tri);
        let phi = random_rotvec::<T>(&mut rng, PI);
        ensure_close!(f(rotation_distance(&a, &(a * so3_exp(&phi)))), f(phi.norm()), tol::<T>() * 2.0, "round {}", i);
    }
    Ok(())
}

fn rpy_and_gimbal<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(5);
    for i in 0..ROUNDS {
        let (roll, pitch, yaw) = (rng.uniform(-PI, PI), rng.uniform(-1.5, 1.5), rng.uniform(-PI, PI));
        let q = quat_from_rpy(c::<T>(roll), c(pitch), c(yaw));
        let [r, p, y] = quat_to_rpy(&q);
        let d = angle(f(r) - roll).max((f(p) - pitch).abs()).max(angle(f(y) - yaw));
        ensure!(d <= tol::<T>() * 50.0, "round {}: rpy round trip off by {:e}", i, d);
    }
    for pitch in [PI / 2.0, -PI / 2.0, PI / 2.0 - 1e-7, -PI / 2.0 + 1e-5] {
        for yaw in [-2.5, 0.0, 1.0] {
            let q = quat_from_rpy(c::<T>(0.4), c(pitch), c(yaw));
            let [r, p, y] = quat_to_rpy(&q);
            ensure!(r.is_finite() && p.is_finite() && y.is_finite(), "NaN at pitch {}", pitch);
            let d = f(rotation_distance(&quat_from_rpy(r, p, y), &q));
            ensure!(d <= tol::<T>(), "gimbal pitch {} yaw {}: reconstruction off by {:e}", pitch, yaw, d);
        }
    }
    Ok(())
}

fn angle(a: f64) -> f64 {
    wrap_angle(a).abs()
}

fn near_pi<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(6);
    for i in 0..ROUNDS {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let delta = if i % 10 == 0 { 0.0 } else { libm::pow(10.0, rng.uniform(-9.0, -2.0)) };
        let angle = PI - delta;
        let q = so3_exp(&(axis * angle).map(c::<T>));
        let d = (f(rotation_distance(&UnitQuaternion::identity(), &q)) - angle).abs();
        ensure!(d <= tol::<T>(), "round {}: angle π−{:e} measured off by {:e}", i, delta, d);
        let d = f(rotation_distance(&so3_exp(&so3_log(&q)), &q));
        ensure!(d <= tol::<T>(), "round {}: exp(log) near π off by {:e}", i, d);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        ensure!(f(rotation_distance(&so3_exp(&so3_log(&neg)), &q)) <= tol::<T>(), "round {}: −q near π", i);
    }
    Ok(())
}

fn slerp_total<T: RealField + Copy>() -> Result<(), Failure> {
    let mut rng = XorShift::new(7);
    for i in 0..ROUNDS {
        let a = random_quat::<T>(&mut rng);
        // Include the rotation π away and the antipodal quaternion (same rotation).
        let b = match i % 3 {
            0 => a * so3_exp(&Vector3::new(c(PI), c(0.0), c(0.0))),
            1 => UnitQuaternion::new_unchecked(-a.into_inner()),
            _ => random_quat(&mut rng),
        };
        let t = rng.unit_f64();
        let s = slerp(&a, &b, c(t));
        ensure!(s.coords.iter().all(|v| v.is_finite()), "round {}: slerp not finite", i);
        let total = f(rotation_distance(&a, &b));
        ensure_close!(f(rotation_distance(&a, &s)), t * total, tol::<T>() * 4.0, "round {}: slerp speed", i);
    }
    Ok(())
}

fn wrap() -> Result<(), Failure> {
    let mut rng = XorShift::new(8);
    ensure!(wrap_angle(PI) == PI && wrap_angle(-PI) == PI, "wrap of ±π");
    ensure!(wrap_angle(core::f32::consts::PI) == core::f32::consts::PI, "f32 wrap of π");
    for _ in 0..ROUNDS {
        let a = rng.uniform(-1e3, 1e3);
        let w = wrap_angle(a);
        ensure!(w > -PI && w <= PI, "wrap({}) = {}", a, w);
        let k = (a - w) / (2.0 * PI);
        ensure!((k - libm::round(k)).abs() < 1e-9, "wrap({}) = {} is not a multiple of 2π away", a, w);
        let wf = wrap_angle(a as f32);
        ensure!(wf > -core::f32::consts::PI && wf <= core::f32::consts::PI, "f32 wrap({}) = {}", a, wf);
    }
    Ok(())
}
