//! Prints the worst disagreement with SciPy in f32 and f64 (`cargo test -p coordinet-tests --test
//! scipy_report -- --nocapture`); the pass/fail checks themselves are in the conformance suite.

#[test]
fn worst_disagreement_with_scipy() {
    let w64 = coordinet_tests::suites::scipy::check::<f64>().unwrap_or_else(|f| panic!("{f}"));
    let w32 = coordinet_tests::suites::scipy::check::<f32>().unwrap_or_else(|f| panic!("{f}"));
    println!("f64: {w64:#?}\nf32: {w32:#?}");
    assert!(w32.rows >= 1000 && w32.rel_angle_rad <= 1e-5);
}
