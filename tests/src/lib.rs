//! # coordinet-tests: one conformance suite for the host and the target
//!
//! Every case here is a plain `fn() -> Result<(), Failure>` that needs no `std`, no heap and no test
//! framework, so the *same* cases run on the host and on three Cortex-M cores:
//! - on the host, through `cargo test` (`tests/conformance.rs`: each case is its own test under its
//!   suite name, e.g. `cargo test -p coordinet-tests geom::`);
//! - on the Cortex-M7 (`mps2-an500`), the Cortex-M4F (`mps2-an386`) and the Cortex-M55
//!   (`mps3-an547`, `thumbv8m.main-none-eabihf`) under `qemu-system-arm`, through the `conformance`
//!   binary of the `coordinet-fw` workspace, which prints each result over semihosting and exits
//!   non-zero when any case fails.
//!
//! [`golden`] holds the golden blobs (a tiny CoordiNet in f32 and int8) and their check, run by
//! the `model` suite.
//!
//! Randomised cases use the small deterministic [`rng::XorShift`] generator with fixed seeds, so a
//! failure on the target is reproduced bit for bit on the host. Host-only property tests (proptest) live
//! beside the code they test.
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]
// A `Failure` carries its message inline (no heap on the target); it is only built on the failing path.
#![allow(clippy::result_large_err)]
// `ensure!(x <= tol)` must fail for NaN, which the suggested `partial_cmp` rewrite would not.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod check;
pub mod golden;
pub mod rng;
pub mod suites;

pub use check::{Case, Failure};

/// Every case of the suite, grouped by the module they test.
pub fn all_cases() -> impl Iterator<Item = &'static Case> {
    suites::SUITES.iter().flat_map(|suite| suite.iter())
}

/// Runs every case, calling `report` with each outcome; returns `(passed, failed)`.
pub fn run_all(mut report: impl FnMut(&Case, &Result<(), Failure>)) -> (usize, usize) {
    let (mut passed, mut failed) = (0, 0);
    for case in all_cases() {
        let outcome = (case.run)();
        if outcome.is_ok() {
            passed += 1;
        } else {
            failed += 1;
        }
        report(case, &outcome);
    }
    (passed, failed)
}
