//! A CDR (XCDR1, little-endian) encoder for ROS 2 messages: primitives are aligned to their
//! size relative to the end of the 4-byte encapsulation header, strings carry a length that
//! includes the terminating NUL, sequences a `u32` element count.

/// Little-endian plain CDR encapsulation header (`CDR_LE`).
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

#[derive(Debug, Default)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        CdrWriter { buf }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    pub fn string_seq(&mut self, items: &[&str]) {
        self.u32(items.len() as u32);
        for s in items {
            self.string(s);
        }
    }

    pub fn f64_seq(&mut self, items: &[f64]) {
        self.u32(items.len() as u32);
        self.f64_array(items);
    }

    /// A fixed-size array: no length prefix.
    pub fn f64_array(&mut self, items: &[f64]) {
        for &v in items {
            self.f64(v);
        }
    }

    pub fn u8_array(&mut self, items: &[u8]) {
        self.buf.extend_from_slice(items);
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aligns_relative_to_payload_start() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.0);
        w.string("ab");
        let bytes = w.finish();
        // header(4) + u8(1) + pad(7) + f64(8) + len(4) + "ab\0"(3)
        assert_eq!(bytes.len(), 4 + 1 + 7 + 8 + 4 + 3);
        assert_eq!(&bytes[12..20], &1.0f64.to_le_bytes());
        assert_eq!(&bytes[20..24], &3u32.to_le_bytes());
    }
}

/// Decoding errors name the byte offset in the payload.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CdrError {
    #[error("CDR payload ends at byte {at} while reading {what} (needs {need} more bytes)")]
    Truncated {
        at: usize,
        need: usize,
        what: &'static str,
    },
    #[error("CDR payload has encapsulation {found:02x?}, expected little-endian CDR 00 01 00 00")]
    Encapsulation { found: Vec<u8> },
    #[error("CDR string at byte {at} is not NUL-terminated UTF-8")]
    BadString { at: usize },
    #[error("CDR sequence at byte {at} claims {count} elements, more than the payload holds")]
    BadLength { at: usize, count: u32 },
}

/// Reads what [`CdrWriter`] writes.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        let header = buf.get(..4).ok_or(CdrError::Truncated {
            at: 0,
            need: 4,
            what: "encapsulation header",
        })?;
        if header[..2] != ENCAPSULATION_CDR_LE[..2] {
            return Err(CdrError::Encapsulation {
                found: header.to_vec(),
            });
        }
        Ok(CdrReader { buf, pos: 4 })
    }

    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.pos + n;
        let bytes = self.buf.get(self.pos..end).ok_or(CdrError::Truncated {
            at: self.pos,
            need: end.saturating_sub(self.buf.len()),
            what,
        })?;
        self.pos = end;
        Ok(bytes)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, "uint8")?[0])
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.align(4);
        Ok(i32::from_le_bytes(
            self.take(4, "int32")?.try_into().expect("4 bytes"),
        ))
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(
            self.take(4, "uint32")?.try_into().expect("4 bytes"),
        ))
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.align(8);
        Ok(f64::from_le_bytes(
            self.take(8, "float64")?.try_into().expect("8 bytes"),
        ))
    }

    pub fn string(&mut self) -> Result<String, CdrError> {
        let len = self.u32()? as usize;
        let at = self.pos;
        let bytes = self.take(len, "string")?;
        match bytes.split_last() {
            Some((0, text)) => String::from_utf8(text.to_vec()).map_err(|_| CdrError::BadString { at }),
            None => Ok(String::new()),
            _ => Err(CdrError::BadString { at }),
        }
    }

    fn count(&mut self, min_element_bytes: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let count = self.u32()?;
        if (count as usize).saturating_mul(min_element_bytes) > self.buf.len() - self.pos.min(self.buf.len())
        {
            return Err(CdrError::BadLength { at, count });
        }
        Ok(count as usize)
    }

    pub fn string_seq(&mut self) -> Result<Vec<String>, CdrError> {
        let n = self.count(4)?;
        (0..n).map(|_| self.string()).collect()
    }

    pub fn f64_seq(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.count(8)?;
        (0..n).map(|_| self.f64()).collect()
    }

    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    pub fn u8_array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        Ok(self.take(N, "uint8 array")?.try_into().expect("N bytes"))
    }
}

#[cfg(test)]
mod reader_tests {
    use super::*;

    #[test]
    fn reads_back_what_the_writer_wrote() {
        let mut w = CdrWriter::new();
        w.u8(3);
        w.f64(2.5);
        w.string("hip");
        w.f64_seq(&[1.0, -2.0]);
        w.string_seq(&["a", "bc"]);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 3);
        assert_eq!(r.f64().unwrap(), 2.5);
        assert_eq!(r.string().unwrap(), "hip");
        assert_eq!(r.f64_seq().unwrap(), vec![1.0, -2.0]);
        assert_eq!(r.string_seq().unwrap(), vec!["a", "bc"]);
        let cut = &bytes[..bytes.len() - 2];
        let mut r = CdrReader::new(cut).unwrap();
        r.u8().unwrap();
        r.f64().unwrap();
        r.string().unwrap();
        r.f64_seq().unwrap();
        assert!(matches!(r.string_seq(), Err(CdrError::Truncated { .. })));
    }
}
