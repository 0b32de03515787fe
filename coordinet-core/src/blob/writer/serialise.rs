//! Serialisation of a planned [`ModelBuilder`] into blob bytes, with the layout constants of
//! [`crate::blob::format`].

use alloc::vec::Vec;

use super::{BuildError, ModelBuilder, QuantSpec, to_bytes_f32};
use crate::blob::format::{
    self, FORMAT_MAJOR, FORMAT_MINOR, HEADER_LEN, MAGIC, META_LEN, NO_TENSOR, OP_LEN, PLAN_ENTRY_LEN,
    SECTION_ENTRY_LEN, SectionKind, Storage, TABLE_HEADER_LEN, TENSOR_LEN, align_up, header, meta, op, plan, section,
    tensor,
};
use crate::blob::planner::Buffer;
use crate::blob::view::QuatOrder;

/// `u32` of a size, or [`BuildError::TooLarge`].
fn u32_of(v: usize) -> Result<u32, BuildError> {
    u32::try_from(v).map_err(|_| BuildError::TooLarge)
}

/// Copies `v` into `b` at `off` (the section buffers are sized for every field written).
fn put(b: &mut [u8], off: usize, v: &[u8]) {
    if let Some(d) = b.get_mut(off..off + v.len()) {
        d.copy_from_slice(v);
    }
}

impl ModelBuilder {
    /// The blob bytes: the five sections behind the header and section table.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn serialise(
        &self,
        input: u16,
        pose: u16,
        logvar: u16,
        arena: &[Option<(usize, Buffer)>],
        activation_bytes: usize,
        scratch_bytes: usize,
    ) -> Result<Vec<u8>, BuildError> {
        let (data, places) = self.data_section();
        let meta_b = self.meta_section(input, pose, logvar)?;
        let tens = self.tensor_section(&places)?;
        let ops_b = self.op_section()?;
        let plan_b = self.plan_section(arena, activation_bytes, scratch_bytes)?;
        let sections: [(SectionKind, &[u8]); 5] = [
            (SectionKind::Meta, &meta_b),
            (SectionKind::Tensors, &tens),
            (SectionKind::Ops, &ops_b),
            (SectionKind::Plan, &plan_b),
            (SectionKind::Data, &data),
        ];
        container(&sections)
    }

    /// Data section: every constant's data then its per-channel scales, each 16-aligned; returns
    /// the bytes and each tensor's `(data offset, scales offset)`.
    fn data_section(&self) -> (Vec<u8>, Vec<(usize, usize)>) {
        let mut data: Vec<u8> = Vec::new();
        let mut places: Vec<(usize, usize)> = Vec::with_capacity(self.tensors.len());
        for t in &self.tensors {
            let (mut d_off, mut s_off) = (0, 0);
            if t.storage == Storage::Constant {
                d_off = data.len();
                data.extend_from_slice(&t.data);
                data.resize(align_up(data.len()), 0);
                if let QuantSpec::PerChannel(scales) = &t.quant {
                    s_off = data.len();
                    data.extend(to_bytes_f32(scales));
                    data.resize(align_up(data.len()), 0);
                }
            }
            places.push((d_off, s_off));
        }

        (data, places)
    }

    fn meta_section(&self, input: u16, pose: u16, logvar: u16) -> Result<Vec<u8>, BuildError> {
        let mut meta_b = alloc::vec![0u8; META_LEN];
        let m = &self.meta;
        let input_hwc = self.tensors.get(input as usize).and_then(|t| t.shape.as_hwc()).unwrap_or([0; 3]);
        put(&mut meta_b, meta::INPUT_TENSOR, &input.to_le_bytes());
        put(&mut meta_b, meta::POSE_TENSOR, &pose.to_le_bytes());
        put(&mut meta_b, meta::LOGVAR_TENSOR, &logvar.to_le_bytes());
        put(
            &mut meta_b,
            meta::QUAT_ORDER,
            &[match m.quat_order {
                QuatOrder::Xyzw => 0,
                QuatOrder::Wxyz => 1,
            }],
        );
        for (i, d) in input_hwc.iter().enumerate() {
            put(&mut meta_b, meta::INPUT_H + 4 * i, &u32_of(*d)?.to_le_bytes());
        }
        let c = input_hwc[2].min(4);
        for i in 0..c {
            put(&mut meta_b, meta::MEAN + 4 * i, &m.mean[i].to_le_bytes());
            put(&mut meta_b, meta::STD + 4 * i, &m.std[i].to_le_bytes());
        }
        put(&mut meta_b, meta::T_SCALE, &to_bytes_f32(&m.t_scale));
        put(&mut meta_b, meta::T_OFFSET, &to_bytes_f32(&m.t_offset));
        put(&mut meta_b, meta::CALIBRATION, &to_bytes_f32(&m.calibration));
        let mut name_len = m.source_name.len().min(meta::SOURCE_NAME_LEN);
        while !m.source_name.is_char_boundary(name_len) {
            name_len -= 1;
        }
        put(&mut meta_b, meta::SOURCE_NAME, m.source_name.as_bytes().get(..name_len).unwrap_or(&[]));
        put(&mut meta_b, meta::SOURCE_HASH, &m.source_hash);

        Ok(meta_b)
    }

    fn tensor_section(&self, places: &[(usize, usize)]) -> Result<Vec<u8>, BuildError> {
        let mut tens = alloc::vec![0u8; TABLE_HEADER_LEN + TENSOR_LEN * self.tensors.len()];
        put(&mut tens, 0, &u32_of(self.tensors.len())?.to_le_bytes());
        for (i, (t, (d_off, s_off))) in self.tensors.iter().zip(places).enumerate() {
            let base = TABLE_HEADER_LEN + i * TENSOR_LEN;
            let (qk, scale, zp) = match &t.quant {
                QuantSpec::None => (0u8, 0.0f32, 0i32),
                QuantSpec::PerTensor(q) => (1, q.scale, q.zero_point),
                QuantSpec::PerChannel(_) => (2, 0.0, 0),
            };
            put(&mut tens, base + tensor::DTYPE, &[t.dtype as u8, t.storage as u8, qk, t.shape.rank]);
            for (k, d) in t.shape.dims.iter().enumerate() {
                put(&mut tens, base + tensor::DIMS + 4 * k, &d.to_le_bytes());
            }
            if t.storage == Storage::Constant {
                put(&mut tens, base + tensor::DATA_OFFSET, &u32_of(*d_off)?.to_le_bytes());
                put(&mut tens, base + tensor::DATA_LEN, &u32_of(t.data.len())?.to_le_bytes());
            }
            put(&mut tens, base + tensor::SCALE, &scale.to_le_bytes());
            put(&mut tens, base + tensor::ZERO_POINT, &zp.to_le_bytes());
            put(&mut tens, base + tensor::CHANNEL_SCALES, &u32_of(*s_off)?.to_le_bytes());
        }

        Ok(tens)
    }

    fn op_section(&self) -> Result<Vec<u8>, BuildError> {
        let mut ops_b = alloc::vec![0u8; TABLE_HEADER_LEN + OP_LEN * self.ops.len()];
        put(&mut ops_b, 0, &u32_of(self.ops.len())?.to_le_bytes());
        for (i, o) in self.ops.iter().enumerate() {
            let base = TABLE_HEADER_LEN + i * OP_LEN;
            put(&mut ops_b, base + op::CODE, &(o.code as u16).to_le_bytes());
            put(&mut ops_b, base + op::ACTIVATION, &[o.activation as u8]);
            for k in 0..format::MAX_OP_INPUTS {
                let id = o.inputs.get(k).copied().unwrap_or(NO_TENSOR);
                put(&mut ops_b, base + op::INPUTS + 2 * k, &id.to_le_bytes());
            }
            put(&mut ops_b, base + op::OUTPUT, &o.output.to_le_bytes());
            for (k, c) in o.consts.iter().enumerate() {
                put(&mut ops_b, base + op::CONSTS + 2 * k, &c.to_le_bytes());
            }
            for (k, p) in o.params.iter().enumerate() {
                put(&mut ops_b, base + op::PARAMS + 4 * k, &p.to_le_bytes());
            }
        }

        Ok(ops_b)
    }

    fn plan_section(
        &self,
        arena: &[Option<(usize, Buffer)>],
        activation_bytes: usize,
        scratch_bytes: usize,
    ) -> Result<Vec<u8>, BuildError> {
        let mut plan_b = alloc::vec![0u8; TABLE_HEADER_LEN + PLAN_ENTRY_LEN * self.tensors.len()];
        put(&mut plan_b, plan::COUNT, &u32_of(self.tensors.len())?.to_le_bytes());
        put(&mut plan_b, plan::ACTIVATION_BYTES, &u32_of(activation_bytes)?.to_le_bytes());
        put(&mut plan_b, plan::SCRATCH_BYTES, &u32_of(scratch_bytes)?.to_le_bytes());
        for t in 0..self.tensors.len() {
            let base = TABLE_HEADER_LEN + t * PLAN_ENTRY_LEN;
            let (off, first, last) = match arena.get(t).copied().flatten() {
                Some((off, b)) => (u32_of(off)?, b.first as u16, b.last as u16),
                None => (plan::NOT_IN_ARENA, 0, 0),
            };
            put(&mut plan_b, base + plan::ENTRY_OFFSET, &off.to_le_bytes());
            put(&mut plan_b, base + plan::ENTRY_FIRST, &first.to_le_bytes());
            put(&mut plan_b, base + plan::ENTRY_LAST, &last.to_le_bytes());
        }

        Ok(plan_b)
    }
}

/// Header, section table and the sections, each 16-aligned; the CRC last.
fn container(sections: &[(SectionKind, &[u8]); 5]) -> Result<Vec<u8>, BuildError> {
    let table_end = HEADER_LEN + SECTION_ENTRY_LEN * sections.len();
    let mut out = alloc::vec![0u8; align_up(table_end)];
    for (i, (kind, body)) in sections.iter().enumerate() {
        let base = HEADER_LEN + i * SECTION_ENTRY_LEN;
        let offset = out.len();
        put(&mut out, base + section::KIND, &(*kind as u32).to_le_bytes());
        put(&mut out, base + section::OFFSET, &u32_of(offset)?.to_le_bytes());
        put(&mut out, base + section::LEN, &u32_of(body.len())?.to_le_bytes());
        put(&mut out, base + section::FLAGS, &section::FLAG_REQUIRED.to_le_bytes());
        out.extend_from_slice(body);
        out.resize(align_up(out.len()), 0);
    }
    let total = u32_of(out.len())?;
    put(&mut out, header::MAGIC, &MAGIC);
    put(&mut out, header::MAJOR, &FORMAT_MAJOR.to_le_bytes());
    put(&mut out, header::MINOR, &FORMAT_MINOR.to_le_bytes());
    put(&mut out, header::TOTAL_LEN, &total.to_le_bytes());
    put(&mut out, header::HEADER_LEN, &(HEADER_LEN as u16).to_le_bytes());
    put(&mut out, header::SECTION_COUNT, &(sections.len() as u16).to_le_bytes());
    let crc = format::blob_crc(&out);
    put(&mut out, header::CRC, &crc.to_le_bytes());
    Ok(out)
}
