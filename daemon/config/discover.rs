//! Which configuration a command uses when `--config` is not given.
//!
//! In order: `--config FILE`; the file named by `$SPANWATCH_CONFIG`; the
//! system file `/etc/spanwatch/spanwatch.toml` when it exists; and, for the
//! commands that only need the bridge (replay, oma, predict, identify,
//! diagnose, parametric, history), the reference bridge compiled into the
//! binary (`config/frp-footbridge.toml` as it was built). `run` and
//! `check-config` need a real file: without one they stop with exit 78 and
//! say where a file is looked for. A command run from any directory thus
//! finds the installed configuration, and a fresh checkout works without one.
//!
//! The compiled-in configuration is loaded through the marker path
//! [`BUILT_IN`], so every message that names a file names it; its relative
//! paths (recording directory, history database) resolve against the working
//! directory.

use super::ConfigError;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The environment variable naming a configuration file.
pub const ENV_VAR: &str = "SPANWATCH_CONFIG";
/// Where an installed spanwatch keeps its configuration.
pub const SYSTEM_FILE: &str = "/etc/spanwatch/spanwatch.toml";
/// The path under which the compiled-in reference configuration is loaded
/// and named in messages.
pub const BUILT_IN: &str = "<built-in>/frp-footbridge.toml";
/// The reference bridge's configuration, as compiled in.
pub const REFERENCE_TEXT: &str = include_str!("../../config/frp-footbridge.toml");
/// Every key, commented, for a live site (`spanwatch config --print-default`).
pub const SITE_TEMPLATE_TEXT: &str = include_str!("../../config/site-template.toml");

/// How the configuration was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Found {
    Flag,
    Env,
    System,
    BuiltIn,
}

/// The configuration to load, from the command line, the environment and
/// the system location; `built_in_ok` for the commands that can work on the
/// compiled-in reference bridge. An empty `$SPANWATCH_CONFIG` counts as unset.
pub fn discover(
    flag: Option<&Path>,
    env: Option<OsString>,
    system: &Path,
    built_in_ok: bool,
) -> Result<(PathBuf, Found), ConfigError> {
    if let Some(f) = flag {
        return Ok((f.to_path_buf(), Found::Flag));
    }
    if let Some(e) = env.filter(|e| !e.is_empty()) {
        return Ok((PathBuf::from(e), Found::Env));
    }
    if system.is_file() {
        return Ok((system.to_path_buf(), Found::System));
    }
    if built_in_ok {
        return Ok((PathBuf::from(BUILT_IN), Found::BuiltIn));
    }
    Err(ConfigError::Read {
        file: system.to_path_buf(),
        reason: format!(
            "no configuration file: give --config FILE, set {ENV_VAR}, or install one at {} \
             (`spanwatch config --print-default > FILE` writes a commented one)",
            system.display()
        ),
    })
}

/// [`discover`] with this process's environment and the system file.
pub fn locate(flag: Option<&Path>, built_in_ok: bool) -> Result<(PathBuf, Found), ConfigError> {
    discover(
        flag,
        std::env::var_os(ENV_VAR),
        Path::new(SYSTEM_FILE),
        built_in_ok,
    )
}

/// One line saying which configuration was used and why, for stderr; `None`
/// when the user named it with `--config`.
pub fn note(path: &Path, found: Found) -> Option<String> {
    match found {
        Found::Flag => None,
        Found::Env => Some(format!("configuration {} (from ${ENV_VAR})", path.display())),
        Found::System => Some(format!(
            "configuration {} (the system file; --config or ${ENV_VAR} choose another)",
            path.display()
        )),
        Found::BuiltIn => Some(format!(
            "configuration: the built-in reference bridge (no --config, no ${ENV_VAR}, no {SYSTEM_FILE})"
        )),
    }
}

/// The text of `path`: the compiled-in reference for [`BUILT_IN`].
pub(super) fn read(path: &Path) -> std::io::Result<String> {
    if path == Path::new(BUILT_IN) {
        Ok(REFERENCE_TEXT.to_string())
    } else {
        std::fs::read_to_string(path)
    }
}

/// The directory a configuration's relative paths are resolved against.
pub(super) fn base_dir(path: &Path) -> &Path {
    if path == Path::new(BUILT_IN) {
        Path::new(".")
    } else {
        path.parent().unwrap_or(Path::new("."))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_then_environment_then_system_then_built_in() {
        let dir = std::env::temp_dir().join(format!("spanwatch-discover-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let system = dir.join("spanwatch.toml");
        let missing = dir.join("absent.toml");
        let flag = Path::new("/x/flag.toml");
        let env = || Some(OsString::from("/x/env.toml"));

        assert_eq!(
            discover(Some(flag), env(), &missing, true).unwrap(),
            (flag.to_path_buf(), Found::Flag)
        );
        assert_eq!(
            discover(None, env(), &missing, true).unwrap(),
            (PathBuf::from("/x/env.toml"), Found::Env)
        );
        // An empty variable is unset (a unit's `Environment=SPANWATCH_CONFIG=`).
        assert_eq!(
            discover(None, Some(OsString::new()), &missing, true)
                .unwrap()
                .1,
            Found::BuiltIn
        );
        assert_eq!(
            discover(None, None, &missing, true).unwrap(),
            (PathBuf::from(BUILT_IN), Found::BuiltIn)
        );
        let e = discover(None, None, &missing, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--config") && e.contains(ENV_VAR) && e.contains("print-default"),
            "{e}"
        );

        std::fs::write(&system, "").unwrap();
        assert_eq!(
            discover(None, None, &system, false).unwrap(),
            (system.clone(), Found::System)
        );
        assert_eq!(discover(None, env(), &system, false).unwrap().1, Found::Env);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_built_in_reference_loads_and_is_named() {
        let cfg = super::super::Config::load(Path::new(BUILT_IN)).unwrap();
        let file = super::super::Config::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/frp-footbridge.toml"
        )))
        .unwrap();
        assert_eq!(cfg.bridge, file.bridge);
        assert_eq!(cfg.walker, file.walker);
        assert!(note(Path::new(BUILT_IN), Found::BuiltIn)
            .unwrap()
            .contains("built-in reference bridge"));
        assert!(note(Path::new("/a"), Found::Flag).is_none());
    }

    /// The key paths of a JSON / TOML value (arrays of tables: their first
    /// element, as `key[]`); the modes' contents are bridge data, not keys.
    fn paths(v: &serde_json::Value, prefix: &str, out: &mut std::collections::BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    if p == "bridge.modes" || p == "bridge.prediction_modes" {
                        out.insert(p);
                        continue;
                    }
                    paths(x, &p, out);
                }
            }
            serde_json::Value::Array(a) if a.first().is_some_and(|x| x.is_object()) => {
                paths(&a[0], &format!("{prefix}[]"), out)
            }
            _ => {
                out.insert(prefix.to_string());
            }
        }
    }

    /// `config --print-default` (the site template) is accepted as it is,
    /// and holds every key: with its commented-out examples uncommented it
    /// deserializes (no unknown key) into a configuration whose every field
    /// is one of its keys, and every key it has is a field.
    #[test]
    fn the_site_template_is_valid_and_holds_every_key() {
        let template = Path::new("site-template.toml");
        let cfg = super::super::Config::parse(SITE_TEMPLATE_TEXT, template).unwrap();
        let reference = super::super::Config::load(Path::new(BUILT_IN)).unwrap();
        assert_eq!(
            cfg.bridge, reference.bridge,
            "the template's bridge is the reference's"
        );
        assert_eq!(cfg.walker, reference.walker);
        assert_eq!(cfg.source.as_ref().unwrap().kind, "socketcan");
        assert!(cfg.recording.enabled);

        let header = |l: &str| {
            let h = l.trim_end();
            h.starts_with('[') && h.ends_with(']') && !h.contains(' ')
        };
        let full: String = SITE_TEMPLATE_TEXT
            .lines()
            .map(|l| match l.strip_prefix("# ") {
                Some(rest)
                    if header(rest)
                        || rest.split_once(" = ").is_some_and(|(k, _)| {
                            !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c == '_')
                        }) =>
                {
                    rest
                }
                _ => l,
            })
            .collect::<Vec<_>>()
            .join("\n");
        let table: toml::Table = toml::from_str(&full).unwrap();
        let every: super::super::Config = table.clone().try_into().unwrap();
        let mut fields = std::collections::BTreeSet::new();
        paths(&serde_json::to_value(&every).unwrap(), "", &mut fields);
        let mut keys = std::collections::BTreeSet::new();
        paths(&serde_json::to_value(&table).unwrap(), "", &mut keys);
        let missing: Vec<_> = fields.difference(&keys).collect();
        let unknown: Vec<_> = keys.difference(&fields).collect();
        assert!(
            missing.is_empty(),
            "keys missing from the template: {missing:?}"
        );
        assert!(
            unknown.is_empty(),
            "keys of the template that are no field: {unknown:?}"
        );
        assert!(fields.len() > 100, "{}", fields.len());
    }
}
