//! Per-op int8 sensitivity: the pose error with each op alone kept in f32 (developer aid).
//!
//! `cargo run --release -p coordinet-convert --example sensitivity -- MODEL.onnx CALIB...`
use std::path::PathBuf;

use coordinet_convert::calibrate::{Calibration, RangeMethod};
use coordinet_convert::emit::{Precision, emit};
use coordinet_convert::engine::{Engine, rel_l2};
use coordinet_convert::inputs::{chw_to_hwc, load_samples};
use coordinet_core::blob::AlignedBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (_, graph) = coordinet_convert::commands::export::lower_model(&PathBuf::from(&args[0]))?;
    let graph = if std::env::var("CLE").is_ok() {
        let (g, n) = coordinet_convert::calibrate::equalize(&graph);
        eprintln!("equalised {n} pairs");
        g
    } else {
        graph
    };
    let calib: Vec<PathBuf> = args[1..].iter().map(PathBuf::from).collect();
    let [c, h, w] = graph.input_chw;
    let samples = load_samples(&calib, graph.input_chw, &[0.0; 3], &[1.0; 3])?;
    let hwc: Vec<Vec<f32>> = samples.iter().map(|s| chw_to_hwc(&s.chw, c, h, w)).collect();
    let cal = Calibration::collect(&graph, &hwc, || {})?;
    let method = match std::env::var("METHOD").as_deref() {
        Ok("minmax") => RangeMethod::MinMax,
        Ok("mse") => RangeMethod::Mse,
        Ok(p) if p.starts_with('p') => RangeMethod::Percentile { percent: p[1..].parse()? },
        _ => RangeMethod::Percentile { percent: 99.99 },
    };
    let measure = |f32_ops: Vec<bool>| -> Result<f64, Box<dyn std::error::Error>> {
        let plan = cal.plan(method, f32_ops);
        let (bytes, _) = emit(&graph, &Precision::Int8(&plan), Default::default())?;
        let blob = AlignedBuf::from_bytes(&bytes);
        let mut e = Engine::new(&blob)?;
        let mut sum = 0.0;
        for (s, r) in samples.iter().zip(&cal.reference_pose) {
            sum += rel_l2(&e.run_normalized(&s.chw)?.raw_pose, r);
        }
        Ok(sum / samples.len() as f64)
    };
    let n = graph.ops.len();
    println!("all int8: {:.3} %", 100.0 * measure(vec![false; n])?);
    if std::env::var("PER_VALUE").is_ok() {
        let base = cal.plan(method, vec![false; n]);
        let mm = cal.plan(RangeMethod::MinMax, vec![false; n]);
        for v in 0..graph.shapes.len() {
            let mut p = base.clone();
            p.ranges[v] = mm.ranges[v];
            p.pre_ranges[v] = mm.pre_ranges[v];
            let (bytes, _) = emit(&graph, &Precision::Int8(&p), Default::default())?;
            let blob = AlignedBuf::from_bytes(&bytes);
            let mut e = Engine::new(&blob)?;
            let mut sum = 0.0;
            for (s, r) in samples.iter().zip(&cal.reference_pose) {
                sum += rel_l2(&e.run_normalized(&s.chw)?.raw_pose, r);
            }
            println!(
                "value {v:3} minmax {:?} vs {:?}: {:.3} %",
                mm.ranges[v],
                base.ranges[v],
                100.0 * sum / samples.len() as f64
            );
        }
        return Ok(());
    }
    if std::env::var("ALL_ONLY").is_ok() {
        return Ok(());
    }
    for i in 0..n {
        let mut f = vec![false; n];
        f[i] = true;
        println!("op {i:3} {:14} f32: {:.3} %", graph.ops[i].kind(), 100.0 * measure(f)?);
    }
    Ok(())
}
