//! The model blob and executor: `coordinet-core`'s golden check (a small CoordiNet-shaped network
//! with CoordConv, CWAP, residual and depthwise blocks, written by the blob writer). int8 outputs and
//! tensor CRCs must be bit-identical to the host's; f32 outputs within 1e-5 relative.

use crate::{Case, Failure, ensure};

/// The cases of this suite.
pub static CASES: &[Case] = &[Case { name: "model::golden_blobs", run: golden_blobs }];

fn golden_blobs() -> Result<(), Failure> {
    let r = crate::golden::check_golden();
    ensure!(r.is_ok(), "{:?}", r);
    Ok(())
}
