//! Mutations that know nothing of the format: cuts, flipped bits, overwritten bytes, spans
//! taken out, repeated or put in, and little-endian length fields set to odd values.

use crate::Rng;

/// A little-endian unsigned length or count at `offset`, `width` bytes (1 to 8) wide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LengthField {
    pub offset: usize,
    pub width: usize,
}

/// The first `below(len)` bytes: a file cut anywhere, the empty file included.
pub fn truncate(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    valid[..rng.below(valid.len())].to_vec()
}

/// `flips` single bits flipped at random places.
pub fn flip_bits(rng: &mut Rng, valid: &[u8], flips: usize) -> Vec<u8> {
    let mut t = valid.to_vec();
    if t.is_empty() {
        return t;
    }
    for _ in 0..flips {
        let i = rng.below(t.len());
        t[i] ^= 1 << rng.below(8);
    }
    t
}

/// One to eight bytes overwritten with random ones.
pub fn overwrite_bytes(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    let mut t = valid.to_vec();
    if t.is_empty() {
        return t;
    }
    for _ in 0..1 + rng.below(8) {
        let i = rng.below(t.len());
        t[i] = rng.next_u64() as u8;
    }
    t
}

/// A span of up to a sixteenth of the input (at least 1 byte) at a random place.
fn span(rng: &mut Rng, len: usize) -> std::ops::Range<usize> {
    let n = 1 + rng.below((len / 16).max(1));
    let start = rng.below(len.saturating_sub(n) + 1);
    start..(start + n).min(len)
}

pub fn delete_span(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    let s = span(rng, valid.len());
    [&valid[..s.start], &valid[s.end..]].concat()
}

/// A span repeated right after itself.
pub fn duplicate_span(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    let s = span(rng, valid.len());
    [&valid[..s.end], &valid[s.clone()], &valid[s.end..]].concat()
}

/// Random bytes, or a copy of another span, put in at a random place.
pub fn insert_span(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    let at = rng.below(valid.len() + 1);
    let inserted: Vec<u8> = if rng.below(2) == 0 {
        (0..1 + rng.below(32)).map(|_| rng.next_u64() as u8).collect()
    } else {
        valid[span(rng, valid.len())].to_vec()
    };
    [&valid[..at], &inserted, &valid[at..]].concat()
}

/// One of `fields` set to 0, 1, one less or more, double, a huge or the largest value, or a
/// random one; a field that runs past the end is cut at the end.
pub fn set_length(rng: &mut Rng, valid: &[u8], fields: &[LengthField]) -> Vec<u8> {
    let mut t = valid.to_vec();
    let f = *rng.pick(fields);
    let width = f.width.clamp(1, 8);
    let end = (f.offset + width).min(t.len());
    let Some(slot) = t.get_mut(f.offset.min(end)..end) else {
        return t;
    };
    let mut le = [0u8; 8];
    le[..slot.len()].copy_from_slice(slot);
    let old = u64::from_le_bytes(le);
    let max = if width == 8 {
        u64::MAX
    } else {
        (1u64 << (8 * width)) - 1
    };
    let new = match rng.below(8) {
        0 => 0,
        1 => 1,
        2 => old.wrapping_sub(1),
        3 => old.wrapping_add(1),
        4 => old.wrapping_mul(2),
        5 => 1 << (8 * width - 1),
        6 => max,
        _ => rng.next_u64(),
    } & max;
    let n = slot.len();
    slot.copy_from_slice(&new.to_le_bytes()[..n]);
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_stay_inside_the_input_and_change_its_length() {
        let valid: Vec<u8> = (0..=255).collect();
        let mut rng = Rng::new(11);
        for _ in 0..1000 {
            assert!(truncate(&mut rng, &valid).len() < valid.len());
            assert!(delete_span(&mut rng, &valid).len() < valid.len());
            assert!(duplicate_span(&mut rng, &valid).len() > valid.len());
            assert!(insert_span(&mut rng, &valid).len() > valid.len());
            assert_eq!(flip_bits(&mut rng, &valid, 3).len(), valid.len());
        }
    }

    #[test]
    fn a_length_field_is_rewritten_in_place_little_endian() {
        let valid = [0xAA, 5, 0, 0, 0, 0xBB];
        let field = [LengthField { offset: 1, width: 4 }];
        let mut rng = Rng::new(2);
        let mut values = std::collections::BTreeSet::new();
        for _ in 0..200 {
            let t = set_length(&mut rng, &valid, &field);
            assert_eq!((t.len(), t[0], t[5]), (6, 0xAA, 0xBB));
            values.insert(u32::from_le_bytes([t[1], t[2], t[3], t[4]]));
        }
        for v in [0, 1, 4, 6, 10, 1 << 31, u32::MAX] {
            assert!(values.contains(&v), "{v} never came up: {values:?}");
        }
        // A field cut by the end of the input.
        let t = set_length(&mut rng, &valid, &[LengthField { offset: 4, width: 8 }]);
        assert_eq!(t.len(), 6);
    }
}
