//! The framing of an MCAP file, checked before the `mcap` crate reads it: every record's
//! length, a chunk's records and the records inside an uncompressed chunk must fit in what
//! holds them. The crate's stream reader sets no length limit on chunk contents, and a length
//! near 2^64 there overflows its arithmetic (a panic, or in a release build a wrong slice); a
//! refusal here also names the byte where the framing breaks.

/// Opcodes (MCAP spec) whose framing is walked.
const FOOTER: u8 = 0x02;
const CHUNK: u8 = 0x06;
const MAGIC_LEN: usize = 8;
/// Opcode (1) and length (8).
const RECORD_HEADER: usize = 9;

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        b.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        b.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}

/// Where the framing of `bytes` (a whole MCAP file) breaks, as a message naming the byte;
/// Ok when every length fits. What the lengths hold is left to the reader.
pub fn check_framing(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < MAGIC_LEN {
        return Ok(());
    }
    records(bytes, MAGIC_LEN, bytes.len(), true)
}

/// The records in `b[at..end]`; `top` stops at the footer (the end magic follows it).
fn records(b: &[u8], mut at: usize, end: usize, top: bool) -> Result<(), String> {
    while at < end {
        if end - at < RECORD_HEADER {
            if top {
                // A cut file: the reader names what is missing.
                return Ok(());
            }
            // In a chunk the reader would take the header from past the chunk's end.
            return Err(format!(
                "record at byte {at} has {} bytes for its {RECORD_HEADER}-byte header before the end of its chunk",
                end - at
            ));
        }
        let (op, len) = (b[at], u64_at(b, at + 1).expect("9 bytes are there"));
        let body = at + RECORD_HEADER;
        let body_end = usize::try_from(len)
            .ok()
            .and_then(|l| body.checked_add(l))
            .filter(|&e| e <= end)
            .ok_or_else(|| {
                format!(
                    "record at byte {at} (opcode 0x{op:02x}) is {len} bytes long, but only {} bytes follow its header",
                    end - body
                )
            })?;
        if op == CHUNK {
            chunk(b, at, body, body_end)?;
        }
        if top && op == FOOTER {
            return Ok(());
        }
        at = body_end;
    }
    Ok(())
}

/// A chunk's body: start and end time, uncompressed size (8 each), CRC (4), compression (a
/// string: length 4 and bytes), records' length (8), records.
fn chunk(b: &[u8], at: usize, body: usize, body_end: usize) -> Result<(), String> {
    let bad = |what: String| format!("chunk at byte {at}: {what}");
    let name_len = u32_at(b, body + 28)
        .filter(|_| body + 32 <= body_end)
        .ok_or_else(|| bad("too short for its header".into()))? as usize;
    let records_at = body + 32 + name_len;
    let records_len = u64_at(b, records_at)
        .filter(|_| records_at + 8 <= body_end)
        .ok_or_else(|| {
            bad(format!(
                "compression name of {name_len} bytes runs past the chunk"
            ))
        })?;
    let start = records_at + 8;
    let records_end = usize::try_from(records_len)
        .ok()
        .and_then(|l| start.checked_add(l))
        .filter(|&e| e <= body_end)
        .ok_or_else(|| {
            bad(format!(
                "its records are {records_len} bytes long, but the chunk holds {} after byte {start}",
                body_end - start
            ))
        })?;
    if name_len == 0 {
        records(b, start, records_end, false)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Magic, a chunk holding one 3-byte record (opcode 0x05) and `pad` bytes, a footer, magic.
    fn file(inner_len: u64, records_len: u64, pad: usize) -> Vec<u8> {
        let mut inner = vec![0x05];
        inner.extend(inner_len.to_le_bytes());
        inner.extend([1, 2, 3]);
        inner.extend(vec![0; pad]);
        let mut chunk = vec![0u8; 28];
        chunk.extend(0u32.to_le_bytes());
        chunk.extend(records_len.to_le_bytes());
        chunk.extend(&inner);
        let mut b = b"\x89MCAP0\r\n".to_vec();
        b.push(CHUNK);
        b.extend((chunk.len() as u64).to_le_bytes());
        b.extend(chunk);
        b.push(FOOTER);
        b.extend(20u64.to_le_bytes());
        b.extend([0; 20]);
        b.extend(b"\x89MCAP0\r\n");
        b
    }

    #[test]
    fn lengths_that_fit_pass_and_one_that_does_not_is_named_by_its_byte() {
        assert_eq!(check_framing(&file(3, 12, 0)), Ok(()));
        // A length near 2^64 inside the chunk: what overflowed the reader.
        let err = check_framing(&file(u64::MAX - 3, 12, 0)).unwrap_err();
        assert!(
            err.starts_with("record at byte 57 (opcode 0x05) is 18446744073709551612 bytes long"),
            "{err}"
        );
        let err = check_framing(&file(3, 13, 0)).unwrap_err();
        assert!(
            err.starts_with("chunk at byte 8: its records are 13 bytes long"),
            "{err}"
        );
        // Records that end in a piece of a record header.
        let err = check_framing(&file(3, 16, 4)).unwrap_err();
        assert!(
            err.starts_with("record at byte 69 has 4 bytes for its 9-byte header"),
            "{err}"
        );
        let mut cut = file(3, 12, 0);
        cut.truncate(40);
        assert!(check_framing(&cut)
            .unwrap_err()
            .contains("at byte 8 (opcode 0x06)"));
    }
}
