//! Command-line values shared by several subcommands: comma-separated number lists, 32-bit
//! integers (addresses, sizes) and the blob precision. Clap calls these as value parsers; the
//! commands also use [`parse_numbers`] on values they split themselves. Nothing here knows a subcommand.

use clap::ValueEnum;

/// Parses `N` comma-separated finite numbers (`"1,2.5,3"`); a single number is repeated when
/// `broadcast` is set (`"2"` → `[2, 2, 2]`).
pub fn parse_numbers<const N: usize>(text: &str, broadcast: bool) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| format!("`{s}` is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    match values.len() {
        1 if broadcast => Ok([values[0]; N]),
        n if n == N => Ok(core::array::from_fn(|i| values[i])),
        n => Err(format!("expected {N} comma-separated numbers{}, got {n}", if broadcast { " (or one)" } else { "" })),
    }
}

/// The precision of a model blob (`export --precision`, `replay --precision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BlobPrecision {
    /// f32 weights and activations.
    F32,
    /// int8 weights and activations (post-training static quantisation).
    Int8,
}

/// Parses an unsigned integer in decimal or `0x` hexadecimal, with optional `_` separators and
/// an optional `K` (KiB) or `M` (MiB) suffix (`0x0804_0000`, `262144`, `256K`), as a `u32`
/// (addresses and flash region sizes).
pub fn parse_u32(text: &str) -> Result<u32, String> {
    let clean: String = text.trim().chars().filter(|&c| c != '_').collect();
    let (digits, scale) = match clean.strip_suffix(['K', 'k']) {
        Some(d) => (d, 1024u64),
        None => match clean.strip_suffix(['M', 'm']) {
            Some(d) => (d, 1024 * 1024),
            None => (clean.as_str(), 1),
        },
    };
    let value = match digits.strip_prefix("0x").or_else(|| digits.strip_prefix("0X")) {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => digits.parse::<u64>(),
    }
    .map_err(|_| format!("`{text}` is not an integer (decimal, or hexadecimal with 0x)"))?;
    value
        .checked_mul(scale)
        .and_then(|v| u32::try_from(v).ok())
        .ok_or_else(|| format!("`{text}` does not fit in 32 bits"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u32_values() {
        assert_eq!(parse_u32("0x0804_0000"), Ok(0x0804_0000));
        assert_eq!(parse_u32("262144"), Ok(262_144));
        assert_eq!(parse_u32("256K"), Ok(262_144));
        assert_eq!(parse_u32("1M"), Ok(1 << 20));
        assert!(parse_u32("0x1_0000_0000").unwrap_err().contains("32 bits"));
        assert!(parse_u32("12abc").unwrap_err().contains("not an integer"));
        assert!(parse_u32("-1").is_err());
    }

    #[test]
    fn number_lists() {
        assert_eq!(parse_numbers::<4>("1,2,3,4", false), Ok([1.0, 2.0, 3.0, 4.0]));
        assert_eq!(parse_numbers::<3>("2", true), Ok([2.0; 3]));
        assert!(parse_numbers::<3>("2", false).is_err());
        assert!(parse_numbers::<2>("1,nan", false).unwrap_err().contains("nan"));
        assert!(parse_numbers::<2>("1,2,3", false).unwrap_err().contains("expected 2"));
    }
}
