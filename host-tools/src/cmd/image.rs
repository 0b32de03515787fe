//! `coordinet image`: a validated model blob as a flash image for the firmware's model region,
//! raw (`bin`) or Intel HEX at the region's address (the format is [`crate::io::flash_image`]).

use crate::exit::CliError;
use crate::io::atomic::{PendingFile, commit_all};
use crate::io::clash::{Named, check_outputs};
use crate::io::{self, flash_image};
use crate::output;
use crate::values::parse_u32;
use clap::{Args, ValueEnum};
use coordinet_core::blob::{AlignedBuf, Model};
use std::io::Write as _;
use std::path::PathBuf;

const EXAMPLES: &str = "\
The blob is validated first (header, CRC, sections, shapes, memory plan: what the firmware checks at
boot); with --region-size it must fit the region. A blob that fails either is refused with exit code
2 and nothing is written. `bin` is the blob's bytes as they are (flash them at ADDR yourself); `ihex`
places them at ADDR (I32HEX: extended linear address records at every 64 KiB boundary, 16 data bytes
per record). ADDR and BYTES take decimal or 0x hexadecimal, with an optional K or M suffix.

Examples:
  coordinet image model.cnb --format ihex --address 0x08040000 --region-size 768K -o model.hex
  coordinet image model.cnb --format bin --address 0x08040000 -o model.bin";

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImageFormat {
    /// Raw bytes.
    Bin,
    /// Intel HEX at ADDR.
    Ihex,
}

/// Arguments of `coordinet image`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct ImageArgs {
    /// The model blob.
    #[arg(value_name = "MODEL.cnb")]
    pub blob: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    pub format: ImageFormat,
    /// Start address of the model region.
    #[arg(long, value_name = "ADDR", value_parser = parse_u32)]
    pub address: u32,
    /// Size of the model region (bytes); the blob must fit.
    #[arg(long, value_name = "BYTES", value_parser = parse_u32)]
    pub region_size: Option<u32>,
    /// Output file.
    #[arg(short, long, value_name = "OUT")]
    pub output: PathBuf,
}

/// Reads and validates the blob.
fn read_blob(args: &ImageArgs) -> Result<AlignedBuf, CliError> {
    let bytes = io::read_bytes(&args.blob).map_err(CliError::reading)?;
    let buf = AlignedBuf::from_bytes(&bytes);
    Model::parse(buf.as_bytes())
        .map_err(|e| CliError::input(format!("{}: not a valid model blob: {e}", args.blob.display())))?;
    if let Some(region) = args.region_size
        && bytes.len() as u64 > u64::from(region)
    {
        return Err(CliError::input(format!(
            "{}: the blob is {} bytes, the region (--region-size) {region} bytes",
            args.blob.display(),
            bytes.len()
        )));
    }
    Ok(buf)
}

/// Runs `coordinet image`.
pub fn run(args: &ImageArgs) -> Result<(), CliError> {
    check_outputs(&[Named::new("MODEL.cnb", &args.blob)], &[Named::new("-o", &args.output)])
        .map_err(CliError::input)?;
    let blob = read_blob(args)?;
    let bytes = blob.as_bytes();
    let content = match args.format {
        ImageFormat::Bin => bytes.to_vec(),
        ImageFormat::Ihex => flash_image::ihex_text(args.address, bytes)
            .map_err(|e| CliError::input(format!("--address: {e}")))?
            .into_bytes(),
    };
    let mut f = PendingFile::create(&args.output).map_err(CliError::writing)?;
    f.writer().write_all(&content).map_err(|e| CliError::writing(f.wrap(e)))?;
    commit_all(vec![f]).map_err(CliError::writing)?;
    output::stderr_line(&format!(
        "image: {} bytes at {:#010x}..{:#010x}{} written to {}",
        bytes.len(),
        args.address,
        u64::from(args.address) + bytes.len() as u64,
        args.region_size.map(|r| format!(" ({r} byte region)")).unwrap_or_default(),
        args.output.display()
    ))
}
