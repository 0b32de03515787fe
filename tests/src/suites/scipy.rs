//! Agreement with the independent SciPy fixture `coordinet-core/tests/fixtures/scipy_rotations.csv`
//! (1200 cases: random, near identity, near π, near gimbal lock; see the generator script beside it).
//!
//! The fixture is embedded with `include_str!` and parsed with `core`'s float parser, so exactly the
//! same comparison runs on the host and on the Cortex-M targets. Every quantity is checked in f64
//! (tight tolerances) and in f32 (the bound: ≤ 1e-5 rad for angles).

use crate::{Case, Failure, ensure};
use coordinet_core::geom::*;
use nalgebra::{Matrix3, Vector3, Vector6};

/// The embedded fixture.
pub const FIXTURE: &str = include_str!("../../../coordinet-core/tests/fixtures/scipy_rotations.csv");

/// Number of columns in the fixture.
const COLUMNS: usize = 44;

/// The cases of this suite.
pub static CASES: &[Case] = &[
    Case { name: "scipy::fixture_f64", run: || check::<f64>().map(|_| ()) },
    Case { name: "scipy::fixture_f32", run: || check::<f32>().map(|_| ()) },
];

/// Worst disagreement found against SciPy, per quantity (radians or metres).
#[derive(Debug, Default, Clone, Copy)]
pub struct Worst {
    /// Rows compared.
    pub rows: usize,
    /// Quaternion → matrix, max abs element difference.
    pub matrix: f64,
    /// Matrix → quaternion, geodesic radians.
    pub from_matrix_rad: f64,
    /// SO(3) log vs `as_rotvec`, norm of the difference (radians).
    pub rotvec_rad: f64,
    /// SO(3) exp of SciPy's rotation vector vs the quaternion, geodesic radians.
    pub exp_rad: f64,
    /// Roll/pitch/yaw vs `as_euler("ZYX")` where well conditioned, radians.
    pub rpy_rad: f64,
    /// Roll/pitch/yaw reconstruction of the rotation, geodesic radians (all rows, gimbal included).
    pub rpy_reconstruct_rad: f64,
    /// Relative angle vs `(a⁻¹b).magnitude()`, radians.
    pub rel_angle_rad: f64,
    /// Composition vs `a * b`, geodesic radians.
    pub compose_rad: f64,
    /// Rotated point vs `a.apply(p)`, metres.
    pub point_m: f64,
    /// SE(3) log vs `RigidTransform.as_exp_coords`, norm of the difference.
    pub se3_log: f64,
    /// SE(3) exp of SciPy's coordinates vs the transform, translation metres.
    pub se3_exp_m: f64,
}

/// Parses one fixture row into its columns.
fn parse_row(line: &str) -> Result<[f64; COLUMNS], Failure> {
    let mut out = [0.0; COLUMNS];
    let mut n = 0;
    for (i, field) in line.split(',').enumerate() {
        ensure!(i < COLUMNS, "too many columns in row {}", line);
        out[i] = match field.trim().parse::<f64>() {
            Ok(v) => v,
            Err(_) => return Err(Failure::new(file!(), line!(), format_args!("bad number {:?}", field))),
        };
        n = i + 1;
    }
    ensure!(n == COLUMNS, "row has {} columns, expected {}", n, COLUMNS);
    Ok(out)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// Compares every row in scalar type `T`; returns the worst differences.
pub fn check<T: RealField + Copy>() -> Result<Worst, Failure> {
    let f32_mode = core::mem::size_of::<T>() == 4;
    // Tolerances: (angles in rad, matrix entries, points in m at |p| ≤ 173 m, SE(3) log/exp).
    let (ang, mat, pt) = if f32_mode { (1e-5, 1e-6, 1e-4) } else { (1e-12, 1e-14, 1e-12) };
    let mut lines = FIXTURE.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header = lines.next().unwrap_or("");
    ensure!(header.starts_with("kind,ax,ay,az,aw,a00") && header.ends_with("e3,e4,e5"), "unexpected header {}", header);
    let mut w = Worst::default();
    let c = |v: f64| -> T { nalgebra::convert(v) };
    let back = |v: T| -> f64 { nalgebra::try_convert(v).unwrap_or(f64::NAN) };
    for (row_index, line) in lines.enumerate() {
        let r = parse_row(line)?;
        let kind = r[0] as u32;
        let qa = quat_from_xyzw([c(r[1]), c(r[2]), c(r[3]), c(r[4])]);
        let qb = quat_from_xyzw([c(r[20]), c(r[21]), c(r[22]), c(r[23])]);
        let (Some(qa), Some(qb)) = (qa, qb) else {
            return Err(Failure::new(file!(), line!(), format_args!("row {}: bad quaternion", row_index)));
        };
        let m_ref = Matrix3::from_fn(|i, j| c(r[5 + 3 * i + j]));
        let rotvec_ref = Vector3::new(c(r[14]), c(r[15]), c(r[16]));
        let (yaw, pitch, roll) = (r[17], r[18], r[19]);
        let rel_ref = r[24];
        let qab_ref = quat_from_xyzw([c(r[25]), c(r[26]), c(r[27]), c(r[28])]).unwrap_or_else(UnitQuaternion::identity);
        let p = Vector3::new(c(r[29]), c(r[30]), c(r[31]));
        let rp_ref = Vector3::new(c(r[32]), c(r[33]), c(r[34]));
        let t = Vector3::new(c(r[35]), c(r[36]), c(r[37]));
        let e = [r[38], r[39], r[40], r[41], r[42], r[43]];

        let m = *qa.to_rotation_matrix().matrix();
        let d = back((m - m_ref).abs().max());
        w.matrix = w.matrix.max(d);
        ensure!(d <= mat, "row {}: matrix differs by {:e}", row_index, d);

        let from_m = quat_from_matrix(&m_ref, c(1e-5));
        let d = from_m.map(|q| back(rotation_distance(&q, &qa))).unwrap_or(f64::INFINITY);
        w.from_matrix_rad = w.from_matrix_rad.max(d);
        ensure!(d <= ang, "row {}: quaternion from matrix differs by {:e} rad", row_index, d);

        let log = so3_log(&qa);
        // At exactly θ = π both ±axis·π are valid rotation vectors.
        let d = back((log - rotvec_ref).norm()).min(back((log + rotvec_ref).norm()));
        let d =
            if back(rotvec_ref.norm()) > core::f64::consts::PI - 1e-6 { d } else { back((log - rotvec_ref).norm()) };
        w.rotvec_rad = w.rotvec_rad.max(d);
        ensure!(d <= ang * 2.0, "row {}: rotation vector differs by {:e}", row_index, d);

        let d = back(rotation_distance(&so3_exp(&rotvec_ref), &qa));
        w.exp_rad = w.exp_rad.max(d);
        ensure!(d <= ang, "row {}: exp(rotvec) differs by {:e} rad", row_index, d);

        let [our_roll, our_pitch, our_yaw] = quat_to_rpy(&qa);
        let (our_roll, our_pitch, our_yaw) = (back(our_roll), back(our_pitch), back(our_yaw));
        // Yaw and roll alone are ill-conditioned near gimbal lock (error ≈ ε / cos pitch): compare
        // them only where cos pitch leaves the tolerance meaningful; pitch and the reconstruction always.
        let cos_pitch = libm::cos(pitch);
        let eps = if f32_mode { 6e-8 } else { 1.2e-16 };
        let d_pitch = angle_diff(our_pitch, pitch);
        let d_angles = if eps / cos_pitch < ang / 10.0 {
            angle_diff(our_roll, roll).max(angle_diff(our_yaw, yaw)).max(d_pitch)
        } else {
            d_pitch
        };
        w.rpy_rad = w.rpy_rad.max(d_angles);
        ensure!(d_angles <= ang * 2.0, "row {} (kind {}): rpy differs by {:e}", row_index, kind, d_angles);
        let ours = quat_from_rpy(c(our_roll), c(our_pitch), c(our_yaw));
        let theirs = quat_from_rpy(c(roll), c(pitch), c(yaw));
        let d = back(rotation_distance(&ours, &qa)).max(back(rotation_distance(&theirs, &qa)));
        w.rpy_reconstruct_rad = w.rpy_reconstruct_rad.max(d);
        ensure!(d <= ang, "row {}: rpy reconstruction differs by {:e} rad", row_index, d);

        let d = (back(rotation_distance(&qa, &qb)) - rel_ref).abs();
        w.rel_angle_rad = w.rel_angle_rad.max(d);
        ensure!(d <= ang, "row {}: relative angle differs by {:e} rad", row_index, d);

        let d = back(rotation_distance(&(qa * qb), &qab_ref));
        w.compose_rad = w.compose_rad.max(d);
        ensure!(d <= ang, "row {}: composition differs by {:e} rad", row_index, d);

        let d = back((qa * p - rp_ref).norm());
        w.point_m = w.point_m.max(d);
        ensure!(d <= pt * 10.0, "row {}: rotated point differs by {:e} m", row_index, d);

        // SE(3): SciPy's order is [rotation vector; translation part], ours [ρ; φ].
        let pose = Pose::new(t, qa);
        let xi_ref = Vector6::new(c(e[3]), c(e[4]), c(e[5]), c(e[0]), c(e[1]), c(e[2]));
        let exact_pi = back(rotvec_ref.norm()) > core::f64::consts::PI - 1e-6;
        if !exact_pi {
            let d = back((pose.log() - xi_ref).norm()) / (1.0 + back(xi_ref.norm()));
            w.se3_log = w.se3_log.max(d);
            ensure!(d <= ang * 10.0, "row {}: SE(3) log differs by {:e} (relative)", row_index, d);
        }
        let exp = Pose::exp(&xi_ref);
        let d = back((exp.translation - t).norm());
        w.se3_exp_m = w.se3_exp_m.max(d);
        ensure!(d <= pt * 10.0, "row {}: SE(3) exp translation differs by {:e} m", row_index, d);
        let d = back(rotation_distance(&exp.rotation, &qa));
        ensure!(d <= ang, "row {}: SE(3) exp rotation differs by {:e} rad", row_index, d);
        w.rows += 1;
    }
    ensure!(w.rows >= 1000, "only {} fixture rows", w.rows);
    Ok(w)
}
