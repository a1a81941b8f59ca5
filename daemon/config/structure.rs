//! `[bridge] structure`: the deck's finite-element description
//! ([`crate::fe::StructureSpec`], a TOML file beside the configuration),
//! which `sensitivity`, `update` and `check-config` build the FE model from.
//! Without it the seed paper's deck is used, which only describes a bridge
//! of its span; `spanwatch config --print-structure` writes that deck as a
//! file to start from.

use super::{discover, locate, Config, ConfigError};
use crate::fe::{FeModel, FeParams, StructureSpec};
use std::path::Path;

pub const KEY: &str = "bridge.structure";

/// Relative difference of spans above which the reference deck is not the
/// configured bridge.
const SPAN_TOL: f64 = 0.01;

impl Config {
    /// The deck's description: the `bridge.structure` file, else the
    /// reference deck when the bridge has its span. `config_file` names the
    /// configuration in errors (exit 78).
    pub fn structure_spec(&self, config_file: &Path) -> Result<StructureSpec, ConfigError> {
        let invalid = |file: &Path, key: String, line, reason: String| ConfigError::Invalid {
            file: file.to_path_buf(),
            key,
            line,
            reason,
        };
        let config_line = || {
            discover::read(config_file)
                .ok()
                .and_then(|t| locate::line_of_key(&t, KEY))
        };
        let spec = match &self.bridge.structure {
            None => StructureSpec::reference(),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| {
                    invalid(
                        config_file,
                        KEY.into(),
                        config_line(),
                        format!("cannot read the structure file {}: {e}", path.display()),
                    )
                })?;
                let de = toml::Deserializer::parse(&text)
                    .map_err(|e| locate::toml_error(path, &text, "", &e))?;
                serde_path_to_error::deserialize(de).map_err(|e| {
                    let key = e.path().to_string();
                    let key = if key == "." { String::new() } else { key };
                    locate::toml_error(path, &text, &key, e.inner())
                })?
            }
        };
        let rel = (spec.span_m / self.bridge.span_m - 1.0).abs();
        // NaN (a span of 0 or inf in the file) is a mismatch too.
        if rel.is_nan() || rel > SPAN_TOL {
            let (file, what) = match &self.bridge.structure {
                Some(p) => (p.as_path(), "the structure file's span_m"),
                None => (config_file, "the built-in reference deck's span"),
            };
            return Err(invalid(
                file,
                if self.bridge.structure.is_some() {
                    "span_m".into()
                } else {
                    KEY.into()
                },
                if self.bridge.structure.is_some() {
                    None
                } else {
                    config_line()
                },
                format!(
                    "{what} is {} m but bridge.span_m is {} m; {}",
                    spec.span_m,
                    self.bridge.span_m,
                    if self.bridge.structure.is_some() {
                        "they must describe the same bridge"
                    } else {
                        "describe this deck in a structure file (`spanwatch config --print-structure` writes the reference one to start from) and name it as bridge.structure"
                    }
                ),
            ));
        }
        Ok(spec)
    }

    /// The FE model of the deck with table 3's nominal properties: the
    /// description of [`Config::structure_spec`], meshed and checked (a
    /// description that does not mesh is a configuration error naming the
    /// structure file).
    pub fn fe_model(&self, config_file: &Path) -> Result<FeModel, ConfigError> {
        let spec = self.structure_spec(config_file)?;
        FeModel::new(spec, FeParams::nominal()).map_err(|e| ConfigError::Invalid {
            file: self
                .bridge
                .structure
                .clone()
                .unwrap_or_else(|| config_file.to_path_buf()),
            key: if self.bridge.structure.is_some() {
                String::new()
            } else {
                KEY.into()
            },
            line: None,
            reason: e.to_string(),
        })
    }
}

/// The reference deck as a structure file (TOML), with a header that says
/// what it is: `spanwatch config --print-structure`.
pub fn reference_structure_toml() -> String {
    let body = toml::to_string(&StructureSpec::reference())
        .expect("the reference deck serialises to TOML");
    format!(
        "# spanwatch structure file: the deck's finite-element description (fe::StructureSpec),\n\
         # named by `[bridge] structure = \"FILE\"` in the configuration. This is the seed\n\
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
        let d =
            std::env::temp_dir().join(format!("spanwatch-structure-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_printed_reference_deck_reads_back_as_the_reference() {
        let d = dir("roundtrip");
        let file = d.join("deck.toml");
        std::fs::write(&file, reference_structure_toml()).unwrap();
        let mut cfg = reference_config();
        cfg.bridge.structure = Some(file);
        assert_eq!(
            cfg.structure_spec(Path::new("c.toml")).unwrap(),
            StructureSpec::reference()
        );
    }

    #[test]
    fn a_bad_structure_file_names_the_file_and_the_key() {
        let d = dir("bad");
        let file = d.join("deck.toml");
        let text = reference_structure_toml().replacen("span_m = 9.7", "span_m = \"long\"", 1);
        assert_ne!(text, reference_structure_toml(), "the edit applied");
        std::fs::write(&file, &text).unwrap();
        let mut cfg = reference_config();
        cfg.bridge.structure = Some(file.clone());
        let e = cfg
            .structure_spec(Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("deck.toml") && e.contains("span_m"), "{e}");
        // A misspelt key is refused, with its name.
        let text = reference_structure_toml().replacen("overhang_m", "overhang", 1);
        std::fs::write(&file, &text).unwrap();
        let e = cfg
            .structure_spec(Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("overhang"), "{e}");
        // A missing file names the configuration's key.
        cfg.bridge.structure = Some(d.join("none.toml"));
        let e = cfg.structure_spec(Path::new("c.toml")).unwrap_err();
        assert_eq!(e.key(), Some(KEY), "{e}");
    }

    #[test]
    fn the_reference_deck_is_refused_for_a_bridge_of_another_span() {
        let mut cfg = reference_config();
        cfg.bridge.span_m = 14.0;
        let e = cfg.structure_spec(Path::new("c.toml")).unwrap_err();
        assert_eq!(e.key(), Some(KEY));
        assert!(e.to_string().contains("--print-structure"), "{e}");
        // A structure file of that span is taken.
        let d = dir("span");
        let file = d.join("deck.toml");
        let mut spec = StructureSpec::reference();
        spec.span_m = 14.0;
        std::fs::write(&file, toml::to_string(&spec).unwrap()).unwrap();
        cfg.bridge.structure = Some(file);
        assert_eq!(
            cfg.structure_spec(Path::new("c.toml")).unwrap().span_m,
            14.0
        );
    }
}
