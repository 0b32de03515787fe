//! Prints tract's decluttered typed graph of an ONNX model (developer aid for the lowering).
//!
//! `MODE=typed|prop|declutter cargo run -p coordinet-convert --example dump_tract -- MODEL.onnx`
use tract_onnx::prelude::*;

fn main() -> TractResult<()> {
    let path = std::env::args().nth(1).expect("usage: dump_tract MODEL.onnx");
    let mut model = tract_onnx::onnx().model_for_path(&path)?.into_typed()?;
    match std::env::var("MODE").as_deref() {
        Ok("typed") => {}
        Ok("prop") => tract_onnx::tract_core::optim::Optimizer::prop_consts().optimize(&mut model)?,
        _ => model = model.into_decluttered()?,
    }
    for node in model.nodes() {
        let inputs: Vec<String> = node.inputs.iter().map(|o| format!("{}/{}", o.node, o.slot)).collect();
        let fact = node.outputs.first().map(|o| format!("{:?}", o.fact)).unwrap_or_default();
        let fact: String = fact.chars().take(120).collect();
        println!("{:4} {:50} {:28} in={:?} -> {}", node.id, node.name, node.op.name(), inputs, fact);
        if std::env::var("DUMP_OP").is_ok() {
            let s = format!("{:?}", node.op);
            println!("       {}", s.chars().take(400).collect::<String>());
        }
    }
    println!("outputs: {:?}", model.output_outlets()?);
    Ok(())
}
