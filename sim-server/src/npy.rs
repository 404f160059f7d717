//! Streaming writer of NumPy `.npy` files (format 1.0) of u8 arrays. The sample count is not
//! known until an export ends, so the header is written with a fixed padded size and
//! rewritten with the final shape by [`NpyWriter::finish`].

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

/// Header bytes including magic and length field; a multiple of 64 as the format asks.
const HEADER_LEN: usize = 128;

pub struct NpyWriter {
    out: BufWriter<File>,
    /// Shape of one sample (the array is [count, ..sample_shape]).
    sample_shape: Vec<usize>,
    sample_len: usize,
    count: usize,
}

impl NpyWriter {
    pub fn create(path: &Path, sample_shape: &[usize]) -> std::io::Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 20, File::create(path)?);
        out.write_all(&header(0, sample_shape))?;
        Ok(Self {
            out,
            sample_shape: sample_shape.to_vec(),
            sample_len: sample_shape.iter().product(),
            count: 0,
        })
    }

    /// Appends one sample; it must hold exactly the product of the sample shape.
    pub fn push(&mut self, sample: &[u8]) -> std::io::Result<()> {
        if sample.len() != self.sample_len {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "sample of {} bytes, expected {}",
                    sample.len(),
                    self.sample_len
                ),
            ));
        }
        self.out.write_all(sample)?;
        self.count += 1;
        Ok(())
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// Rewrites the header with the final count and flushes.
    pub fn finish(mut self) -> std::io::Result<usize> {
        self.out.flush()?;
        let mut file = self.out.into_inner().map_err(|e| e.into_error())?;
        file.seek(SeekFrom::Start(0))?;
        file.write_all(&header(self.count, &self.sample_shape))?;
        file.sync_all()?;
        Ok(self.count)
    }
}

fn header(count: usize, sample_shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = std::iter::once(count)
        .chain(sample_shape.iter().copied())
        .map(|d| d.to_string())
        .collect();
    let mut dict = format!(
        "{{'descr': '|u1', 'fortran_order': False, 'shape': ({}), }}",
        dims.join(", ")
    );
    // magic (6) + version (2) + length (2) + dict padded with spaces and ending in '\n'.
    while dict.len() < HEADER_LEN - 10 - 1 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = Vec::with_capacity(HEADER_LEN);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_padded_and_rewritten() {
        let dir = std::env::temp_dir().join(format!("mate-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npy");
        let mut w = NpyWriter::create(&path, &[2, 3]).unwrap();
        w.push(&[1, 2, 3, 4, 5, 6]).unwrap();
        w.push(&[7, 8, 9, 10, 11, 12]).unwrap();
        assert!(w.push(&[1]).is_err());
        assert_eq!(w.finish().unwrap(), 2);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), HEADER_LEN + 12);
        assert_eq!(&bytes[..6], b"\x93NUMPY");
        let text = std::str::from_utf8(&bytes[10..HEADER_LEN]).unwrap();
        assert!(
            text.starts_with("{'descr': '|u1', 'fortran_order': False, 'shape': (2, 2, 3), }"),
            "{text}"
        );
        assert!(text.ends_with('\n'));
        assert_eq!(bytes[HEADER_LEN], 1);
        assert_eq!(bytes[HEADER_LEN + 11], 12);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
