//! User configuration files over a preset: `--config FILE` of the commands loads a TOML file whose
//! tables and keys override those of the preset's file (the same struct; any subset of its keys).
//! Errors name the file, the line and column, and the key.

use std::path::Path;

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};

use crate::error::{Error, Result};

/// Loads `path` over the preset text `preset`: every key of the file replaces the preset's, tables
/// merge key by key, and the result is parsed into `T` (unknown keys and wrong types are errors
/// that name `path`, the line and the key).
pub fn load_over<T: DeserializeOwned>(preset: &str, path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        action: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    parse_over(preset, &text, &path.display().to_string())
}

/// [`load_over`] over a configuration value: `base` written as TOML, then `path`'s keys over it.
pub fn over<T: serde::Serialize + DeserializeOwned>(base: &T, path: &Path) -> Result<T> {
    let text = toml::to_string(base)?;
    load_over(&text, path)
}

/// [`load_over`] on a text; `origin` names it in errors.
pub fn parse_over<T: DeserializeOwned>(preset: &str, text: &str, origin: &str) -> Result<T> {
    let at = |e: toml::de::Error| -> Error {
        let msg = e.message().trim_end().to_string();
        match e.span() {
            Some(span) => {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                let source = text.lines().nth(line - 1).unwrap_or("").trim();
                Error::ConfigAt {
                    origin: origin.to_string(),
                    line,
                    column,
                    text: source.to_string(),
                    message: msg,
                }
            }
            None => Error::Config {
                origin: origin.to_string(),
                message: msg,
            },
        }
    };
    let mut user = DeTable::parse(text).map_err(at)?;
    let base = DeTable::parse(preset).map_err(|e| Error::PresetParse {
        message: e.message().to_string(),
    })?;
    merge(user.get_mut(), base.into_inner());
    T::deserialize(toml::de::Deserializer::from(user)).map_err(at)
}

/// Adds the keys of `base` missing from `user`, recursing into tables both have.
fn merge<'a>(user: &mut DeTable<'a>, base: DeTable<'a>) {
    for (key, value) in base {
        match user.get_mut(key.get_ref().as_ref()) {
            None => {
                user.insert(key, value);
            }
            Some(mine) => {
                if let (DeValue::Table(mine), DeValue::Table(theirs)) =
                    (mine.get_mut(), value.into_inner())
                {
                    merge(mine, theirs);
                }
            }
        }
    }
}

/// The configuration a run used, with what its report embeds: the shipped preset of its size,
/// or a user's file (`--config`) read over that preset.
#[derive(Clone, Debug)]
pub struct RunConfig<T> {
    /// The configuration.
    pub value: T,
    /// The record the report's JSON embeds ([`record`]; for a user's file, the file's record
    /// with the preset's under `"over"`).
    pub record: serde_json::Value,
    /// One Markdown phrase naming the file(s) and their hashes, for the report's text.
    pub label: String,
}

/// The configuration of a run: the preset `file` (repository path) with text `text`, or with
/// `user`, that file read over it ([`load_over`]); errors name the user's file, the line and
/// the key.
pub fn run_config<T: DeserializeOwned>(
    file: &str,
    text: &str,
    user: Option<&Path>,
) -> Result<RunConfig<T>> {
    let preset_label = format!("`{file}` (FNV-1a `{:016x}`)", fnv1a64(text));
    let Some(path) = user else {
        let value = toml::from_str(text).map_err(|e| Error::PresetParse {
            message: format!("{file}: {}", e.message()),
        })?;
        return Ok(RunConfig {
            value,
            record: record(file, text),
            label: preset_label,
        });
    };
    let user_text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        action: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let origin = path.display().to_string();
    let value = parse_over(text, &user_text, &origin)?;
    let mut rec = record(&origin, &user_text);
    rec["over"] = record(file, text);
    Ok(RunConfig {
        value,
        record: rec,
        label: format!(
            "`{origin}` (FNV-1a `{:016x}`, the user's file) over {preset_label}",
            fnv1a64(&user_text)
        ),
    })
}

/// The record of a preset file that a report embeds: its path in the repository (or the user's
/// file), the FNV-1a 64-bit hash of its text, and the text itself.
pub fn record(file: &str, text: &str) -> serde_json::Value {
    serde_json::json!({ "file": file, "fnv1a64": format!("{:016x}", fnv1a64(text)), "toml": text })
}

/// The 64-bit FNV-1a hash of `text` (a short fingerprint for a report's line; not cryptographic).
pub fn fnv1a64(text: &str) -> u64 {
    nf_core::checkpoint::fnv1a64(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        a: usize,
        b: f64,
    }

    #[derive(Debug, PartialEq, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        name: String,
        inner: Inner,
    }

    const PRESET: &str = "name = \"p\"\n[inner]\na = 1\nb = 2.0\n";

    #[test]
    fn fnv1a64_matches_the_reference_vectors() {
        // The published FNV-1a 64 test vectors ("" and "a").
        assert_eq!(fnv1a64(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64("foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn a_run_config_records_the_users_file_over_the_preset() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("mine.toml");
        std::fs::write(&p, "[inner]\nb = 5.0\n").unwrap();
        let run: RunConfig<Outer> = run_config("presets/p.toml", PRESET, Some(&p)).unwrap();
        assert_eq!(run.value.inner, Inner { a: 1, b: 5.0 });
        assert_eq!(run.record["toml"], "[inner]\nb = 5.0\n");
        assert_eq!(run.record["over"]["file"], "presets/p.toml");
        assert_eq!(run.record["over"]["toml"], PRESET);
        assert!(run.label.contains("mine.toml") && run.label.contains("presets/p.toml"));
        let plain: RunConfig<Outer> = run_config("presets/p.toml", PRESET, None).unwrap();
        assert_eq!(plain.value.inner, Inner { a: 1, b: 2.0 });
        assert_eq!(plain.record["file"], "presets/p.toml");
        assert!(plain.record.get("over").is_none());
    }

    #[test]
    fn the_file_overrides_key_by_key() {
        let o: Outer = parse_over(PRESET, "[inner]\nb = 5.5\n", "u.toml").unwrap();
        assert_eq!(
            o,
            Outer {
                name: "p".into(),
                inner: Inner { a: 1, b: 5.5 }
            }
        );
        let o: Outer = parse_over(PRESET, "", "u.toml").unwrap();
        assert_eq!(o.inner, Inner { a: 1, b: 2.0 });
    }

    #[test]
    fn errors_name_the_file_the_line_and_the_key() {
        let e = parse_over::<Outer>(PRESET, "\n[inner]\nc = 3\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("u.toml") && e.contains("line 3") && e.contains('c'),
            "{e}"
        );
        let e = parse_over::<Outer>(PRESET, "[inner]\n\na = \"x\"\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("u.toml") && e.contains("line 3") && e.contains("a = \"x\""),
            "{e}"
        );
        let e = parse_over::<Outer>(PRESET, "[inner\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("u.toml") && e.contains("line 1"), "{e}");
    }
}
