//! Validation helpers shared by every table of the schema: the located [`ConfigError`], the
//! value checks ([`Ctx`]), and the two-step parse of a *kinded* table (`kind = "…"` plus the
//! keys of that kind) that keeps `file:line:col` for errors inside it.
//!
//! A kinded table is deserialized as a plain `toml::Table` first, then its kind-specific
//! struct is deserialized from it through `serde_path_to_error`: the path of the failing
//! key (`q[1]`) joined to the table's own path (`run[2]`) is located in the file by the
//! spans [`Source`] keeps. An internally tagged serde enum would buffer its content and
//! lose that path.
use crate::source::{KeyPath, Segment, Source};
use serde::de::DeserializeOwned;
use std::fmt;

/// An invalid config: where, which key, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// `file:line:col` (or `file` when the key has no place in the file).
    pub location: String,
    /// The key path, e.g. `run[1].q`.
    pub key: String,
    /// What is wrong, e.g. `must be > 0, got -1`.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}: {}", self.location, self.key, self.message)
    }
}

impl std::error::Error for ConfigError {}

/// Locates errors in one config file and checks values.
#[derive(Debug, Clone, Copy)]
pub struct Ctx<'a> {
    /// The file being validated.
    pub source: &'a Source,
}

impl<'a> Ctx<'a> {
    /// A context for `source`.
    pub fn new(source: &'a Source) -> Self {
        Self { source }
    }
    /// An error at the key `path` (located at the key, or its nearest existing parent).
    pub fn err(&self, path: &KeyPath, message: impl Into<String>) -> ConfigError {
        ConfigError {
            location: self.source.locate(path),
            key: path.to_string(),
            message: message.into(),
        }
    }
    /// An error about the value at `path` (located at the value when it is in the file).
    pub fn err_value(&self, path: &KeyPath, message: impl Into<String>) -> ConfigError {
        ConfigError {
            location: self.source.locate_value(path),
            key: path.to_string(),
            message: message.into(),
        }
    }
    /// `v` if finite and > 0.
    ///
    /// # Errors
    /// Otherwise, at `path`.
    pub fn positive(&self, path: &KeyPath, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else if v.is_finite() {
            Err(self.err(path, format!("must be > 0, got {v}")))
        } else {
            Err(self.err(path, format!("must be a finite number > 0, got {v}")))
        }
    }
    /// `v` if finite.
    ///
    /// # Errors
    /// Otherwise, at `path`.
    pub fn finite_scalar(&self, path: &KeyPath, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(path, format!("must be finite, got {v}")))
        }
    }
    /// Every entry finite.
    ///
    /// # Errors
    /// At the first non-finite entry, `path[i]`.
    pub fn finite(&self, path: &KeyPath, v: &[f64]) -> Result<(), ConfigError> {
        match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(self.err(&path.index(i), format!("must be finite, got {}", v[i]))),
            None => Ok(()),
        }
    }
    /// Exactly `n` entries (`what` says what they are).
    ///
    /// # Errors
    /// Otherwise, at `path`.
    pub fn len(&self, path: &KeyPath, v: &[f64], n: usize, what: &str) -> Result<(), ConfigError> {
        if v.len() == n {
            Ok(())
        } else {
            Err(self.err(
                path,
                format!("must have {n} entries ({what}), got {}", v.len()),
            ))
        }
    }
    /// A name that can name a folder: ASCII letters, digits, `-`, `_`, `.`.
    ///
    /// # Errors
    /// Otherwise, at `path`; `why` is appended to the message.
    pub fn folder_name(&self, path: &KeyPath, name: &str, why: &str) -> Result<(), ConfigError> {
        let ok = !name.trim().is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if ok {
            Ok(())
        } else {
            Err(self.err(
                path,
                format!(
                    "must be non-empty ASCII letters, digits, `-`, `_` or `.`{why}, got {name:?}"
                ),
            ))
        }
    }
    /// The error for a key that the table's kind does not have.
    pub fn not_a_key(&self, path: &KeyPath, kind: &str, keys: &[&str]) -> ConfigError {
        self.err(
            path,
            format!("not a key of kind `{kind}` (its keys: {})", keys.join(", ")),
        )
    }
    /// Rejects the keys in `present` that are set: they belong to another variant.
    ///
    /// # Errors
    /// At the first key present, with `why` as the message.
    pub fn reject(
        &self,
        path: &KeyPath,
        present: &[(&str, bool)],
        why: &str,
    ) -> Result<(), ConfigError> {
        match present.iter().find(|(_, on)| *on) {
            Some((k, _)) => Err(self.err(&path.key(k), why)),
            None => Ok(()),
        }
    }

    /// Deserializes `T` from `table` (the table at `path`); errors keep serde's message,
    /// located at the failing key (a missing key at the table).
    ///
    /// # Errors
    /// The first unknown key, missing key or value of the wrong type.
    pub fn plain<T: DeserializeOwned>(
        &self,
        path: &KeyPath,
        table: toml::Table,
    ) -> Result<T, ConfigError> {
        deserialize_at(path, table).map_err(|(at, message)| {
            match backticked(&message, "missing field `")
                .or_else(|| backticked(&message, "unknown field `"))
            {
                Some(field) => ConfigError {
                    location: self.source.locate(&at.key(&field)),
                    key: at.key(&field).to_string(),
                    message,
                },
                None => self.err_value(&at, message),
            }
        })
    }

    /// Deserializes the kind-specific struct `T` from `table` (the table at `path`, its
    /// `kind` already removed). `kind` and `common` name the table's other keys for the
    /// message about a key this kind does not have.
    ///
    /// # Errors
    /// The first unknown key, missing key or value of the wrong type, located in the file.
    pub fn kinded<T: DeserializeOwned>(
        &self,
        path: &KeyPath,
        table: toml::Table,
        kind: &str,
        common: &[&str],
    ) -> Result<T, ConfigError> {
        deserialize_at(path, table).map_err(|(at, message)| {
            if let Some(field) = backticked(&message, "unknown field `") {
                let mut keys: Vec<&str> = common.to_vec();
                keys.extend_from_slice(serde_aux::serde_introspection::serde_introspect::<T>());
                return self.not_a_key(&at.key(&field), kind, &keys);
            }
            if let Some(field) = backticked(&message, "missing field `") {
                return ConfigError {
                    location: self.source.locate(&at),
                    key: at.key(&field).to_string(),
                    message: format!("missing: required for kind `{kind}`"),
                };
            }
            self.err_value(&at, message)
        })
    }
}

/// Deserializes `T` from a table at `path`; on error, the path of the failing value and
/// serde's message.
fn deserialize_at<T: DeserializeOwned>(
    path: &KeyPath,
    table: toml::Table,
) -> Result<T, (KeyPath, String)> {
    serde_path_to_error::deserialize::<_, T>(toml::Value::Table(table)).map_err(|e| {
        let mut at = path.clone();
        for seg in e.path().iter() {
            match seg {
                serde_path_to_error::Segment::Map { key } => at = at.key(key),
                serde_path_to_error::Segment::Seq { index } => at = at.index(*index),
                _ => {}
            }
        }
        let message = e.into_inner().message().to_string();
        // An unknown or missing key is named by the message; the path ends at its table.
        for prefix in ["unknown field `", "missing field `"] {
            if let Some(field) = backticked(&message, prefix) {
                if at.0.last() == Some(&Segment::Key(field)) {
                    at.0.pop();
                }
            }
        }
        (at, message)
    })
}

/// Removes `kind` from a kinded table and returns it.
///
/// # Errors
/// A missing `kind` (located at the table) or one that is not a string.
fn take_kind(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: &mut toml::Table,
) -> Result<String, ConfigError> {
    match table.remove("kind") {
        Some(toml::Value::String(s)) => Ok(s),
        Some(other) => Err(ctx.err_value(
            &path.key("kind"),
            format!("invalid type: {}, expected a string", other.type_str()),
        )),
        None => Err(ConfigError {
            location: ctx.source.locate(path),
            key: path.key("kind").to_string(),
            message: "missing field `kind`".into(),
        }),
    }
}

/// One kind of a registry: its TOML `kind` and what reads a table of it.
#[derive(Clone, Copy)]
pub struct Entry<P: 'static> {
    /// The TOML `kind`.
    pub kind: &'static str,
    /// The parser of the kind's keys.
    pub parse: P,
}

impl<P> fmt::Debug for Entry<P> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind)
    }
}

/// Kinds that were renamed: (old, new), for a message that says so.
const RENAMED: &[(&str, &str)] = &[("pd", "filter")];

/// Takes `kind` out of a kinded table and finds its entry in `registry`.
///
/// # Errors
/// A missing `kind`, or one that no entry has (the message lists them).
pub fn lookup<'r, P>(
    ctx: &Ctx<'_>,
    path: &KeyPath,
    table: &mut toml::Table,
    registry: &'r [Entry<P>],
) -> Result<&'r P, ConfigError> {
    let kind = take_kind(ctx, path, table)?;
    if let Some(e) = registry.iter().find(|e| e.kind == kind) {
        return Ok(&e.parse);
    }
    let list: Vec<String> = registry.iter().map(|e| format!("`{}`", e.kind)).collect();
    let renamed = RENAMED
        .iter()
        .find(|(old, new)| *old == kind && registry.iter().any(|e| e.kind == *new))
        .map(|(_, new)| format!(" (`{kind}` is now called `{new}`)"))
        .unwrap_or_default();
    Err(ctx.err_value(
        &path.key("kind"),
        format!(
            "unknown variant `{kind}`, expected one of {}{renamed}",
            list.join(", ")
        ),
    ))
}

/// The text between `prefix` and the next backtick of `message`.
pub fn backticked(message: &str, prefix: &str) -> Option<String> {
    let rest = message.strip_prefix(prefix)?;
    rest.find('`').map(|i| rest[..i].to_string())
}

/// Converts a `toml` deserialization error of the whole file into a located error.
pub fn toml_error(source: &Source, e: &toml::de::Error, what: &str) -> ConfigError {
    // One line: toml's syntax messages put "expected ..." on a second line.
    let message = e
        .message()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ");
    let Some(span) = e.span() else {
        return ConfigError {
            location: source.path().display().to_string(),
            key: "(file)".into(),
            message: format!("{what}: {message}"),
        };
    };
    let mut path = source.path_at(span.start);
    let mut offset = span.start;
    // "missing field `x`": the span is the table's, which may start where its first key
    // does; the table is the deepest enclosing one that lacks `x` and requires it.
    if let Some(field) = backticked(&message, "missing field `") {
        let mut p = path.clone();
        loop {
            if source.table_has(&p, &field) == Some(false) && requires(&p, &field) {
                let candidate = p.key(&field);
                let location = if p.0.is_empty() {
                    source.location(0)
                } else {
                    source.locate(&p)
                };
                return ConfigError {
                    location,
                    key: candidate.to_string(),
                    message,
                };
            }
            if p.0.pop().is_none() {
                break;
            }
        }
    }
    // "unknown field `x`" / "missing field `x`": name the field itself.
    if let Some(field) =
        backticked(&message, "unknown field `").or_else(|| backticked(&message, "missing field `"))
    {
        if path.0.last().map(|s| s != &Segment::Key(field.clone())) != Some(false) {
            let candidate = path.key(&field);
            if let Some(s) = source.span_of(&candidate) {
                if source.path_at(s.start) == candidate {
                    offset = s.start;
                }
            }
            if message.starts_with("missing") {
                path = candidate;
            }
        }
    }
    ConfigError {
        location: source.location(offset),
        key: path.to_string(),
        message,
    }
}

/// Whether the table at `path` (indices ignored) has `field` as a required key, in the
/// tables the file-level schema deserializes itself (kinded tables report their own).
fn requires(path: &KeyPath, field: &str) -> bool {
    let keys: Vec<&str> = path
        .0
        .iter()
        .filter_map(|s| match s {
            Segment::Key(k) => Some(k.as_str()),
            Segment::Index(_) => None,
        })
        .collect();
    let required: &[&str] = match keys.as_slice() {
        [] => &["name", "time", "plant", "reference"],
        ["time"] => &["dt", "steps"],
        ["plant"] => &["nominal", "actual"],
        ["initial_input"] => &["kind"],
        ["initial_input", "waypoints"] => &["step", "position"],
        ["sweep"] => &["axis"],
        ["sweep", "axis"] => &["key"],
        _ => &[],
    };
    required.contains(&field)
}
