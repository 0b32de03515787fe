//! Executed-instruction benchmark of the EKF on the target: `EKF_BENCH_ITERS` (build-time
//! environment variable, default 1000) CoordiNet cycles of the 15-state f32 filter, each a
//! prediction to the next frame time (1/16 s) plus a gated 6-DoF update
//! (`CoordinetEkf::update_coordinet`). Everything else (set-up, the measurement table, the
//! report) is identical whatever the iteration count, so
//! `(count(N) − count(0)) / N` from QEMU's instruction-count plugin is the cost of one cycle.
//! `EKF_BENCH_MODE=predict` or `=update` times the two halves separately.
//!
//! ```text
//! cd coordinet-fw
//! PLUGIN=$(../../shared/tools/qemu-insn-plugin.sh)
//! for n in 0 1000; do
//!   EKF_BENCH_ITERS=$n QEMU_EXTRA="-plugin $PLUGIN -d plugin -D insn-$n.log" \
//!     cargo run --release --bin ekf_bench
//! done
//! grep 'total insns' insn-0.log insn-1000.log
//! ```
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, FilterConfig, UpdateOutcome};
use coordinet_fw::semihosting::{ExitCode, exit};

coordinet_fw::install_test_handlers!();

/// Iterations of the timed loop, from the build environment.
const ITERS: u32 = match option_env!("EKF_BENCH_ITERS") {
    Some(s) => parse_u32(s),
    None => 1000,
};

/// `const` decimal parser for the iteration count (a malformed value fails the build).
const fn parse_u32(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut v: u32 = 0;
    while i < b.len() {
        assert!(b[i].is_ascii_digit(), "EKF_BENCH_ITERS must be a decimal number");
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    v
}

/// What the timed loop runs, from `EKF_BENCH_MODE`: `cycle` (default: predict + update), `predict`
/// (prediction by 1/16 s only) or `update` (update at an unchanged time: no prediction).
const MODE: &str = coordinet_fw::build_case!("EKF_BENCH_MODE", "cycle");

/// Size of the measurement table the loop cycles through.
const TABLE: usize = 32;

#[cortex_m_rt::entry]
fn main() -> ! {
    // A vehicle near a fixed pose, seen with small deterministic noise: every update is accepted,
    // so each iteration runs the full predict + gated Joseph-form update.
    let mut table = [CoordinetMeasurement::new(0.0, [0.0f32; 3], [0.0, 0.0, 0.0, 1.0], [0.5, 0.5, 0.2], 0.001); TABLE];
    let mut seed = 0x2545_F491u32;
    for m in table.iter_mut() {
        let mut noise = [0.0f32; 4];
        for n in noise.iter_mut() {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            *n = (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
        }
        m.position = [100.0 + noise[0], 50.0 + noise[1], 0.2 * noise[2]];
        // Yaw ≈ 0.7 rad with a small wobble: [0, 0, sin(yaw/2), cos(yaw/2)] up to normalisation.
        m.orientation_xyzw = [0.0, 0.0, 0.343 + 0.01 * noise[3], 0.939];
    }
    // No gap reset in the prediction-only mode.
    let config = FilterConfig { reinit_gap: 1e9, ..FilterConfig::default() };
    let Ok(mut ekf) = CoordinetEkf::<f32>::new(config) else { exit(ExitCode::CasesFailed) };
    let mode = match MODE.as_bytes() {
        b"predict" => 1,
        b"update" => 2,
        _ => 0,
    };
    let mut t = 0.0f64;
    let mut accepted = 0u32;
    // Warm-up (same in every build): initialise and settle.
    for m in table.iter() {
        let mut m = *m;
        m.time = t;
        t += 0.0625;
        let _ = ekf.update_coordinet(&m);
    }
    let iters = core::hint::black_box(ITERS);
    for i in 0..iters {
        let mut m = table[i as usize % TABLE];
        if mode != 2 {
            t += 0.0625;
        }
        m.time = t;
        if mode == 1 {
            if ekf.predict(core::hint::black_box(t)).is_ok() {
                accepted += 1;
            }
        } else if let Ok(report) = ekf.update_coordinet(core::hint::black_box(&m))
            && report.outcome == UpdateOutcome::Accepted
        {
            accepted += 1;
        }
    }
    let p = ekf.position();
    defmt::println!(
        "ekf_bench: mode {=str}, {=u32} iterations, {=u32} accepted; x = {=f32} y = {=f32}",
        MODE,
        iters,
        accepted,
        p.x,
        p.y
    );
    exit(if accepted == iters { ExitCode::Success } else { ExitCode::CasesFailed })
}
