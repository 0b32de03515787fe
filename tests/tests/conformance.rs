//! Runs the whole no_std conformance suite on the host and reports every failure.

#[test]
fn conformance_suite_passes_on_host() {
    let mut failures = Vec::new();
    let (passed, failed) = coordinet_tests::run_all(|case, outcome| {
        if let Err(f) = outcome {
            failures.push(format!("{}: {}", case.name, f));
        }
    });
    assert!(passed > 0, "no case ran");
    assert_eq!(failed, 0, "{} of {} cases failed:\n{}", failed, passed + failed, failures.join("\n"));
}
