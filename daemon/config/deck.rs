//! `[bridge] deck`: the deck's finite-element description
//! ([`crate::fe::StructureSpec`], a TOML file beside the configuration),
//! which `sensitivity`, `update` and `check-config` build the FE model from.
//! Without it the seed paper's deck is used, which only describes a bridge
//! of its span; `spanwatch config --print-deck` writes that deck as a
//! file to start from.

use super::{discover, locate, Config, ConfigError};
use crate::fe::{FeModel, FeParams, StructureSpec};
use std::path::Path;

pub const KEY: &str = "bridge.deck";

/// Relative difference of spans above which the reference deck is not the
/// configured bridge.
const SPAN_TOL: f64 = 0.01;

impl Config {
    /// The deck's description: the `bridge.deck` file, else the
    /// reference deck when the bridge has its span. `config_file` names the
    /// configuration in errors (exit 78).
    pub fn deck_spec(&self, config_file: &Path) -> Result<StructureSpec, ConfigError> {
        let config_line = || {
            discover::read(config_file)
                .ok()
                .and_then(|t| locate::line_of_key(&t, KEY))
        };
        let spec = match &self.bridge.deck {
            None => StructureSpec::reference(),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Invalid {
                    file: config_file.to_path_buf(),
                    key: KEY.into(),
                    line: config_line(),
                    reason: format!("cannot read the deck file {}: {e}", path.display()),
                })?;
                locate::deserialize(&text, path)?
            }
        };
        let rel = (spec.span_m / self.bridge.span_m - 1.0).abs();
        // NaN (a span of 0 or inf in the file) is a mismatch too.
        if rel.is_nan() || rel > SPAN_TOL {
            let (file, key, line, what, advice) = match &self.bridge.deck {
                Some(p) => (
                    p.clone(),
                    "span_m",
                    None,
                    "the deck file's span_m",
                    "they must describe the same bridge",
                ),
                None => (
                    config_file.to_path_buf(),
                    KEY,
                    config_line(),
                    "the built-in reference deck's span",
                    "describe this deck in a deck file (`spanwatch config --print-deck` writes the reference one to start from) and name it as bridge.deck",
                ),
            };
            return Err(ConfigError::Invalid {
                file,
                key: key.into(),
                line,
                reason: format!(
                    "{what} is {} m but bridge.span_m is {} m; {advice}",
                    spec.span_m, self.bridge.span_m
                ),
            });
        }
        Ok(spec)
    }

    /// The FE model of the deck with table 3's nominal properties: the
    /// description of [`Config::deck_spec`], meshed and checked (a
    /// description that does not mesh is a configuration error naming the
    /// deck file).
    pub fn fe_model(&self, config_file: &Path) -> Result<FeModel, ConfigError> {
        let spec = self.deck_spec(config_file)?;
        FeModel::new(spec, FeParams::nominal()).map_err(|e| ConfigError::Invalid {
            file: self
                .bridge
                .deck
                .clone()
                .unwrap_or_else(|| config_file.to_path_buf()),
            key: if self.bridge.deck.is_some() {
                String::new()
            } else {
                KEY.into()
            },
            line: None,
            reason: e.to_string(),
        })
    }
}

/// The reference deck as a deck file (TOML), with a header that says
/// what it is: `spanwatch config --print-deck`.
pub fn reference_deck_toml() -> String {
    let body = toml::to_string(&StructureSpec::reference())
        .expect("the reference deck serialises to TOML");
    format!(
        "# spanwatch deck file: the deck's finite-element description (fe::StructureSpec),\n\
         # named by `[bridge] deck = \"FILE\"` in the configuration. This is the seed\n\
         # paper's deck (sec. 2, Appendix A; the assumptions where the paper is silent are named\n\
         # in daemon/fe/spec.rs): lengths in m, sections in the manufacturers' units (mm, mm^2,\n\
         # mm^4), masses in kg. Material properties are table 3's (`fe::params`), not set here.\n\n{body}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn reference_config() -> Config {
        Config::parse(
            super::super::discover::REFERENCE_TEXT,
            Path::new("frp-footbridge.toml"),
        )
        .unwrap()
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("spanwatch-deck-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_printed_reference_deck_reads_back_as_the_reference() {
        let d = dir("roundtrip");
        let file = d.join("deck.toml");
        std::fs::write(&file, reference_deck_toml()).unwrap();
        let mut cfg = reference_config();
        cfg.bridge.deck = Some(file);
        assert_eq!(
            cfg.deck_spec(Path::new("c.toml")).unwrap(),
            StructureSpec::reference()
        );
    }

    #[test]
    fn a_bad_deck_file_names_the_file_and_the_key() {
        let d = dir("bad");
        let file = d.join("deck.toml");
        let text = reference_deck_toml().replacen("span_m = 9.7", "span_m = \"long\"", 1);
        assert_ne!(text, reference_deck_toml(), "the edit applied");
        std::fs::write(&file, &text).unwrap();
        let mut cfg = reference_config();
        cfg.bridge.deck = Some(file.clone());
        let e = cfg.deck_spec(Path::new("c.toml")).unwrap_err().to_string();
        assert!(e.contains("deck.toml") && e.contains("span_m"), "{e}");
        // A misspelt key is refused, with its name.
        let text = reference_deck_toml().replacen("overhang_m", "overhang", 1);
        std::fs::write(&file, &text).unwrap();
        let e = cfg.deck_spec(Path::new("c.toml")).unwrap_err().to_string();
        assert!(e.contains("overhang"), "{e}");
        // A missing file names the configuration's key.
        cfg.bridge.deck = Some(d.join("none.toml"));
        let e = cfg.deck_spec(Path::new("c.toml")).unwrap_err();
        assert_eq!(e.key(), Some(KEY), "{e}");
    }

    #[test]
    fn the_reference_deck_is_refused_for_a_bridge_of_another_span() {
        let mut cfg = reference_config();
        cfg.bridge.span_m = 14.0;
        let e = cfg.deck_spec(Path::new("c.toml")).unwrap_err();
        assert_eq!(e.key(), Some(KEY));
        assert!(e.to_string().contains("--print-deck"), "{e}");
        // A deck file of that span is taken.
        let d = dir("span");
        let file = d.join("deck.toml");
        let mut spec = StructureSpec::reference();
        spec.span_m = 14.0;
        std::fs::write(&file, toml::to_string(&spec).unwrap()).unwrap();
        cfg.bridge.deck = Some(file);
        assert_eq!(cfg.deck_spec(Path::new("c.toml")).unwrap().span_m, 14.0);
    }
}
