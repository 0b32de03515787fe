//! [`Model::parse`]: the container (header, section table, CRC, metadata) and the orchestration
//! of every check (tensor and op records, [`super::plan_check`], [`super::bind`]). A [`Model`]
//! only exists for bytes that passed all of them.

use super::bind;
use super::bytes::{all_zero, array, f32s_at, slice, u8_at, u16_at, u32_at};
use super::error::{BlobError, SectionFault};
use super::format::{
    self, ALIGN, FORMAT_MAJOR, HEADER_LEN, MAGIC, META_LEN, OP_LEN, SECTION_ENTRY_LEN, SectionKind, TABLE_HEADER_LEN,
    TENSOR_LEN, align_up, header, meta, section,
};
use super::plan_check;
use super::record;
use super::view::{Metadata, Model, QuatOrder};

/// The known sections of a blob, as located by the section table.
struct Sections<'a> {
    meta: &'a [u8],
    tensors: &'a [u8],
    ops: &'a [u8],
    plan: &'a [u8],
    data: &'a [u8],
}

fn short(needed: usize, got: usize) -> BlobError {
    BlobError::TooShort { needed, got }
}

/// Checks the header and CRC; returns the section count.
fn check_header(bytes: &[u8]) -> Result<usize, BlobError> {
    let misalignment = bytes.as_ptr() as usize % ALIGN;
    if misalignment != 0 {
        return Err(BlobError::Misaligned { misalignment });
    }
    if bytes.len() < HEADER_LEN {
        return Err(short(HEADER_LEN, bytes.len()));
    }
    let rd16 = |off| u16_at(bytes, off).ok_or(short(off + 2, bytes.len()));
    let rd32 = |off| u32_at(bytes, off).ok_or(short(off + 4, bytes.len()));
    if array::<8>(bytes, header::MAGIC) != Some(MAGIC) {
        return Err(BlobError::BadMagic);
    }
    let (major, minor) = (rd16(header::MAJOR)?, rd16(header::MINOR)?);
    if major != FORMAT_MAJOR {
        return Err(BlobError::UnsupportedVersion { major, minor });
    }
    let declared = rd32(header::TOTAL_LEN)?;
    if declared as usize != bytes.len() {
        return Err(BlobError::LengthMismatch { declared, actual: bytes.len() });
    }
    if !bytes.len().is_multiple_of(ALIGN) {
        return Err(BlobError::BadHeaderField { offset: header::TOTAL_LEN });
    }
    let stored = rd32(header::CRC)?;
    let computed = format::blob_crc(bytes);
    if stored != computed {
        return Err(BlobError::CrcMismatch { stored, computed });
    }
    if rd16(header::HEADER_LEN)? as usize != HEADER_LEN {
        return Err(BlobError::BadHeaderField { offset: header::HEADER_LEN });
    }
    if rd32(header::FLAGS)? != 0 {
        return Err(BlobError::BadHeaderField { offset: header::FLAGS });
    }
    if !all_zero(bytes, header::RESERVED, HEADER_LEN - header::RESERVED) {
        return Err(BlobError::BadHeaderField { offset: header::RESERVED });
    }
    let count = rd16(header::SECTION_COUNT)? as usize;
    if count > format::MAX_SECTIONS {
        return Err(BlobError::BadSection { index: count, fault: SectionFault::TooMany });
    }
    Ok(count)
}

/// Walks the section table. Sections must tile the blob: each starts exactly at the previous
/// end rounded up to 16, padding is zero, and the last one ends (rounded) at the blob end.
fn locate_sections(bytes: &[u8], count: usize) -> Result<Sections<'_>, BlobError> {
    let table_end = HEADER_LEN + count * SECTION_ENTRY_LEN;
    if bytes.len() < table_end {
        return Err(short(table_end, bytes.len()));
    }
    let mut found: [Option<&[u8]>; 5] = [None; 5];
    let mut cursor = align_up(table_end);
    if !all_zero(bytes, table_end, cursor - table_end) {
        return Err(BlobError::BadHeaderField { offset: table_end });
    }
    for index in 0..count {
        let bad = |fault| BlobError::BadSection { index, fault };
        let base = HEADER_LEN + index * SECTION_ENTRY_LEN;
        let rd = |off| u32_at(bytes, base + off).ok_or(short(base + off + 4, bytes.len()));
        let (kind, offset, len, flags) =
            (rd(section::KIND)?, rd(section::OFFSET)? as usize, rd(section::LEN)? as usize, rd(section::FLAGS)?);
        if flags & !section::FLAG_REQUIRED != 0 {
            return Err(bad(SectionFault::BadFlags));
        }
        if offset != cursor {
            return Err(bad(SectionFault::Misplaced));
        }
        let body = slice(bytes, offset, len).ok_or(bad(SectionFault::OutOfBounds))?;
        let end = offset + len;
        let padded = align_up(end);
        if padded > bytes.len() {
            return Err(bad(SectionFault::OutOfBounds));
        }
        if !all_zero(bytes, end, padded - end) {
            return Err(bad(SectionFault::NonZeroPadding));
        }
        cursor = padded;
        match SectionKind::from_code(kind) {
            Some(k) => {
                let slot = &mut found[k as usize - 1];
                if slot.is_some() {
                    return Err(bad(SectionFault::Duplicate));
                }
                *slot = Some(body);
            }
            None if flags & section::FLAG_REQUIRED != 0 => {
                return Err(bad(SectionFault::UnknownRequired));
            }
            None => {} // unknown optional section: skipped
        }
    }
    if cursor != bytes.len() {
        return Err(BlobError::LengthMismatch { declared: cursor as u32, actual: bytes.len() });
    }
    let get = |k: SectionKind| found[k as usize - 1].ok_or(BlobError::MissingSection { kind: k });
    Ok(Sections {
        meta: get(SectionKind::Meta)?,
        tensors: get(SectionKind::Tensors)?,
        ops: get(SectionKind::Ops)?,
        plan: get(SectionKind::Plan)?,
        data: get(SectionKind::Data)?,
    })
}

/// Reads a table header (`u32` count + 12 reserved bytes) and checks the section length.
fn table(body: &[u8], kind: SectionKind, record: usize, max: usize) -> Result<(usize, &[u8]), BlobError> {
    let index = kind as usize;
    let wrong = BlobError::BadSection { index, fault: SectionFault::WrongLength };
    let count = u32_at(body, 0).ok_or(wrong)? as usize;
    if count > max || body.len() != TABLE_HEADER_LEN + count * record {
        return Err(wrong);
    }
    debug_assert!(body.len() >= TABLE_HEADER_LEN);
    Ok((count, body.get(TABLE_HEADER_LEN..).unwrap_or(&[])))
}

fn decode_meta<'a>(m: &'a [u8], n_tensors: usize) -> Result<Metadata<'a>, BlobError> {
    if m.len() != META_LEN {
        return Err(BlobError::BadSection { index: SectionKind::Meta as usize, fault: SectionFault::WrongLength });
    }
    let bad = |offset| BlobError::BadMeta { offset };
    let id = |off| match u16_at(m, off) {
        Some(t) if (t as usize) < n_tensors => Ok(t),
        _ => Err(bad(off)),
    };
    let (input_tensor, pose_tensor, logvar_tensor) =
        (id(meta::INPUT_TENSOR)?, id(meta::POSE_TENSOR)?, id(meta::LOGVAR_TENSOR)?);
    if input_tensor == pose_tensor || input_tensor == logvar_tensor || pose_tensor == logvar_tensor {
        return Err(bad(meta::POSE_TENSOR));
    }
    if u8_at(m, meta::LAYOUT) != Some(0) {
        return Err(bad(meta::LAYOUT));
    }
    let quat_order = match u8_at(m, meta::QUAT_ORDER) {
        Some(0) => QuatOrder::Xyzw,
        Some(1) => QuatOrder::Wxyz,
        _ => return Err(bad(meta::QUAT_ORDER)),
    };
    let dim = |off| u32_at(m, off).ok_or(bad(off));
    let input_hwc = [dim(meta::INPUT_H)?, dim(meta::INPUT_W)?, dim(meta::INPUT_C)?];
    let c = input_hwc[2] as usize;
    if !(1..=4).contains(&c) {
        return Err(bad(meta::INPUT_C));
    }
    if !all_zero(m, meta::RESERVED0, 4) {
        return Err(bad(meta::RESERVED0));
    }
    let mean: [f32; 4] = f32s_at(m, meta::MEAN).ok_or(bad(meta::MEAN))?;
    let std: [f32; 4] = f32s_at(m, meta::STD).ok_or(bad(meta::STD))?;
    for i in 0..4 {
        let used = i < c;
        if used && !(mean[i].is_finite() && std[i].is_finite() && std[i] > 0.0)
            || !used && (mean[i].to_bits() != 0 || std[i].to_bits() != 0)
        {
            return Err(bad(meta::MEAN + 4 * i));
        }
    }
    let t_scale: [f32; 3] = f32s_at(m, meta::T_SCALE).ok_or(bad(meta::T_SCALE))?;
    let t_offset: [f32; 3] = f32s_at(m, meta::T_OFFSET).ok_or(bad(meta::T_OFFSET))?;
    if !t_scale.iter().chain(&t_offset).all(|v| v.is_finite()) {
        return Err(bad(meta::T_SCALE));
    }
    let calibration: [f32; 4] = f32s_at(m, meta::CALIBRATION).ok_or(bad(meta::CALIBRATION))?;
    if !calibration.iter().all(|k| k.is_finite() && *k > 0.0) {
        return Err(bad(meta::CALIBRATION));
    }
    let name = slice(m, meta::SOURCE_NAME, meta::SOURCE_NAME_LEN).ok_or(bad(meta::SOURCE_NAME))?;
    let name_len = name.iter().position(|&b| b == 0).unwrap_or(name.len());
    let (text, pad) = name.split_at(name_len);
    if pad.iter().any(|&b| b != 0) {
        return Err(bad(meta::SOURCE_NAME));
    }
    let source_name = core::str::from_utf8(text).map_err(|_| bad(meta::SOURCE_NAME))?;
    let source_hash = array::<32>(m, meta::SOURCE_HASH).ok_or(bad(meta::SOURCE_HASH))?;
    if !all_zero(m, meta::RESERVED1, META_LEN - meta::RESERVED1) {
        return Err(bad(meta::RESERVED1));
    }
    Ok(Metadata {
        input_hwc,
        mean,
        std,
        t_scale,
        t_offset,
        quat_order,
        calibration,
        source_name,
        source_hash,
        input_tensor,
        pose_tensor,
        logvar_tensor,
    })
}

impl<'a> Model<'a> {
    /// Parses and validates a blob. The bytes must start on a 16-byte boundary (see
    /// [`super::AlignedBlob`]). Every check the format defines runs here, once; a returned model
    /// can be run by [`crate::model::run`] without any further failure except caller errors.
    pub fn parse(bytes: &'a [u8]) -> Result<Model<'a>, BlobError> {
        let count = check_header(bytes)?;
        let s = locate_sections(bytes, count)?;
        let (n_tensors, tensors) = table(s.tensors, SectionKind::Tensors, TENSOR_LEN, format::MAX_TENSORS)?;
        let (n_ops, ops) = table(s.ops, SectionKind::Ops, OP_LEN, format::MAX_OPS)?;
        if n_ops == 0 {
            return Err(BlobError::BadSection { index: SectionKind::Ops as usize, fault: SectionFault::WrongLength });
        }
        for (sect, kind) in [(s.tensors, SectionKind::Tensors), (s.ops, SectionKind::Ops)] {
            if !all_zero(sect, 4, TABLE_HEADER_LEN - 4) {
                return Err(BlobError::BadSection { index: kind as usize, fault: SectionFault::WrongLength });
            }
        }
        let meta = decode_meta(s.meta, n_tensors)?;
        let mut model = Model {
            bytes,
            meta,
            tensors,
            ops,
            plan: &[],
            data: s.data,
            n_tensors,
            n_ops,
            activation_bytes: 0,
            scratch_bytes: 0,
        };
        for index in 0..n_tensors {
            model.decode_tensor(index).map_err(|fault| BlobError::BadTensor { index, fault })?;
        }
        for index in 0..n_ops {
            let rec = model.op_bytes(index);
            record::decode(rec, n_tensors).map_err(|fault| BlobError::BadOp { index, fault })?;
        }
        let checked = plan_check::check(&model, s.plan)?;
        model.plan = checked.entries;
        model.activation_bytes = checked.activation_bytes;
        model.scratch_bytes = checked.scratch_bytes;
        bind::check_all(&model)?;
        Ok(model)
    }
}
