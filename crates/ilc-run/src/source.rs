//! Where things are in a config file: byte offsets → line:column, key paths → spans.
//!
//! `toml`'s own errors carry a byte span; validation errors found after deserializing carry a
//! key path (`run[1].q`). Both are turned into `file:line:col: key: message` here, with the
//! spans of a `toml_edit` parse of the same text.
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml_edit::{ImDocument, Item, Table, Value};

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    /// A key of a table.
    Key(String),
    /// An index into an array or array of tables (0-based).
    Index(usize),
}

/// A key path such as `run[1].q`, as used in messages and in `--set`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeyPath(pub Vec<Segment>);

impl KeyPath {
    /// The empty path (the whole file).
    pub fn root() -> Self {
        Self(Vec::new())
    }
    /// This path with a key appended.
    pub fn key(&self, k: &str) -> Self {
        let mut v = self.0.clone();
        v.push(Segment::Key(k.to_string()));
        Self(v)
    }
    /// This path with an index appended.
    pub fn index(&self, i: usize) -> Self {
        let mut v = self.0.clone();
        v.push(Segment::Index(i));
        Self(v)
    }
    /// Parses `a.b[2].c` (quoted keys are not supported; `a.b.2.c` is not an index).
    pub fn parse(text: &str) -> Option<Self> {
        let mut out = Vec::new();
        for part in text.split('.') {
            let (name, mut rest) = match part.find('[') {
                Some(i) => (&part[..i], &part[i..]),
                None => (part, ""),
            };
            if name.is_empty() {
                return None;
            }
            out.push(Segment::Key(name.to_string()));
            while let Some(stripped) = rest.strip_prefix('[') {
                let end = stripped.find(']')?;
                out.push(Segment::Index(stripped[..end].trim().parse().ok()?));
                rest = &stripped[end + 1..];
            }
            if !rest.is_empty() {
                return None;
            }
        }
        (!out.is_empty()).then_some(Self(out))
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for seg in &self.0 {
            match seg {
                Segment::Key(k) => {
                    if !first {
                        f.write_str(".")?;
                    }
                    f.write_str(k)?;
                }
                Segment::Index(i) => write!(f, "[{i}]")?,
            }
            first = false;
        }
        if first {
            f.write_str("(file)")?;
        }
        Ok(())
    }
}

/// A config file's text with its `toml_edit` spans.
#[derive(Debug, Clone)]
pub struct Source {
    path: PathBuf,
    text: String,
    doc: Option<ImDocument<String>>,
}

impl Source {
    /// Wraps the text read from `path`.
    pub fn new(path: &Path, text: String) -> Self {
        let doc = ImDocument::parse(text.clone()).ok();
        Self {
            path: path.to_path_buf(),
            text,
            doc,
        }
    }
    /// The file's path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let before = self.text.get(..offset).unwrap_or("");
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let col = before[line_start..].chars().count() + 1;
        (line, col)
    }

    /// `file:line:col` for a byte offset.
    pub fn location(&self, offset: usize) -> String {
        let (l, c) = self.line_col(offset);
        format!("{}:{l}:{c}", self.path.display())
    }

    /// `file:line:col` of a key path (the key itself when present, else the nearest existing
    /// parent), or just `file`.
    pub fn locate(&self, path: &KeyPath) -> String {
        match self.span_of(path) {
            Some(span) => self.location(span.start),
            None => self.path.display().to_string(),
        }
    }

    /// The span of the deepest existing prefix of `path`: a key's span for a key segment,
    /// the element's span for an index.
    pub fn span_of(&self, path: &KeyPath) -> Option<Range<usize>> {
        self.span_in(path, false)
    }

    /// `file:line:col` of the value at `path` when the whole path is in the file (for type
    /// errors), else as [`Source::locate`].
    pub fn locate_value(&self, path: &KeyPath) -> String {
        match self.span_in(path, true) {
            Some(span) => self.location(span.start),
            None => self.locate(path),
        }
    }

    /// As [`Source::span_of`]; with `value`, the value's span for the last key when the
    /// whole path exists (None otherwise).
    fn span_in(&self, path: &KeyPath, value: bool) -> Option<Range<usize>> {
        let doc = self.doc.as_ref()?;
        let last = path.0.len().saturating_sub(1);
        let mut best: Option<Range<usize>> = None;
        let mut node = Node::Table(doc.as_table());
        for (depth, seg) in path.0.iter().enumerate() {
            let want_value = value && depth == last;
            let (span, next) = match (seg, node) {
                (Segment::Key(k), Node::Table(t)) => match t.get_key_value(k) {
                    Some((_, item)) if want_value => (item.span(), Node::from_item(item)),
                    Some((key, item)) => {
                        (key.span().or_else(|| item.span()), Node::from_item(item))
                    }
                    None if value => return None,
                    None => break,
                },
                (Segment::Key(k), Node::Inline(t)) => match t.get_key_value(k) {
                    Some((_, item)) if want_value => (item.span(), Node::from_item(item)),
                    Some((key, item)) => {
                        (key.span().or_else(|| item.span()), Node::from_item(item))
                    }
                    None if value => return None,
                    None => break,
                },
                (Segment::Index(i), Node::Tables(ts)) => match ts.get(*i) {
                    Some(t) => (t.span(), Node::Table(t)),
                    None if value => return None,
                    None => break,
                },
                (Segment::Index(i), Node::Array(a)) => match a.get(*i) {
                    Some(v) => (v.span(), Node::from_value(v)),
                    None if value => return None,
                    None => break,
                },
                _ if value => return None,
                _ => break,
            };
            if span.is_some() {
                best = span;
            }
            node = next;
        }
        best
    }

    /// Whether the table (or inline table) at `path` has `key`; None when `path` is not a
    /// table of the file (or the file does not parse).
    pub fn table_has(&self, path: &KeyPath, key: &str) -> Option<bool> {
        let doc = self.doc.as_ref()?;
        let mut node = Node::Table(doc.as_table());
        for seg in &path.0 {
            node = match (seg, node) {
                (Segment::Key(k), Node::Table(t)) => Node::from_item(t.get(k)?),
                (Segment::Key(k), Node::Inline(t)) => Node::from_value(t.get(k)?),
                (Segment::Index(i), Node::Tables(ts)) => Node::Table(ts.get(*i)?),
                (Segment::Index(i), Node::Array(a)) => Node::from_value(a.get(*i)?),
                _ => return None,
            };
        }
        match node {
            Node::Table(t) => Some(t.contains_key(key)),
            Node::Inline(t) => Some(t.contains_key(key)),
            _ => None,
        }
    }

    /// The deepest key path whose key or value contains byte `offset` (for `toml`'s errors).
    pub fn path_at(&self, offset: usize) -> KeyPath {
        let Some(doc) = self.doc.as_ref() else {
            return self.guess_path(offset);
        };
        let mut path = KeyPath::root();
        walk_table(doc.as_table(), offset, &mut path);
        path
    }
}

impl Source {
    /// For text that does not parse: the key on the line of `offset` (the text before `=`)
    /// under the last table header above it (`[[run]]` headers counted for the index).
    fn guess_path(&self, offset: usize) -> KeyPath {
        let offset = offset.min(self.text.len());
        let before = self.text.get(..offset).unwrap_or("");
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let line_end = self.text[line_start..]
            .find('\n')
            .map_or(self.text.len(), |i| line_start + i);
        let line = &self.text[line_start..line_end];
        let mut path = KeyPath::root();
        let mut counts: Vec<(String, usize)> = Vec::new();
        for l in self.text[..line_start].lines() {
            let l = l.trim();
            if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
                let name = name.trim().to_string();
                let n = match counts.iter_mut().find(|(k, _)| *k == name) {
                    Some((_, c)) => {
                        *c += 1;
                        *c
                    }
                    None => {
                        counts.push((name.clone(), 0));
                        0
                    }
                };
                path = KeyPath::parse(&name).map_or_else(KeyPath::root, |p| p.index(n));
            } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
                path = KeyPath::parse(name.trim()).unwrap_or_default();
            }
        }
        match line.split_once('=') {
            Some((k, _)) if !k.trim().is_empty() && !k.trim_start().starts_with('[') => {
                match KeyPath::parse(k.trim()) {
                    Some(kp) => {
                        let mut v = path.0;
                        v.extend(kp.0);
                        KeyPath(v)
                    }
                    None => path,
                }
            }
            _ => path,
        }
    }
}

#[derive(Clone, Copy)]
enum Node<'a> {
    Table(&'a Table),
    Inline(&'a toml_edit::InlineTable),
    Tables(&'a toml_edit::ArrayOfTables),
    Array(&'a toml_edit::Array),
    Leaf,
}

impl<'a> Node<'a> {
    fn from_item(item: &'a Item) -> Self {
        match item {
            Item::Table(t) => Node::Table(t),
            Item::ArrayOfTables(a) => Node::Tables(a),
            Item::Value(v) => Node::from_value(v),
            Item::None => Node::Leaf,
        }
    }
    fn from_value(v: &'a Value) -> Self {
        match v {
            Value::InlineTable(t) => Node::Inline(t),
            Value::Array(a) => Node::Array(a),
            _ => Node::Leaf,
        }
    }
}

fn contains(span: Option<Range<usize>>, offset: usize) -> bool {
    span.is_some_and(|s| s.start <= offset && offset < s.end.max(s.start + 1))
}

/// The span of a standard table body: from its header to the next header is not recorded by
/// toml_edit, so a table "contains" an offset when one of its entries does, or its header.
fn walk_table(t: &Table, offset: usize, path: &mut KeyPath) -> bool {
    for (k, item) in t.iter() {
        let key_span = t.key(k).and_then(|key| key.span());
        if walk_item(k, key_span, item, offset, path) {
            return true;
        }
    }
    false
}

fn walk_item(
    k: &str,
    key_span: Option<Range<usize>>,
    item: &Item,
    offset: usize,
    path: &mut KeyPath,
) -> bool {
    let here = path.key(k);
    match item {
        Item::Table(t) => {
            let mut inner = here.clone();
            if walk_table(t, offset, &mut inner) {
                *path = inner;
                return true;
            }
            if contains(t.span(), offset) || contains(key_span, offset) {
                *path = here;
                return true;
            }
            false
        }
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                let mut inner = here.index(i);
                if walk_table(t, offset, &mut inner) || contains(t.span(), offset) {
                    *path = inner;
                    return true;
                }
            }
            false
        }
        Item::Value(v) => {
            let mut inner = here.clone();
            if walk_value(v, offset, &mut inner) {
                *path = inner;
                return true;
            }
            if contains(key_span, offset) || contains(v.span(), offset) {
                *path = here;
                return true;
            }
            false
        }
        Item::None => false,
    }
}

fn walk_value(v: &Value, offset: usize, path: &mut KeyPath) -> bool {
    match v {
        Value::InlineTable(t) => {
            for (k, item) in t.iter() {
                let key_span = t.key(k).and_then(|key| key.span());
                let here = path.key(k);
                let mut inner = here.clone();
                if walk_value(item, offset, &mut inner) {
                    *path = inner;
                    return true;
                }
                if contains(key_span, offset) || contains(item.span(), offset) {
                    *path = here;
                    return true;
                }
            }
            false
        }
        Value::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                let mut inner = path.index(i);
                if walk_value(item, offset, &mut inner) || contains(item.span(), offset) {
                    *path = inner;
                    return true;
                }
            }
            false
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_paths_round_trip() {
        let p = KeyPath::parse("run[1].q").unwrap_or_default();
        assert_eq!(p.to_string(), "run[1].q");
        assert!(KeyPath::parse("a..b").is_none());
        assert!(KeyPath::parse("a[x]").is_none());
    }

    #[test]
    fn locates_keys_and_offsets() {
        let text = "name = \"x\"\n[[run]]\nkind = \"qp\"\n[[run]]\nq = -1.0\n".to_string();
        let s = Source::new(Path::new("f.toml"), text.clone());
        let p = KeyPath::parse("run[1].q").unwrap_or_default();
        assert_eq!(s.locate(&p), "f.toml:5:1");
        let off = text.find("-1.0").unwrap_or(0);
        assert_eq!(s.path_at(off).to_string(), "run[1].q");
    }
}
