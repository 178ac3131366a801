//! serde's type words ("expected usize", "integer `5`") said as a lab member would read them:
//! what was sent and what to send instead.

/// `message` (a serde or TOML error's description) in plain words; unchanged when it is not one
/// of serde's forms.
pub fn plain(message: &str) -> String {
    let m = message.trim();
    // A field path before serde's words (`overrides: invalid type: …`) stays as it is.
    let forms = [
        "invalid type: ",
        "invalid value: ",
        "unknown field ",
        "unknown variant ",
        "missing field ",
    ];
    if let Some(at) = forms.iter().filter_map(|f| m.find(f)).filter(|&i| i > 0).min() {
        return format!("{}{}", &m[..at], plain(&m[at..]));
    }
    for prefix in ["invalid type: ", "invalid value: "] {
        if let Some((got, expected)) = m.strip_prefix(prefix).and_then(|r| r.split_once(", expected ")) {
            return format!("{}: use {}", sent(got), wanted(expected));
        }
    }
    if let Some((field, expected)) = m
        .strip_prefix("unknown field ")
        .and_then(|r| r.split_once(", expected "))
    {
        return format!("{} is not a key here; use {}", one_of(field), one_of(expected));
    }
    if let Some((variant, expected)) = m
        .strip_prefix("unknown variant ")
        .and_then(|r| r.split_once(", expected "))
    {
        return format!("{}: use {}", one_of(variant), one_of(expected));
    }
    if m == "wanted string or table" {
        // toml's word for an enum given something else than one of its names.
        return "use one of its names, in quotes".into();
    }
    if let Some(field) = m.strip_prefix("missing field ") {
        return format!("{} is missing: add it", one_of(field));
    }
    m.to_string()
}

/// `string "two"` → `"two"`, ``integer `5` `` → `5`, `sequence` → `an array`.
fn sent(got: &str) -> String {
    for kind in ["string ", "integer ", "floating point ", "boolean ", "character "] {
        if let Some(v) = got.strip_prefix(kind) {
            return v.trim_matches('`').to_string();
        }
    }
    match got {
        "sequence" => "an array".into(),
        "map" => "a table".into(),
        other => other.into(),
    }
}

fn wanted(expected: &str) -> String {
    let e = expected.trim();
    match e {
        "usize" | "u64" | "u32" | "u16" | "u8" => "a whole number (0 or more)".into(),
        "i64" | "i32" | "i16" | "i8" | "isize" => "a whole number".into(),
        "f64" | "f32" => "a number".into(),
        "a boolean" => "true or false".into(),
        "a string" => "text in quotes".into(),
        "a sequence" => "an array, e.g. [1, 2]".into(),
        _ if e.starts_with("struct ") || e == "a map" => "a table".into(),
        _ if e.starts_with("one of ") => one_of(e),
        _ => e.into(),
    }
}

/// ``one of `a`, `b` `` → `one of a, b`; a lone `` `a` `` → `a`.
fn one_of(expected: &str) -> String {
    expected.replace('`', "")
}

#[cfg(test)]
mod tests {
    use super::plain;

    #[test]
    fn says_what_was_sent_and_what_to_send() {
        assert_eq!(
            plain("invalid type: string \"two\", expected usize"),
            "\"two\": use a whole number (0 or more)"
        );
        assert_eq!(
            plain("invalid value: integer `-1`, expected usize"),
            "-1: use a whole number (0 or more)"
        );
        assert_eq!(
            plain("invalid type: integer `5`, expected a string"),
            "5: use text in quotes"
        );
        assert_eq!(
            plain("invalid type: floating point `1.5`, expected i64"),
            "1.5: use a whole number"
        );
        assert_eq!(
            plain("unknown field `lsmt`, expected one of `name`, `dataset`"),
            "lsmt is not a key here; use one of name, dataset"
        );
        assert_eq!(
            plain("unknown variant `x`, expected `cpu` or `cuda`"),
            "x: use cpu or cuda"
        );
        assert_eq!(plain("missing field `dyads`"), "dyads is missing: add it");
        assert_eq!(plain("wanted string or table"), "use one of its names, in quotes");
        assert_eq!(plain("use 1 or more epochs"), "use 1 or more epochs");
        assert_eq!(
            plain("overrides: invalid type: integer `5`, expected a map"),
            "overrides: 5: use a table"
        );
    }
}
