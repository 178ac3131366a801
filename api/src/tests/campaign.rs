//! The API part of issue 19's fault campaign: seeded mutations of valid JSON bodies of every
//! endpoint that takes one (truncations, bit flips, wrong types, huge numbers, NaN and
//! infinities, missing and unknown keys, deep nesting), sent to the router in-process. What
//! must hold: no 500 (a panic in a handler is a 500 too, by the catch-panic layer), and every
//! 4xx in the API's error shape with a message that says where: the field, or the line and
//! column of the body. `DYAD_API_MUTATIONS` sets the count (default 10,000 on SQLite, a tenth
//! of it on PostgreSQL); `DYAD_API_SEED` the seed.

use super::*;
use dyad_mutate::{flip_bits, overwrite_bytes, truncate, Rng};
use std::collections::BTreeMap;

/// Stands for a raw token (NaN, 1e999, ...) in a value until the body is text.
const RAW: &str = "\u{1}raw\u{1}";

/// JSON pointers of every value in `v`.
fn pointers(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(o) => {
            for (k, x) in o {
                pointers(
                    x,
                    format!("{at}/{}", k.replace('~', "~0").replace('/', "~1")),
                    out,
                );
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                pointers(x, format!("{at}/{i}"), out);
            }
        }
        _ => {}
    }
    out.push(at);
}

/// Values of the wrong type, or at the edges of the right one.
fn odd_value(rng: &mut Rng) -> (Value, Option<&'static str>) {
    const RAWS: [&str; 9] = [
        "NaN",
        "Infinity",
        "-Infinity",
        "1e999",
        "-1e999",
        "123456789012345678901234567890",
        "-9223372036854775809",
        "18446744073709551616",
        "1e-400",
    ];
    match rng.below(12) {
        0 => (json!("text"), None),
        1 => (json!(i64::MAX), None),
        2 => (json!(i64::MIN), None),
        3 => (json!(-1), None),
        4 => (json!(0), None),
        5 => (json!(1.5e308), None),
        6 => (json!(true), None),
        7 => (Value::Null, None),
        8 => (json!([]), None),
        9 => (json!({}), None),
        10 => (json!("x".repeat(1 + rng.below(5000))), None),
        _ => (json!(RAW), Some(RAWS[rng.below(RAWS.len())])),
    }
}

/// One mutation of `valid` (a JSON body) and what was done, for the report.
fn mutate(rng: &mut Rng, valid: &Value) -> (&'static str, Vec<u8>) {
    let text = valid.to_string().into_bytes();
    let mut v = valid.clone();
    let mut ps = Vec::new();
    pointers(&v, String::new(), &mut ps);
    let pick = ps[rng.below(ps.len())].clone();
    match rng.below(9) {
        0 => ("truncated", truncate(rng, &text)),
        1 => ("bit flip", flip_bits(rng, &text, 1)),
        2 => ("random bytes", overwrite_bytes(rng, &text)),
        3..=5 => {
            let (odd, raw) = odd_value(rng);
            if pick.is_empty() {
                v = odd;
            } else if let Some(slot) = v.pointer_mut(&pick) {
                *slot = odd;
            }
            let mut body = v.to_string();
            if let Some(raw) = raw {
                body = body.replace(&json!(RAW).to_string(), raw);
            }
            (
                if raw.is_some() {
                    "NaN, infinity or huge number"
                } else {
                    "wrong type or edge value"
                },
                body.into_bytes(),
            )
        }
        6 => {
            // A key taken out.
            let (parent, key) = pick.rsplit_once('/').unwrap_or(("", ""));
            if let Some(Value::Object(o)) = v.pointer_mut(parent) {
                o.remove(&key.replace("~1", "/").replace("~0", "~"));
            }
            ("missing key", v.to_string().into_bytes())
        }
        7 => {
            // A key no endpoint knows, in the object `pick` names (or the body).
            let target = match v.pointer_mut(&pick) {
                Some(Value::Object(o)) => Some(o),
                _ => v.as_object_mut(),
            };
            if let Some(o) = target {
                o.insert("surprise".into(), json!(1));
            }
            ("unknown key", v.to_string().into_bytes())
        }
        _ => {
            let depth = 1 + rng.below(300);
            let nested = format!("{}1{}", "[".repeat(depth), "]".repeat(depth));
            let body = if pick.is_empty() {
                nested
            } else {
                if let Some(slot) = v.pointer_mut(&pick) {
                    *slot = json!(RAW);
                }
                v.to_string().replace(&json!(RAW).to_string(), &nested)
            };
            ("deep nesting", body.into_bytes())
        }
    }
}

/// Whether a refusal's message says where: a field (one of `fields`, or a quoted or
/// backticked name), or a place in the body.
fn names_where(message: &str, fields: &[&str]) -> bool {
    let places = ["line ", "column", "index", "position", "character", "byte"];
    places.iter().any(|p| message.contains(p))
        || fields.iter().any(|f| message.contains(f))
        || message.contains('`')
        || message.contains('"')
}

struct Endpoint {
    method: &'static str,
    uri: String,
    body: Value,
    fields: &'static [&'static str],
}

fn endpoints(f: &Fixture, experiment_id: &str) -> Vec<Endpoint> {
    vec![
        Endpoint {
            method: "POST",
            uri: "/api/v1/runs".into(),
            body: json!({"experiment": "tiny", "overrides": {"sync.rate_hz": 250, "dataset.simulate.dyads": 3, "windows.shift": 25}}),
            fields: &[
                "experiment",
                "overrides",
                "toml",
                "dataset",
                "sync",
                "windows",
                "name",
            ],
        },
        Endpoint {
            method: "POST",
            uri: "/api/v1/runs".into(),
            body: json!({"toml": TINY}),
            fields: &[
                "experiment",
                "overrides",
                "toml",
                "dataset",
                "sync",
                "ingest",
                "name",
            ],
        },
        Endpoint {
            method: "POST",
            uri: "/api/v1/models".into(),
            body: json!({"name": "st", "run": f.run_a}),
            fields: &["name", "run"],
        },
        Endpoint {
            method: "PUT",
            uri: "/api/v1/models/st/aliases/robot".into(),
            body: json!({"version": 1}),
            fields: &["version", "model", "alias"],
        },
        Endpoint {
            method: "POST",
            uri: "/api/2.0/mlflow/runs/search".into(),
            body: json!({
                "experiment_ids": [experiment_id],
                "filter": "metrics.position_rmse_deg < 2.5 AND params.`lstm_PT1.epochs` = '5' AND attributes.status IN ('FINISHED')",
                "order_by": ["metrics.position_rmse_deg DESC", "attributes.start_time"],
                "max_results": 10,
                "page_token": "0",
                "run_view_type": "ACTIVE_ONLY",
            }),
            fields: &[
                "experiment_ids",
                "filter",
                "order_by",
                "max_results",
                "page_token",
                "run_view_type",
            ],
        },
        Endpoint {
            method: "POST",
            uri: "/api/2.0/mlflow/experiments/search".into(),
            body: json!({"max_results": 10, "filter": "name LIKE 's%' AND creation_time > 0", "page_token": "0", "view_type": "ACTIVE_ONLY"}),
            fields: &["max_results", "filter", "page_token", "view_type", "order_by"],
        },
    ]
}

fn env_number(name: &str) -> Option<u64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

pub(super) fn mutated_json_bodies_never_get_a_500_and_refusals_say_where(b: &Backend) {
    let f = fixture(b);
    let seed = env_number("DYAD_API_SEED").unwrap_or(19);
    let count = env_number("DYAD_API_MUTATIONS").unwrap_or(match b {
        Backend::Sqlite => 10_000,
        Backend::Postgres(_) => 1_000,
    }) as usize;
    let experiment_id = f.state.store.experiment_names().unwrap()[0].id.to_string();
    let endpoints = endpoints(&f, &experiment_id);
    let mut rng = Rng::new(seed);
    // (endpoint, mutation) → statuses seen.
    let mut seen: BTreeMap<(String, &'static str), BTreeMap<u16, usize>> = BTreeMap::new();
    let mut misses: Vec<String> = Vec::new();
    // One refusal's message per row, to show what "says where" looks like.
    let mut example: BTreeMap<(String, &'static str), String> = BTreeMap::new();
    block(async {
        // Each valid body is valid first (the mutations start from an accepted request).
        for e in &endpoints {
            let ok = call(&f.app, e.method, &e.uri, Some(TOKEN), json_body(e.body.clone())).await;
            assert!(ok.status.is_success(), "{} {}: {}", e.method, e.uri, ok.text());
        }
        for _ in 0..count {
            let e = &endpoints[rng.below(endpoints.len())];
            let (what, body) = mutate(&mut rng, &e.body);
            let reply = call(
                &f.app,
                e.method,
                &e.uri,
                Some(TOKEN),
                Some(("application/json", body.clone())),
            )
            .await;
            *seen
                .entry((format!("{} {}", e.method, e.uri), what))
                .or_default()
                .entry(reply.status.as_u16())
                .or_default() += 1;
            let shown = || String::from_utf8_lossy(&body[..body.len().min(300)]).into_owned();
            if reply.status.is_server_error() {
                misses.push(format!(
                    "{} {} ({what}) got {}: {} for {}",
                    e.method,
                    e.uri,
                    reply.status,
                    reply.text(),
                    shown()
                ));
            } else if reply.status.is_client_error() {
                let v: Value = serde_json::from_slice(&reply.body).unwrap_or(Value::Null);
                let message = v["message"].as_str().unwrap_or("");
                example
                    .entry((format!("{} {}", e.method, e.uri), what))
                    .or_insert_with(|| message.chars().take(90).collect());
                if v["error_code"].as_str().is_none() || !names_where(message, e.fields) {
                    misses.push(format!(
                        "{} {} ({what}) got {} without saying where: {} for {}",
                        e.method,
                        e.uri,
                        reply.status,
                        reply.text(),
                        shown()
                    ));
                }
            }
        }
    });
    eprintln!("| endpoint | mutation | what must hold | what held | a refusal |");
    eprintln!("|---|---|---|---|---|");
    for (row, statuses) in &seen {
        let held: Vec<String> = statuses.iter().map(|(s, n)| format!("{n} × {s}")).collect();
        eprintln!(
            "| {} | {} | no 500; each 4xx says where | {} | {} |",
            row.0,
            row.1,
            held.join(", "),
            example.get(row).map_or("", String::as_str).replace('|', "\\|")
        );
    }
    let total: usize = seen.values().flat_map(|s| s.values()).sum();
    eprintln!(
        "{} mutated bodies (seed {seed}, {}): {} misses",
        total,
        b.name(),
        misses.len()
    );
    assert_eq!(total, count);
    assert!(
        misses.is_empty(),
        "{} of {count} mutated requests broke the rules; the first ones:\n{}",
        misses.len(),
        misses.iter().take(10).cloned().collect::<Vec<_>>().join("\n")
    );
}
