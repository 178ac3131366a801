//! Mutations of a text input's tokens: a field (a run of bytes between delimiters: commas,
//! spaces, `=`, brackets, quotes, line ends) or a number replaced by an odd token.

use crate::Rng;
use std::ops::Range;

/// Tokens that belong nowhere or at the edge: non-numbers in several spellings (CSV's `NaN`,
/// TOML's `nan`), infinities, out-of-range and negative numbers, nothing, text, other types.
pub const ODD_TOKENS: [&str; 22] = [
    "NaN",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "Infinity",
    "1e999",
    "-1e999",
    "1e-400",
    "123456789012345678901234567890",
    "-9223372036854775809",
    "18446744073709551616",
    "4294967296",
    "-1",
    "0",
    "",
    "text",
    "\"text\"",
    "true",
    "[]",
    "{}",
    "0x7fffffff",
];

/// What a number becomes: the odd tokens that are numbers, or nearly.
pub const NUMBER_EDGES: [&str; 15] = [
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e999",
    "-1e999",
    "1e-400",
    "123456789012345678901234567890",
    "-9223372036854775809",
    "18446744073709551616",
    "4294967296",
    "-1",
    "0",
    "0.5",
    "",
];

fn is_delimiter(b: u8) -> bool {
    b",;=:[]{}\"' \t\r\n".contains(&b)
}

/// The fields of `text`, in order.
pub fn fields(text: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &b) in text.iter().enumerate() {
        match (is_delimiter(b), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                out.push(s..i);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push(s..text.len());
    }
    out
}

/// The fields that read as numbers.
pub fn numbers(text: &[u8]) -> Vec<Range<usize>> {
    fields(text)
        .into_iter()
        .filter(|r| {
            std::str::from_utf8(&text[r.clone()]).is_ok_and(|s| s.parse::<f64>().is_ok_and(f64::is_finite))
        })
        .collect()
}

fn splice(text: &[u8], at: Range<usize>, with: &str) -> Vec<u8> {
    [&text[..at.start], with.as_bytes(), &text[at.end..]].concat()
}

/// A random field replaced by an odd token; an input without fields gets one appended.
pub fn replace_field(rng: &mut Rng, text: &[u8]) -> Vec<u8> {
    let token = *rng.pick(&ODD_TOKENS);
    let fields = fields(text);
    if fields.is_empty() {
        return splice(text, text.len()..text.len(), token);
    }
    splice(text, rng.pick(&fields).clone(), token)
}

/// A random number replaced by an edge value, negated, or scaled by a power of ten; an input
/// without numbers gets a field replaced instead.
pub fn replace_number(rng: &mut Rng, text: &[u8]) -> Vec<u8> {
    let numbers = numbers(text);
    if numbers.is_empty() {
        return replace_field(rng, text);
    }
    let at = rng.pick(&numbers).clone();
    let old = String::from_utf8_lossy(&text[at.clone()]).into_owned();
    let new = match rng.below(4) {
        0 => format!("-{old}"),
        1 => format!("{old}e{}", [-300, -9, 9, 300][rng.below(4)]),
        _ => rng.pick(&NUMBER_EDGES).to_string(),
    };
    splice(text, at, &new)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_and_numbers_are_found_between_delimiters() {
        let text = b"[lstm]\nepochs = 5\nname = \"q\"\n1.5,x,-2\n";
        let f: Vec<&[u8]> = fields(text).into_iter().map(|r| &text[r]).collect();
        assert_eq!(
            f,
            [&b"lstm"[..], b"epochs", b"5", b"name", b"q", b"1.5", b"x", b"-2"]
        );
        let n: Vec<&[u8]> = numbers(text).into_iter().map(|r| &text[r]).collect();
        assert_eq!(n, [&b"5"[..], b"1.5", b"-2"]);
    }

    #[test]
    fn replacements_change_one_token_only() {
        let text = b"a = 5\nb = \"x\"\n";
        let mut rng = Rng::new(4);
        for _ in 0..200 {
            let t = replace_number(&mut rng, text);
            assert!(t.starts_with(b"a = ") && t.ends_with(b"\nb = \"x\"\n"), "{t:?}");
            assert_ne!(t, text);
        }
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..500 {
            seen.insert(replace_field(&mut rng, b"x"));
        }
        assert_eq!(seen.len(), ODD_TOKENS.len());
        assert!(!replace_number(&mut rng, b"no numbers").is_empty());
    }
}
