//! Op records: the fixed-size record of one op and its structural decoding (codes known, ids in
//! range, reserved fields zero). What a record *means* (its kernel call) is `blob::bind`'s.

use super::bytes::{i32_at, u8_at, u16_at};
use super::error::OpFault;
use super::format::{ActivationCode, MAX_OP_CONSTS, MAX_OP_INPUTS, NO_TENSOR, OP_PARAMS, OpCode, op};

/// One op record, structurally decoded (codes known, ids in range, reserved fields zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OpRecord {
    /// What the op computes.
    pub code: OpCode,
    /// Fused activation.
    pub activation: ActivationCode,
    /// Activation input ids; the first [`Self::n_inputs`] are used.
    pub input_ids: [u16; MAX_OP_INPUTS],
    /// Number of used inputs.
    pub n_inputs: u8,
    /// Output tensor id.
    pub output: u16,
    /// Constant operand ids (`0xFFFF` = none), meaning per op code.
    pub consts: [u16; MAX_OP_CONSTS],
    /// Parameters, meaning per op code.
    pub params: [i32; OP_PARAMS],
}

impl OpRecord {
    /// The used input ids.
    /// (`decode` never sets more than [`MAX_OP_INPUTS`]; a record built by hand with more gives all
    /// of `input_ids`.)
    pub fn inputs(&self) -> &[u16] {
        self.input_ids.split_at(usize::from(self.n_inputs).min(MAX_OP_INPUTS)).0
    }
}

/// Structural decoding of one op record.
pub(crate) fn decode(rec: &[u8], n_tensors: usize) -> Result<OpRecord, OpFault> {
    let raw_code = u16_at(rec, op::CODE).ok_or(OpFault::ReservedNonZero)?;
    let code = OpCode::from_code(raw_code).ok_or(OpFault::UnknownCode(raw_code))?;
    let activation = u8_at(rec, op::ACTIVATION).and_then(ActivationCode::from_code).ok_or(OpFault::BadActivation)?;
    if u8_at(rec, op::RESERVED0) != Some(0) || u16_at(rec, op::RESERVED1) != Some(0) {
        return Err(OpFault::ReservedNonZero);
    }
    let mut input_ids = [NO_TENSOR; MAX_OP_INPUTS];
    let mut n_inputs = 0u8;
    for (i, slot) in input_ids.iter_mut().enumerate() {
        let id = u16_at(rec, op::INPUTS + 2 * i).ok_or(OpFault::BadInput(i as u8))?;
        if id == NO_TENSOR {
            continue;
        }
        if n_inputs as usize != i || id as usize >= n_tensors {
            return Err(OpFault::BadInput(i as u8));
        }
        *slot = id;
        n_inputs += 1;
    }
    let output = u16_at(rec, op::OUTPUT).ok_or(OpFault::BadOutput)?;
    if output as usize >= n_tensors {
        return Err(OpFault::BadOutput);
    }
    let mut consts = [NO_TENSOR; MAX_OP_CONSTS];
    for (i, slot) in consts.iter_mut().enumerate() {
        let id = u16_at(rec, op::CONSTS + 2 * i).ok_or(OpFault::BadConst(i as u8))?;
        if id != NO_TENSOR && id as usize >= n_tensors {
            return Err(OpFault::BadConst(i as u8));
        }
        *slot = id;
    }
    let mut params = [0i32; OP_PARAMS];
    for (i, p) in params.iter_mut().enumerate() {
        *p = i32_at(rec, op::PARAMS + 4 * i).ok_or(OpFault::BadParam(i as u8))?;
    }
    Ok(OpRecord { code, activation, input_ids, n_inputs, output, consts, params })
}
