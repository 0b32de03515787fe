//! Measures the two rotation-covariance mappings (paper diagonal vs tangent-space isotropic) on
//! simulated trajectories, to choose the default by measurement.
//!
//! ```text
//! cargo run --release -p coordinet-ekf --example compare_rotation_covariance
//! ```

#[path = "../tests/common/mod.rs"]
mod common;

use common::{Motion, Noise, raw_errors, run, simulate};
use coordinet_ekf::{CoordinetEkf, FilterConfig, RotationCovariance};

fn main() {
    let scenarios = [
        ("car", Motion::CAR, 0.0),
        ("car, 5% outliers", Motion::CAR, 0.05),
        ("aerial (pitch to 69 deg)", Motion::AERIAL, 0.0),
        ("aerial, 5% outliers", Motion::AERIAL, 0.05),
    ];
    println!("| scenario | covariance | mean t (m) | max t (m) | mean rot (deg) | max rot (deg) | rejected |");
    println!("|---|---|---|---|---|---|---|");
    for (name, motion, outliers) in scenarios {
        let mut sums = [[0.0f64; 5]; 3];
        let seeds = 8;
        for seed in 0..seeds {
            let noise = Noise { outliers, ..Noise::COORDINET };
            let frames = simulate(motion, noise, 4000, 16.0, 100 + seed);
            let raw = raw_errors(&frames[100..]);
            let add = |acc: &mut [f64; 5], e: &common::Errors, rejected: usize| {
                acc[0] += e.mean_t;
                acc[1] += e.max_t;
                acc[2] += e.mean_r_deg;
                acc[3] += e.max_r_deg;
                acc[4] += rejected as f64;
            };
            add(&mut sums[0], &raw, 0);
            for (k, rc) in
                [RotationCovariance::PaperDiagonal, RotationCovariance::TangentIsotropic].into_iter().enumerate()
            {
                let config = FilterConfig { rotation_covariance: rc, ..FilterConfig::default() };
                let mut ekf = CoordinetEkf::<f32>::new(config).unwrap();
                let r = run(&mut ekf, &frames, 100);
                add(&mut sums[k + 1], &r.errors, r.rejected);
            }
        }
        for (k, label) in ["raw measurements", "paper diagonal", "tangent isotropic"].iter().enumerate() {
            let s = sums[k].map(|v| v / seeds as f64);
            println!("| {name} | {label} | {:.3} | {:.2} | {:.3} | {:.2} | {:.1} |", s[0], s[1], s[2], s[3], s[4]);
        }
    }
}
