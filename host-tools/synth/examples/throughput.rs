//! Renders a drive of a RobotCar `ins.csv` through a freshly generated world and reports frames/s;
//! optionally writes a few frames as PPM for a look.
//!
//! `cargo run --release -p coordinet-synth --example throughput -- INS.csv HxW FRAMES [PPM_DIR]`

use coordinet_core::geom::{Pose, quat_from_rpy};
use coordinet_synth::{Conditions, Intrinsics, World, camera, render_sequence};
use nalgebra::Vector3;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, ins, size, count, ..] = args.as_slice() else {
        eprintln!("usage: throughput INS.csv HxW FRAMES [PPM_DIR]");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(ins).expect("read ins.csv");
    let rows: Vec<(f64, [f64; 5])> = text
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v = |i: usize| f[i].parse::<f64>().expect("number");
            (v(0) * 1e-6, [v(5), v(6), v(12), v(13), v(14)])
        })
        .collect();
    let drive: Vec<[f64; 2]> = rows.iter().map(|r| [r.1[0], r.1[1]]).collect();
    let t0 = std::time::Instant::now();
    let world = World::generate(&[drive], 1).expect("world");
    println!("world: {} objects in {:.2} s", world.file.objects.len(), t0.elapsed().as_secs_f64());
    let mut kinds = std::collections::BTreeMap::new();
    for o in &world.file.objects {
        *kinds.entry(format!("{:?}", o.kind)).or_insert(0usize) += 1;
    }
    println!("  {kinds:?}");
    let o = world.file.origin;
    let body: Vec<(f64, Pose<f64>)> = rows
        .iter()
        .map(|(t, v)| (*t, Pose::new(Vector3::new(v[0] - o[0], v[1] - o[1], 0.0), quat_from_rpy(v[2], v[3], v[4]))))
        .collect();
    let (h, w) = size.split_once('x').map(|(h, w)| (h.parse().unwrap(), w.parse().unwrap())).expect("HxW");
    let n: usize = count.parse().expect("FRAMES");
    let step = (body.len() / n).max(1);
    let cams: Vec<(f64, Pose<f64>)> =
        body.iter().step_by(step).take(n).map(|(t, b)| (*t, camera::camera_pose(b))).collect();
    let cond = Conditions::generate(3, cams[0].0, cams[cams.len() - 1].0);
    let k = Intrinsics::new(h, w).expect("size");
    let t1 = std::time::Instant::now();
    let frames = render_sequence(&world, k, &cams, &cond).expect("render");
    let s = t1.elapsed().as_secs_f64();
    println!(
        "{} frames {h}x{w} in {s:.3} s: {:.0} frames/s ({} threads)",
        frames.len(),
        frames.len() as f64 / s,
        rayon::current_num_threads()
    );
    if let Some(dir) = args.get(4) {
        std::fs::create_dir_all(dir).expect("dir");
        for (i, f) in frames.iter().enumerate().step_by((frames.len() / 12).max(1)) {
            let mut ppm = format!("P6\n{w} {h}\n255\n").into_bytes();
            ppm.extend_from_slice(&f.rgb);
            std::fs::write(format!("{dir}/{i:05}.ppm"), ppm).expect("write");
        }
    }
}
