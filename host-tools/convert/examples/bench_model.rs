//! `cargo run --release -p coordinet-convert --example bench_model -- MODEL.onnx [RUNS]`: the
//! `bench` command (our f32 and int8 engine vs tract's optimised plan, one thread).
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let runs = args.get(1).map(|r| r.parse()).transpose()?.unwrap_or(10);
    let opts = coordinet_convert::commands::BenchOptions {
        model: args[0].clone().into(),
        threads: 1,
        runs,
        calib: args.iter().skip(2).map(Into::into).collect(),
        progress: true,
    };
    println!("{}", coordinet_convert::commands::bench(&opts)?);
    Ok(())
}
