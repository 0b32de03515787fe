//! Host benchmark of one CoordiNet cycle (predict to the frame time + gated 6-DoF update) on the
//! 15-state filter, in f32 and f64, and of a prediction alone.
//!
//! ```text
//! cargo bench -p coordinet-ekf --bench predict_update
//! ```

use std::hint::black_box;

use coordinet_core::geom::quat_from_rpy;
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, FilterConfig};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::RealField;

/// A vehicle on a 100 m circle at 10 m/s, seen at 16 Hz (bounded, so the benchmark can run forever).
fn frame<T: RealField + Copy>(k: u64) -> CoordinetMeasurement<T> {
    let t = k as f64 / 16.0;
    let w = 0.1;
    let a = w * t;
    // Deterministic small "noise" so every update does real work.
    let n = ((k.wrapping_mul(2_654_435_761) % 1000) as f64 / 1000.0 - 0.5) * 0.5;
    let q = quat_from_rpy(0.01 * n, -0.01 * n, a + core::f64::consts::FRAC_PI_2).coords;
    let c = |v: f64| nalgebra::convert::<f64, T>(v);
    CoordinetMeasurement::new(
        t,
        [c(100.0 * a.cos() + n), c(100.0 * a.sin() - n), c(0.1 * n)],
        [c(q[0]), c(q[1]), c(q[2]), c(q[3])],
        [c(0.5), c(0.7), c(0.2)],
        c(0.001),
    )
}

fn warmed_up<T: RealField + Copy>() -> (CoordinetEkf<T>, u64) {
    let mut ekf = CoordinetEkf::<T>::new(FilterConfig::default()).unwrap();
    for k in 0..200 {
        ekf.update_coordinet(&frame(k)).unwrap();
    }
    (ekf, 200)
}

fn bench(c: &mut Criterion) {
    let (mut ekf, mut k) = warmed_up::<f32>();
    c.bench_function("predict+update f32", |b| {
        b.iter(|| {
            k += 1;
            black_box(ekf.update_coordinet(black_box(&frame(k))).unwrap());
        })
    });
    let (mut ekf, mut k) = warmed_up::<f64>();
    c.bench_function("predict+update f64", |b| {
        b.iter(|| {
            k += 1;
            black_box(ekf.update_coordinet(black_box(&frame(k))).unwrap());
        })
    });
    let (mut ekf, mut k) = warmed_up::<f32>();
    c.bench_function("measurement construction only (baseline)", |b| {
        b.iter(|| {
            k += 1;
            black_box(frame::<f32>(k));
        })
    });
    let (ekf0, k0) = warmed_up::<f32>();
    c.bench_function("predict f32 (1/16 s)", |b| {
        b.iter_batched_ref(
            || ekf0.clone(),
            |e| black_box(e.predict(black_box(k0 as f64 / 16.0 + 0.0625)).unwrap()),
            criterion::BatchSize::SmallInput,
        )
    });
    let _ = &mut ekf;
}

criterion_group!(benches, bench);
criterion_main!(benches);
