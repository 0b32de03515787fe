//! Emits `cfg(coordinet_dsp)`, the one definition of "this target runs the Armv7E-M DSP assembly"
//! (`nn::dsp`): 32-bit Arm with the DSP extension, which every hard-float Cortex-M target
//! (`thumbv7em-none-eabihf`, `thumbv8m.main-none-eabihf`) has, or any Arm target that enables the
//! `dsp` feature explicitly.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(coordinet_dsp)");
    println!("cargo::rerun-if-changed=build.rs");
    let var = |name: &str| std::env::var(name).unwrap_or_default();
    let dsp_feature = var("CARGO_CFG_TARGET_FEATURE").split(',').any(|f| f == "dsp");
    if var("CARGO_CFG_TARGET_ARCH") == "arm" && (var("CARGO_CFG_TARGET_ABI") == "eabihf" || dsp_feature) {
        println!("cargo::rustc-cfg=coordinet_dsp");
    }
}
