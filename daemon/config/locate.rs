//! Where in the file a key is written, for error messages that give a line.

use super::ConfigError;
use std::path::Path;

pub(super) fn toml_error(file: &Path, text: &str, key: &str, e: &toml::de::Error) -> ConfigError {
    let line = e.span().map(|s| line_at(text, s.start));
    // toml's message names the offending field for unknown keys; keep only its
    // first line (the rest is a source excerpt we already locate by line).
    let reason = e.message().lines().next().unwrap_or("invalid").to_string();
    ConfigError::Invalid {
        file: file.to_path_buf(),
        key: if key.is_empty() {
            "(document)".into()
        } else {
            key.to_string()
        },
        line,
        reason,
    }
}

/// `text` (the contents of `file`) deserialized as a `T`, an error naming
/// the file, the dotted key and its line: the configuration and a deck
/// file are read the same way.
pub(super) fn deserialize<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::parse(text).map_err(|e| toml_error(file, text, "", &e))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { String::new() } else { key };
        toml_error(file, text, &key, e.inner())
    })
}

fn line_at(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())]
        .bytes()
        .filter(|&b| b == b'\n')
        .count()
        + 1
}

/// The line on which a dotted key (`a.b[2].c`) is written, if the file writes it.
/// Falls back to the nearest enclosing table that is written.
pub(super) fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut segments = Vec::new();
    for part in key.split('.') {
        match part.split_once('[') {
            Some((name, rest)) => {
                segments.push((name.to_string(), None));
                for idx in rest.split('[') {
                    let idx = idx.trim_end_matches(']').parse::<usize>().ok()?;
                    segments.push((String::new(), Some(idx)));
                }
            }
            None => segments.push((part.to_string(), None)),
        }
    }
    let mut best = None;
    let mut value: Option<&toml::de::DeValue> = None;
    let mut table: Option<&toml::de::DeTable> = Some(doc.get_ref());
    for (name, idx) in segments {
        if let Some(i) = idx {
            let Some(toml::de::DeValue::Array(a)) = value else {
                break;
            };
            let Some(item) = a.get(i) else { break };
            best = Some(line_at(text, item.span().start));
            value = Some(item.get_ref());
            table = match item.get_ref() {
                toml::de::DeValue::Table(t) => Some(t),
                _ => None,
            };
        } else {
            let Some(t) = table else { break };
            let Some((k, v)) = t.get_key_value(name.as_str()) else {
                break;
            };
            best = Some(line_at(text, k.span().start));
            value = Some(v.get_ref());
            table = match v.get_ref() {
                toml::de::DeValue::Table(t) => Some(t),
                _ => None,
            };
        }
    }
    best
}
