//! Command-line values shared by several subcommands: comma-separated number lists and the blob
//! precision. Clap calls these as value parsers; the commands also use [`parse_numbers`] on values
//! they split themselves. Nothing here knows a subcommand.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_lists() {
        assert_eq!(parse_numbers::<4>("1,2,3,4", false), Ok([1.0, 2.0, 3.0, 4.0]));
        assert_eq!(parse_numbers::<3>("2", true), Ok([2.0; 3]));
        assert!(parse_numbers::<3>("2", false).is_err());
        assert!(parse_numbers::<2>("1,nan", false).unwrap_err().contains("nan"));
        assert!(parse_numbers::<2>("1,2,3", false).unwrap_err().contains("expected 2"));
    }
}
