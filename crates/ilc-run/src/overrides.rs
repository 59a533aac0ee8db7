//! `--set KEY=VALUE` and sweep points: edits of the parsed TOML tree before validation, so
//! any key can be overridden and any numeric key swept.
use crate::source::{KeyPath, Segment};

/// A `--set` value: an integer, a float, a boolean or a string.
pub fn parse_scalar(text: &str) -> toml::Value {
    if let Ok(i) = text.parse::<i64>() {
        return toml::Value::Integer(i);
    }
    if let Ok(f) = text.parse::<f64>() {
        return toml::Value::Float(f);
    }
    match text {
        "true" => toml::Value::Boolean(true),
        "false" => toml::Value::Boolean(false),
        _ => toml::Value::String(text.trim_matches('"').to_string()),
    }
}

/// A swept number as a TOML value (integral values become integers, so integer keys such as
/// `time.steps` can be swept too).
pub fn number_value(v: f64) -> toml::Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 {
        toml::Value::Integer(v as i64)
    } else {
        toml::Value::Float(v)
    }
}

/// Top-level tables whose every key has a default: `--set` creates them when the config has
/// none (`--set guard.enabled=true` guards a config that never mentions the machine).
const OPTIONAL_TABLES: &[&str] = &["guard"];

/// Sets `key` (e.g. `plant.actual.velocity_gain`, `run[1].q`, `run[ilc-lqr].q`) in the tree.
/// The parent must exist (or be one of the optional tables, `guard`); the key itself may be
/// new (validation rejects unknown keys).
///
/// # Errors
/// A message when the path does not lead to a table.
pub fn set_key(tree: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    if let Some((table, _)) = key.split_once('.') {
        if OPTIONAL_TABLES.contains(&table) && !tree.contains_key(table) {
            tree.insert(table.to_string(), toml::Value::Table(toml::Table::new()));
        }
    }
    let path = parse_path(key, tree)?;
    let (last, parents) = path.0.split_last().ok_or_else(|| "empty key".to_string())?;
    let mut root = toml::Value::Table(std::mem::take(tree));
    let result = set_in(&mut root, parents, last, value, key);
    if let toml::Value::Table(t) = root {
        *tree = t;
    }
    result
}

fn set_in(
    root: &mut toml::Value,
    parents: &[Segment],
    last: &Segment,
    value: toml::Value,
    key: &str,
) -> Result<(), String> {
    let mut node = root;
    for seg in parents {
        node = match seg {
            Segment::Key(k) => node
                .as_table_mut()
                .and_then(|t| t.get_mut(k))
                .ok_or_else(|| format!("no table `{k}` in the config"))?,
            Segment::Index(i) => node
                .as_array_mut()
                .and_then(|a| a.get_mut(*i))
                .ok_or_else(|| format!("no entry [{i}]"))?,
        };
    }
    match last {
        Segment::Key(k) => {
            let t = node
                .as_table_mut()
                .ok_or_else(|| format!("`{key}`: parent is not a table"))?;
            t.insert(k.clone(), value);
        }
        Segment::Index(i) => {
            let a = node
                .as_array_mut()
                .ok_or_else(|| format!("`{key}`: parent is not an array"))?;
            let slot = a.get_mut(*i).ok_or_else(|| format!("no entry [{i}]"))?;
            *slot = value;
        }
    }
    Ok(())
}

/// Parses a key path, resolving `run[NAME]` to the index of the run with that name.
fn parse_path(key: &str, tree: &toml::Table) -> Result<KeyPath, String> {
    // `run[ilc-lqr]` → `run[2]`
    let mut text = key.to_string();
    if let (Some(open), Some(close)) = (text.find('['), text.find(']')) {
        let inner = &text[open + 1..close];
        if inner.parse::<usize>().is_err() {
            let table = &text[..open];
            let idx = tree
                .get(table)
                .and_then(|v| v.as_array())
                .and_then(|a| {
                    a.iter()
                        .position(|r| r.get("name").and_then(|n| n.as_str()) == Some(inner))
                })
                .ok_or_else(|| format!("no `[[{table}]]` named {inner:?}"))?;
            text = format!("{table}[{idx}]{}", &text[close + 1..]);
        }
    }
    KeyPath::parse(&text).ok_or_else(|| format!("not a key path: {key:?}"))
}
