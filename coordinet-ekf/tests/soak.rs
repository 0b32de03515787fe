//! The conformance suite's EKF soak ([`coordinet_tests::suites::ekf::soak`], which every target
//! runs as `ekf::soak_20k_steps_spd`) at 10⁶ steps, on the host and only on request:
//!
//! ```text
//! cargo test -p coordinet-ekf --test soak -- --ignored --nocapture
//! ```

use coordinet_ekf::{FilterConfig, Gate, RotationCovariance};
use coordinet_tests::suites::ekf::{SoakCounts, soak};

/// Prints the counts; panics on a failure or with fewer than `steps / per_accepted` updates fused
/// (the conformance case's criterion).
fn report(name: &str, run: Result<SoakCounts, coordinet_tests::Failure>, per_accepted: usize) {
    let n = run.unwrap_or_else(|f| panic!("{name}: {f}"));
    println!("{name}: {n:?}");
    assert!(
        n.accepted > n.steps / per_accepted,
        "{name}: too few accepted updates ({}) to stress anything",
        n.accepted
    );
}

#[test]
#[ignore = "10⁶ steps: the conformance suite runs the same soak at 2·10⁴ on every `cargo test`"]
fn soak_one_million_steps_stays_finite_and_spd() {
    let steps = 200_000;
    let ungated = FilterConfig::<f32> {
        gate: Gate::Disabled,
        rotation_covariance: RotationCovariance::PaperDiagonal,
        ..FilterConfig::default()
    };
    report("f32 default", soak(FilterConfig::<f32>::default(), steps, 1000), 20);
    report("f32 ungated paper-diagonal", soak(ungated, steps, 1001), 20);
    report("f32 planar", soak(FilterConfig::<f32> { planar: true, ..FilterConfig::default() }, steps, 1002), 20);
    report("f32 road vehicle", soak(FilterConfig::<f32>::road_vehicle(), steps, 1003), 40);
    report("f64 default", soak(FilterConfig::<f64>::default(), steps, 2000), 20);
}
