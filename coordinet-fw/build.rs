//! Links the firmware binaries: puts the right `memory.x` for the build target on the linker search
//! path and passes the linker scripts. The memory layout is `memory-mps3-an547.x`
//! for Armv8-M Mainline (Cortex-M55 on `mps3-an547`), `memory-mps2.x` for everything else
//! (Cortex-M7 on `mps2-an500`, Cortex-M4F on `mps2-an386`).

use std::{env, fs, path::PathBuf};

fn main() {
    let target = env::var("TARGET").unwrap_or_default();
    let memory = if target.starts_with("thumbv8m.main") { "memory-mps3-an547.x" } else { "memory-mps2.x" };
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy(memory, out.join("memory.x")).unwrap_or_else(|e| panic!("copying {memory}: {e}"));
    println!("cargo:rustc-link-search={}", out.display());
    // The linker scripts of cortex-m-rt (`link.x`, which includes `memory.x`) and defmt. They are
    // given here rather than as `rustflags` in .cargo/config.toml because a `RUSTFLAGS` variable
    // (e.g. `RUSTFLAGS="-D warnings"` in CI) replaces config rustflags entirely, which would
    // silently drop them and break the link.
    for arg in ["--nmagic", "-Tlink.x", "-Tdefmt.x"] {
        println!("cargo:rustc-link-arg-bins={arg}");
    }
    // `board_mps3`: the peripheral map of `src/board` for the same targets as the memory map.
    println!("cargo::rustc-check-cfg=cfg(board_mps3)");
    if target.starts_with("thumbv8m.main") {
        println!("cargo::rustc-cfg=board_mps3");
    }
    println!("cargo:rerun-if-changed={memory}");
    println!("cargo:rerun-if-changed=build.rs");
}
