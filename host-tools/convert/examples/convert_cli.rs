//! A minimal argument-vector front end to the commands, until they are wired into the
//! `coordinet` clap CLI (host-tools/src):
//!
//! ```sh
//! convert_cli export MODEL.onnx OUT.cnb [f32|int8] [CALIB...]
//! convert_cli inspect MODEL.cnb
//! convert_cli run MODEL.cnb INPUT.npy|IMAGE
//! convert_cli verify MODEL.onnx MODEL.cnb INPUTS...
//! ```
//! Add `JSON=1` for JSON output. Exit codes as `ConvertError::exit_code`; verify failure is 3.
use coordinet_convert::commands::*;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let json = std::env::var("JSON").is_ok();
    let show = |d: &dyn std::fmt::Display, j: serde_json::Result<String>| {
        if json { println!("{}", j.unwrap_or_default()) } else { println!("{d}") }
    };
    let res: coordinet_convert::Result<i32> = (|| {
        match a.first().map(String::as_str) {
            Some("export") => {
                let mut o = ExportOptions::new(&a[1], &a[2]);
                o.progress = true;
                if a.get(3).map(String::as_str) == Some("int8") {
                    o.precision = ExportPrecision::Int8;
                    o.calib = a[4..].iter().map(Into::into).collect();
                }
                let r = export(&o)?;
                show(&r, serde_json::to_string_pretty(&r));
            }
            Some("inspect") => {
                let r = inspect(std::path::Path::new(&a[1]))?;
                show(&r, serde_json::to_string_pretty(&r));
            }
            Some("run") => {
                let r = run(&RunOptions { model: a[1].clone().into(), input: a[2].clone().into() })?;
                show(&r, serde_json::to_string_pretty(&r));
            }
            Some("verify") => {
                let o = VerifyOptions {
                    onnx: a[1].clone().into(),
                    blob: a[2].clone().into(),
                    inputs: a[3..].iter().map(Into::into).collect(),
                    thresholds: None,
                    progress: true,
                };
                let r = verify(&o)?;
                show(&r, serde_json::to_string_pretty(&r));
                return Ok(if r.passed { 0 } else { 3 });
            }
            _ => {
                eprintln!("usage: convert_cli export|inspect|run|verify ...");
                return Ok(2);
            }
        }
        Ok(0)
    })();
    match res {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(i32::from(e.exit_code()));
        }
    }
}
