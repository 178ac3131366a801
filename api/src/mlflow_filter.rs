//! MLflow's run search filter (`runs/search`'s `filter`): clauses `entity.key op value` joined
//! by AND, as MLflow's own SearchUtils accepts them — `metrics.rmse < 5`,
//! ``metrics.`st_rmse/fold=all` <= 4.5``, `params.lstm.epochs = '5'`, `tags.x LIKE 'a%'`,
//! `attributes.status = 'FINISHED'`, `attributes.run_id IN ('1', '2')`.

use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq)]
pub enum Entity {
    Metric,
    Param,
    Tag,
    Attribute,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Number(f64),
    Text(String),
    List(Vec<String>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Clause {
    pub entity: Entity,
    pub key: String,
    pub op: String,
    pub value: Value,
}

/// What a clause is checked against: one run's latest metrics, params, tags and attributes.
pub struct RunView<'a> {
    pub metrics: &'a BTreeMap<String, f64>,
    pub params: &'a BTreeMap<String, String>,
    pub tags: &'a BTreeMap<String, String>,
    /// Text attributes (status, run_name, run_id, user_id) and numeric ones (start_time, end_time).
    pub text: &'a BTreeMap<&'static str, String>,
    pub numbers: &'a BTreeMap<&'static str, f64>,
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Word(String),
    Quoted(String),
    Backticked(String),
    Op(String),
    Open,
    Close,
    Comma,
}

/// A token as the filter had it, or the filter's end.
fn shown(t: &Option<Token>) -> String {
    match t {
        None => "the end of the filter".into(),
        Some(Token::Word(w) | Token::Op(w)) => format!("`{w}`"),
        Some(Token::Quoted(q)) => format!("'{q}'"),
        Some(Token::Backticked(b)) => format!("`{b}`"),
        Some(Token::Open) => "`(`".into(),
        Some(Token::Close) => "`)`".into(),
        Some(Token::Comma) => "`,`".into(),
    }
}

impl std::fmt::Display for Value {
    /// As the filter writes it: a number, or a quoted string.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Number(n) => write!(f, "{n}"),
            Value::Text(t) => write!(f, "'{t}'"),
            Value::List(items) => {
                let quoted: Vec<String> = items.iter().map(|i| format!("'{i}'")).collect();
                write!(f, "({})", quoted.join(", "))
            }
        }
    }
}

fn tokens(s: &str) -> Result<Vec<Token>, String> {
    let mut out = Vec::new();
    let chars: Vec<char> = s.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        match c {
            ' ' | '\t' | '\n' | '\r' => i += 1,
            '(' | ')' | ',' => {
                out.push(match c {
                    '(' => Token::Open,
                    ')' => Token::Close,
                    _ => Token::Comma,
                });
                i += 1;
            }
            '\'' | '"' | '`' => {
                let end = chars[i + 1..]
                    .iter()
                    .position(|&x| x == c)
                    .ok_or_else(|| format!("unclosed {c} at character {}", i + 1))?;
                let text: String = chars[i + 1..i + 1 + end].iter().collect();
                out.push(if c == '`' {
                    Token::Backticked(text)
                } else {
                    Token::Quoted(text)
                });
                i += end + 2;
            }
            '!' | '<' | '>' | '=' => {
                let two: String = chars[i..(i + 2).min(chars.len())].iter().collect();
                let op = if ["!=", "<=", ">="].contains(&two.as_str()) {
                    two
                } else {
                    c.to_string()
                };
                if op == "!" {
                    return Err(format!("`!` at character {} must be `!=`", i + 1));
                }
                i += op.len();
                out.push(Token::Op(op));
            }
            _ => {
                let start = i;
                while i < chars.len() && !" \t\n\r()',\"`!<>=".contains(chars[i]) {
                    i += 1;
                }
                out.push(Token::Word(chars[start..i].iter().collect()));
            }
        }
    }
    Ok(out)
}

fn entity(word: &str) -> Result<Entity, String> {
    Ok(match word.to_ascii_lowercase().as_str() {
        "metric" | "metrics" => Entity::Metric,
        "param" | "params" | "parameter" | "parameters" => Entity::Param,
        "tag" | "tags" => Entity::Tag,
        "attribute" | "attributes" | "attr" | "run" => Entity::Attribute,
        other => {
            return Err(format!(
                "`{other}` is not an entity: use metrics., params., tags. or attributes."
            ))
        }
    })
}

/// The attributes one search knows; experiments/search also takes them without `attributes.`
/// (`name LIKE 'quick%'`), as MLflow does.
pub struct Vocabulary {
    numeric: &'static [&'static str],
    text: &'static [&'static str],
    bare: bool,
}

pub const RUNS: Vocabulary = Vocabulary {
    numeric: &["start_time", "end_time"],
    text: &["status", "run_name", "run_id", "user_id"],
    bare: false,
};

pub const EXPERIMENTS: Vocabulary = Vocabulary {
    numeric: &["creation_time", "last_update_time"],
    text: &["name"],
    bare: true,
};

pub const MODEL_VERSIONS: Vocabulary = Vocabulary {
    numeric: &["version_number", "creation_timestamp", "last_updated_timestamp"],
    text: &["name", "run_id", "source", "status"],
    bare: true,
};

/// Parses a runs/search filter; the empty filter has no clauses.
pub fn parse(filter: &str) -> Result<Vec<Clause>, String> {
    parse_for(filter, &RUNS)
}

/// Parses a filter of the search that `vocabulary` describes.
pub fn parse_for(filter: &str, vocabulary: &Vocabulary) -> Result<Vec<Clause>, String> {
    let toks = tokens(filter)?;
    let mut clauses = Vec::new();
    let mut i = 0;
    let next = |i: &mut usize| -> Option<Token> {
        let t = toks.get(*i).cloned();
        *i += 1;
        t
    };
    while i < toks.len() {
        let (entity, key) = match next(&mut i) {
            Some(Token::Word(w)) => match w.split_once('.') {
                Some((e, "")) => match next(&mut i) {
                    Some(Token::Backticked(k) | Token::Quoted(k)) => (entity(e)?, k),
                    _ => return Err(format!("`{w}` must be followed by a key")),
                },
                Some((e, k)) => (entity(e)?, k.to_string()),
                None if vocabulary.bare
                    && (vocabulary.text.contains(&w.as_str())
                        || vocabulary.numeric.contains(&w.as_str())) =>
                {
                    (Entity::Attribute, w)
                }
                None => return Err(format!("`{w}` is not entity.key (e.g. metrics.rmse)")),
            },
            other => return Err(format!("expected entity.key, found {}", shown(&other))),
        };
        let op = match next(&mut i) {
            Some(Token::Op(o)) => o,
            Some(Token::Word(w)) if ["like", "ilike", "in"].contains(&w.to_ascii_lowercase().as_str()) => {
                w.to_ascii_uppercase()
            }
            Some(Token::Word(w)) if w.eq_ignore_ascii_case("not") => match next(&mut i) {
                Some(Token::Word(x)) if x.eq_ignore_ascii_case("in") => "NOT IN".into(),
                _ => return Err("NOT must be followed by IN".into()),
            },
            other => {
                return Err(format!(
                    "expected a comparison after {key}, found {}",
                    shown(&other)
                ))
            }
        };
        let value = match next(&mut i) {
            Some(Token::Quoted(s)) => Value::Text(s),
            Some(Token::Word(w)) => Value::Number(
                w.parse::<f64>()
                    .map_err(|_| format!("{key} {op} {w}: quote strings, e.g. '{w}'"))?,
            ),
            Some(Token::Open) => {
                let mut items = Vec::new();
                loop {
                    match next(&mut i) {
                        Some(Token::Quoted(s)) => items.push(s),
                        other => {
                            return Err(format!(
                                "an IN list holds quoted strings, found {}",
                                shown(&other)
                            ))
                        }
                    }
                    match next(&mut i) {
                        Some(Token::Comma) => continue,
                        Some(Token::Close) => break,
                        other => {
                            return Err(format!("expected , or ) in the IN list, found {}", shown(&other)))
                        }
                    }
                }
                Value::List(items)
            }
            other => {
                return Err(format!(
                    "expected a value after {key} {op}, found {}",
                    shown(&other)
                ))
            }
        };
        check(vocabulary, &entity, &key, &op, &value)?;
        clauses.push(Clause {
            entity,
            key,
            op,
            value,
        });
        match next(&mut i) {
            None => break,
            Some(Token::Word(w)) if w.eq_ignore_ascii_case("and") => {}
            Some(Token::Word(w)) if w.eq_ignore_ascii_case("or") => {
                return Err("OR is not supported by MLflow search: join clauses with AND".into())
            }
            other => return Err(format!("expected AND between clauses, found {}", shown(&other))),
        }
    }
    Ok(clauses)
}

fn check(vocabulary: &Vocabulary, entity: &Entity, key: &str, op: &str, value: &Value) -> Result<(), String> {
    let numeric_ops = ["=", "!=", "<", "<=", ">", ">="];
    let text_ops = ["=", "!=", "LIKE", "ILIKE"];
    let ok = match entity {
        Entity::Metric => numeric_ops.contains(&op) && matches!(value, Value::Number(_)),
        Entity::Param | Entity::Tag => text_ops.contains(&op) && matches!(value, Value::Text(_)),
        Entity::Attribute if vocabulary.numeric.contains(&key) => {
            numeric_ops.contains(&op) && matches!(value, Value::Number(_))
        }
        Entity::Attribute if vocabulary.text.contains(&key) => {
            (text_ops.contains(&op) && matches!(value, Value::Text(_)))
                || (["IN", "NOT IN"].contains(&op) && matches!(value, Value::List(_)))
        }
        Entity::Attribute => {
            return Err(format!(
                "attributes.{key} is not searchable: use {} or {}",
                vocabulary.text.join(", "),
                vocabulary.numeric.join(", ")
            ))
        }
    };
    if ok {
        Ok(())
    } else {
        Err(format!("{key} {op} {value}: metrics and times compare with = != < <= > >= and a number; params, tags and text attributes with = != LIKE ILIKE and a quoted string (IN for attribute lists)"))
    }
}

/// SQL LIKE: `%` any run of characters, `_` one character.
fn like(text: &str, pattern: &str, fold_case: bool) -> bool {
    let (t, p): (Vec<char>, Vec<char>) = if fold_case {
        (
            text.to_lowercase().chars().collect(),
            pattern.to_lowercase().chars().collect(),
        )
    } else {
        (text.chars().collect(), pattern.chars().collect())
    };
    // matched[j]: the first i characters of the text match the first j of the pattern.
    let mut matched = vec![false; p.len() + 1];
    matched[0] = true;
    for j in 1..=p.len() {
        matched[j] = matched[j - 1] && p[j - 1] == '%';
    }
    for &c in &t {
        let mut row = vec![false; p.len() + 1];
        for j in 1..=p.len() {
            row[j] = match p[j - 1] {
                '%' => row[j - 1] || matched[j],
                '_' => matched[j - 1],
                x => matched[j - 1] && x == c,
            };
        }
        matched = row;
    }
    matched[p.len()]
}

fn compare_numbers(a: f64, op: &str, b: f64) -> bool {
    match op {
        "=" => a == b,
        "!=" => a != b,
        "<" => a < b,
        "<=" => a <= b,
        ">" => a > b,
        _ => a >= b,
    }
}

fn compare_text(a: &str, op: &str, value: &Value) -> bool {
    match (op, value) {
        ("=", Value::Text(b)) => a == b,
        ("!=", Value::Text(b)) => a != b,
        ("LIKE", Value::Text(b)) => like(a, b, false),
        ("ILIKE", Value::Text(b)) => like(a, b, true),
        ("IN", Value::List(l)) => l.iter().any(|x| x == a),
        ("NOT IN", Value::List(l)) => !l.iter().any(|x| x == a),
        _ => false,
    }
}

/// Whether a run satisfies every clause; a run without the key never matches (as in MLflow).
pub fn matches(clauses: &[Clause], run: &RunView) -> bool {
    clauses.iter().all(|c| match (&c.entity, &c.value) {
        (Entity::Metric, Value::Number(b)) => run
            .metrics
            .get(&c.key)
            .is_some_and(|a| compare_numbers(*a, &c.op, *b)),
        (Entity::Param, v) => run.params.get(&c.key).is_some_and(|a| compare_text(a, &c.op, v)),
        (Entity::Tag, v) => run.tags.get(&c.key).is_some_and(|a| compare_text(a, &c.op, v)),
        (Entity::Attribute, Value::Number(b)) => run
            .numbers
            .get(c.key.as_str())
            .is_some_and(|a| compare_numbers(*a, &c.op, *b)),
        (Entity::Attribute, v) => run
            .text
            .get(c.key.as_str())
            .is_some_and(|a| compare_text(a, &c.op, v)),
        _ => false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_mlflow_filters() {
        let c = parse(
            "metrics.rmse < 5 and params.`lstm.epochs` = '5' AND attributes.status IN ('FINISHED', 'FAILED')",
        )
        .unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(
            (c[0].key.as_str(), c[0].op.as_str(), &c[0].value),
            ("rmse", "<", &Value::Number(5.0))
        );
        assert_eq!(
            (c[1].entity.clone(), c[1].key.as_str()),
            (Entity::Param, "lstm.epochs")
        );
        assert_eq!(c[2].value, Value::List(vec!["FINISHED".into(), "FAILED".into()]));
        let dotted = parse("params.lstm.epochs != \"2\"").unwrap();
        assert_eq!(dotted[0].key, "lstm.epochs");
        let quoted = parse("metrics.\"st_rmse/fold=all\" >= -1.5e0").unwrap();
        assert_eq!(
            (quoted[0].key.as_str(), &quoted[0].value),
            ("st_rmse/fold=all", &Value::Number(-1.5))
        );
        assert_eq!(parse("").unwrap(), vec![]);
        for bad in [
            "rmse < 5",
            "metrics.rmse < five",
            "metrics.rmse LIKE 'a'",
            "params.x > 3",
            "metrics.a < 1 OR metrics.b < 2",
            "metrics.a < 1 metrics.b < 2",
            "attributes.colour = 'red'",
            "tags.x = 'unclosed",
        ] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn matches_like_mlflow() {
        let metrics = BTreeMap::from([("rmse".to_string(), 4.0)]);
        let params = BTreeMap::from([("lstm.device".to_string(), "cpu".to_string())]);
        let tags = BTreeMap::from([("mlflow.runName".to_string(), "quick-3".to_string())]);
        let text = BTreeMap::from([("status", "FINISHED".to_string()), ("run_id", "3".to_string())]);
        let numbers = BTreeMap::from([("start_time", 1000.0)]);
        let run = RunView {
            metrics: &metrics,
            params: &params,
            tags: &tags,
            text: &text,
            numbers: &numbers,
        };
        let is = |f: &str| matches(&parse(f).unwrap(), &run);
        assert!(is("metrics.rmse < 5 AND metrics.rmse >= 4"));
        assert!(!is("metrics.rmse > 4"));
        assert!(
            !is("metrics.missing < 100"),
            "a run without the metric does not match"
        );
        assert!(is("params.`lstm.device` = 'cpu'") && !is("params.lstm.device != 'cpu'"));
        assert!(is("tags.mlflow.runName LIKE 'quick-%'") && is("tags.mlflow.runName ILIKE 'QUICK-_'"));
        assert!(!is("tags.mlflow.runName LIKE 'QUICK%'"));
        assert!(is("attributes.run_id IN ('1', '3')") && is("attributes.status NOT IN ('FAILED')"));
        assert!(is("attributes.start_time > 999"));
    }

    #[test]
    fn experiment_filters_take_bare_attributes() {
        let c = parse_for(
            "name LIKE 'quick%' AND creation_time > 5 AND tags.`dyad.runs` = '2'",
            &EXPERIMENTS,
        )
        .unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(
            (c[0].entity.clone(), c[0].key.as_str()),
            (Entity::Attribute, "name")
        );
        assert!(parse_for("attributes.name = 'quick'", &EXPERIMENTS).is_ok());
        assert!(
            parse_for("name = 'quick'", &RUNS).is_err(),
            "runs/search needs the prefix"
        );
        assert!(parse_for("status = 'FINISHED'", &EXPERIMENTS).is_err());
        assert!(parse_for("metrics.rmse < 1 OR name = 'a'", &EXPERIMENTS).is_err());
    }
}
