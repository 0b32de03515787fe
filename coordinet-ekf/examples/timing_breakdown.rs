//! Rough per-operation timing (release), complementing the Criterion benchmark.
//! `cargo run --release -p coordinet-ekf --example timing_breakdown`
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, FilterConfig};
use std::hint::black_box;
use std::time::Instant;

fn frame(k: u64) -> CoordinetMeasurement<f32> {
    let t = k as f64 / 16.0;
    let a = 0.1 * t;
    let n = ((k.wrapping_mul(2_654_435_761) % 1000) as f64 / 1000.0 - 0.5) * 0.5;
    let q = coordinet_core::geom::quat_from_rpy(0.01 * n, -0.01 * n, a + core::f64::consts::FRAC_PI_2).coords;
    CoordinetMeasurement::new(
        t,
        [(100.0 * a.cos() + n) as f32, (100.0 * a.sin() - n) as f32, (0.1 * n) as f32],
        [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
        [0.5, 0.7, 0.2],
        0.001,
    )
}

fn main() {
    let mut ekf = CoordinetEkf::<f32>::new(FilterConfig { reinit_gap: 1e9, ..FilterConfig::default() }).unwrap();
    for k in 0..200 {
        ekf.update_coordinet(&frame(k)).unwrap();
    }
    let n = 200_000u64;
    if std::env::var_os("CYCLES_ONLY").is_some() {
        // For CPU-time measurement (`/usr/bin/time`): exactly 10⁶ predict+update cycles.
        let mut e = ekf.clone();
        for k in 200..200 + 1_000_000 {
            black_box(e.update_coordinet(black_box(&frame(k))).unwrap());
        }
        println!("{:?}", e.position());
        return;
    }
    let mut best = [f64::MAX; 3];
    for _ in 0..5 {
        let mut e = ekf.clone();
        let t0 = Instant::now();
        for k in 200..200 + n {
            black_box(e.update_coordinet(black_box(&frame(k))).unwrap());
        }
        best[0] = best[0].min(t0.elapsed().as_secs_f64() / n as f64);
        let mut e = ekf.clone();
        let t0 = Instant::now();
        for k in 200..200 + n {
            black_box(e.predict(k as f64 / 16.0).unwrap());
        }
        best[1] = best[1].min(t0.elapsed().as_secs_f64() / n as f64);
        let mut e = ekf.clone();
        let m = frame(199);
        let t0 = Instant::now();
        for _ in 0..n {
            black_box(e.update_coordinet(black_box(&m)).unwrap());
        }
        best[2] = best[2].min(t0.elapsed().as_secs_f64() / n as f64);
    }
    println!(
        "predict+update {:.3} us, predict {:.3} us, update (dt = 0) {:.3} us",
        best[0] * 1e6,
        best[1] * 1e6,
        best[2] * 1e6
    );
}
