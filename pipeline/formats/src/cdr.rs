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
