//! Runs the no_std conformance suite on the host, each case as its own test named as on the
//! targets (`geom::quat_roundtrip`, …), so that `cargo test -p coordinet-tests geom::` selects a
//! suite and a failure names its case. libtest-mimic gives the standard harness's command line
//! (filters, `--exact`, `--list`, `--test-threads`).

use libtest_mimic::{Arguments, Failed, Trial};

fn main() {
    let args = Arguments::from_args();
    let trials: Vec<Trial> = coordinet_tests::all_cases()
        .map(|case| Trial::test(case.name, move || (case.run)().map_err(|f| Failed::from(f.to_string()))))
        .collect();
    assert!(!trials.is_empty(), "the conformance suite has no case");
    libtest_mimic::run(&args, trials).exit();
}
