//! Where `dyad serve`'s bearer tokens come from: the `[tokens]` table of its config file and
//! the `DYAD_API_TOKEN` variable, each checked for length with the fix named.

use crate::state::Tokens;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    #[serde(default)]
    tokens: BTreeMap<String, String>,
}

/// A shorter token is guessable; the check names the fix.
const MIN_TOKEN_CHARS: usize = 16;

/// The tokens of the config file and the `DYAD_API_TOKEN` value, if any; `Err` names the file,
/// the entry and the fix.
pub fn tokens_from(config: Option<&Path>, env_token: Option<String>) -> Result<Tokens, String> {
    let mut entries = Vec::new();
    if let Some(path) = config {
        let text = std::fs::read_to_string(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
        let file: ConfigFile =
            toml::from_str(&text).map_err(|e| format!("parsing {}: {e}", path.display()))?;
        entries.extend(
            file.tokens
                .into_iter()
                .map(|(name, token)| (format!("{} [tokens] {name}", path.display()), name, token)),
        );
    }
    if let Some(token) = env_token {
        entries.push(("DYAD_API_TOKEN".into(), "DYAD_API_TOKEN".into(), token));
    }
    entries
        .into_iter()
        .map(|(source, name, token)| {
            let token = token.trim().to_string();
            let chars = token.chars().count();
            if chars < MIN_TOKEN_CHARS {
                return Err(format!(
                    "{source}: the token has {chars} characters; use {MIN_TOKEN_CHARS} or more (e.g. `openssl rand -hex 32`)"
                ));
            }
            Ok((name, token))
        })
        .collect::<Result<Vec<_>, String>>()
        .map(Tokens::new)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_come_from_the_config_file_and_the_environment() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("api.toml");
        std::fs::write(&config, "[tokens]\nalice = \"0123456789abcdef-alice\"\n").unwrap();
        let t = tokens_from(Some(&config), Some("0123456789abcdef-env".into())).unwrap();
        assert_eq!(t.name_of("0123456789abcdef-alice"), Some("alice"));
        assert_eq!(t.name_of("0123456789abcdef-env"), Some("DYAD_API_TOKEN"));
        assert_eq!(t.name_of("0123456789abcdef"), None);
        assert!(tokens_from(None, None).unwrap().is_empty());
        let short = tokens_from(None, Some("secret".into())).unwrap_err();
        assert!(
            short.contains("DYAD_API_TOKEN") && short.contains("16 or more"),
            "{short}"
        );
        std::fs::write(&config, "[tokens]\nbob = \"short\"\n").unwrap();
        let named = tokens_from(Some(&config), None).unwrap_err();
        assert!(named.contains("api.toml [tokens] bob"), "{named}");
        std::fs::write(&config, "tokenz = {}\n").unwrap();
        let typo = tokens_from(Some(&config), None).unwrap_err();
        assert!(typo.contains("tokenz"), "{typo}");
    }
}
