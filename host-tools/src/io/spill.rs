//! Fixed-size records that stay in memory up to a bound and beyond it go to an anonymous temporary
//! file (in the system's temporary directory, deleted when dropped), so a command's memory does not
//! grow with its input. `eval` keeps its per-estimate errors here for the medians.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Seek, SeekFrom, Write};

/// Records kept in memory before spilling (64 Ki records: 4 MiB for 8 values per record).
pub const IN_MEMORY_RECORDS: usize = 64 * 1024;

/// A sequence of `[f64; W]` records, appended then scanned (any number of times).
#[derive(Debug)]
pub struct Spill<const W: usize> {
    memory: Vec<[f64; W]>,
    file: Option<BufWriter<File>>,
    len: usize,
    limit: usize,
}

impl<const W: usize> Default for Spill<W> {
    fn default() -> Self {
        Spill::with_limit(IN_MEMORY_RECORDS)
    }
}

impl<const W: usize> Spill<W> {
    /// A store that spills after `limit` records.
    pub fn with_limit(limit: usize) -> Self {
        Spill { memory: Vec::new(), file: None, len: 0, limit }
    }

    /// Records appended.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was appended.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends a record.
    pub fn push(&mut self, record: [f64; W]) -> io::Result<()> {
        self.len += 1;
        if self.file.is_none() && self.memory.len() < self.limit {
            self.memory.push(record);
            return Ok(());
        }
        let file = match &mut self.file {
            Some(f) => f,
            None => {
                let mut w = BufWriter::new(tempfile::tempfile()?);
                for r in self.memory.drain(..) {
                    write_record(&mut w, &r)?;
                }
                self.memory = Vec::new();
                self.file.insert(w)
            }
        };
        write_record(file, &record)
    }

    /// Calls `visit` with every record, in order.
    pub fn scan(&mut self, mut visit: impl FnMut(&[f64; W])) -> io::Result<()> {
        let Some(w) = &mut self.file else {
            self.memory.iter().for_each(visit);
            return Ok(());
        };
        w.flush()?;
        let mut f: &File = w.get_ref();
        f.seek(SeekFrom::Start(0))?;
        let mut r = BufReader::with_capacity(1 << 16, f);
        let mut buf = vec![0u8; 8 * W];
        for _ in 0..self.len {
            r.read_exact(&mut buf)?;
            let record: [f64; W] = core::array::from_fn(|i| {
                let b = &buf[8 * i..8 * i + 8];
                f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
            });
            visit(&record);
        }
        f.seek(SeekFrom::End(0))?;
        Ok(())
    }
}

fn write_record<const W: usize>(w: &mut impl Write, r: &[f64; W]) -> io::Result<()> {
    for v in r {
        w.write_all(&v.to_le_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spills_and_scans_in_order() {
        let mut s = Spill::<2>::with_limit(3);
        for i in 0..10 {
            s.push([i as f64, -(i as f64)]).unwrap();
        }
        assert_eq!(s.len(), 10);
        for _ in 0..2 {
            let mut seen = Vec::new();
            s.scan(|r| seen.push(*r)).unwrap();
            assert_eq!(seen, (0..10).map(|i| [i as f64, -(i as f64)]).collect::<Vec<_>>());
        }
    }
}
