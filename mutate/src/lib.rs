//! Seeded mutations of valid inputs, for the fault campaigns (issue 19): a splitmix64 [`Rng`]
//! that gives the same stream everywhere, byte mutations (truncate, flip bits, overwrite,
//! delete / duplicate / insert a span, set a length field) and token mutations (a field or a
//! number replaced by an odd token: NaN, infinities, huge or negative numbers, empty, text).
//! [`mutate`] picks one at random; each function can also be called alone. A dev-dependency
//! only: no product links it.

mod bytes;
mod rng;
mod text;

pub use bytes::{
    delete_span, duplicate_span, flip_bits, insert_span, overwrite_bytes, set_length, truncate, LengthField,
};
pub use rng::Rng;
pub use text::{fields, numbers, replace_field, replace_number, NUMBER_EDGES, ODD_TOKENS};

/// One mutated input and what was done to it (a row of a campaign's table).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mutation {
    pub kind: &'static str,
    pub bytes: Vec<u8>,
}

/// The kinds [`mutate`] chooses from, in its order.
pub const KINDS: [&str; 9] = [
    "truncated",
    "bit flips",
    "random bytes",
    "span deleted",
    "span duplicated",
    "span inserted",
    "field replaced",
    "number replaced",
    "length field",
];

/// One seeded mutation of `valid`. `lengths` are the input's length or count fields, if its
/// format has any (an MCAP record's length); without them that kind becomes a number change.
pub fn mutate(rng: &mut Rng, valid: &[u8], lengths: &[LengthField]) -> Mutation {
    let kind = KINDS[rng.below(KINDS.len())];
    let bytes = match kind {
        "truncated" => truncate(rng, valid),
        "bit flips" => {
            let flips = 1 + rng.below(4);
            flip_bits(rng, valid, flips)
        }
        "random bytes" => overwrite_bytes(rng, valid),
        "span deleted" => delete_span(rng, valid),
        "span duplicated" => duplicate_span(rng, valid),
        "span inserted" => insert_span(rng, valid),
        "field replaced" => replace_field(rng, valid),
        "length field" if !lengths.is_empty() => set_length(rng, valid, lengths),
        _ => replace_number(rng, valid),
    };
    let kind = if kind == "length field" && lengths.is_empty() {
        "number replaced"
    } else {
        kind
    };
    Mutation { kind, bytes }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_mutations_and_every_kind_comes_up() {
        let valid = b"time,a,b\n0.0,1.5,2\n0.003,1.6,3\n";
        let run = |seed| {
            let mut rng = Rng::new(seed);
            (0..500)
                .map(|_| mutate(&mut rng, valid, &[LengthField { offset: 0, width: 2 }]))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        let seen: std::collections::BTreeSet<&str> = run(7).iter().map(|m| m.kind).collect();
        assert_eq!(seen.len(), KINDS.len(), "{seen:?}");
        assert!(run(7).iter().any(|m| m.bytes.as_slice() != valid));
    }

    #[test]
    fn an_input_without_length_fields_gets_number_changes_instead() {
        let mut rng = Rng::new(1);
        for _ in 0..300 {
            assert_ne!(mutate(&mut rng, b"a = 1\n", &[]).kind, "length field");
        }
    }

    #[test]
    fn empty_input_is_mutated_without_panicking() {
        let mut rng = Rng::new(3);
        for _ in 0..300 {
            let _ = mutate(&mut rng, b"", &[]);
        }
    }
}
