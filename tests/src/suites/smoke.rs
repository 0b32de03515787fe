//! A first case that proves the harness itself works (arithmetic and float formatting on the target).

use crate::{Case, Failure, ensure, ensure_close};

/// The cases of this suite.
pub static CASES: &[Case] = &[Case { name: "smoke::float_math", run: float_math }];

fn float_math() -> Result<(), Failure> {
    let x = libm::sqrtf(2.0);
    ensure!(x > 1.41 && x < 1.42, "sqrt(2) = {}", x);
    ensure_close!(libm::atan2(1.0, 1.0) * 4.0, core::f64::consts::PI, 1e-15, "atan2");
    Ok(())
}
