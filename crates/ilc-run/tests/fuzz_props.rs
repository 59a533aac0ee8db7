//! The parser and validator (`schema::load_str`, the library entry point `ilc run` and
//! `ilc check` use) never panic: on arbitrary text, and on randomly mutated copies of every
//! config in `configs/`. The same entry point is the cargo-fuzz target in
//! `crates/ilc-run/fuzz` (see docs/fuzzing.md).
mod common;

use proptest::prelude::*;
use std::path::{Path, PathBuf};

/// Every config of `configs/` with its text.
fn configs() -> Vec<(PathBuf, String)> {
    common::config_files()
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            (p, text)
        })
        .collect()
}

/// Replacements that hit the validator's corners: TOML's special floats, signs, zero,
/// huge numbers, wrong types, brackets.
const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "+nan",
    "0",
    "0.0",
    "-1",
    "-0.0",
    "1e308",
    "1e-320",
    "1e999",
    "18446744073709551616",
    "\"x\"",
    "[]",
    "[[]]",
    "{}",
    "true",
    "[1.0]",
    "[[1.0, 2.0], [3.0]]",
    "=",
    "[",
    "]",
    "\n[[run]]\n",
    "\n[sweep]\n",
    "\"",
    "#",
    "\u{0}",
    "é",
    "=\n",
];

#[derive(Debug, Clone)]
enum Edit {
    /// Replace the number/word at a byte position with a token.
    Token(usize, usize),
    /// Delete a range.
    Delete(usize, usize),
    /// Insert a character.
    Insert(usize, char),
    /// Duplicate a line.
    DupLine(usize),
    /// Drop a line.
    DropLine(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(p, t)| Edit::Token(p, t)),
        (any::<usize>(), 1usize..40).prop_map(|(p, n)| Edit::Delete(p, n)),
        (any::<usize>(), any::<char>()).prop_map(|(p, c)| Edit::Insert(p, c)),
        any::<usize>().prop_map(Edit::DupLine),
        any::<usize>().prop_map(Edit::DropLine),
    ]
}

fn boundary(s: &str, p: usize) -> usize {
    let mut p = p % (s.len() + 1);
    while !s.is_char_boundary(p) {
        p -= 1;
    }
    p
}

fn apply(text: &str, e: &Edit) -> String {
    let mut s = text.to_string();
    match e {
        Edit::Token(p, t) => {
            let a = boundary(&s, *p);
            // the token (number, word) starting at a
            let len = s[a..]
                .find(|c: char| !(c.is_ascii_alphanumeric() || ".-+_".contains(c)))
                .unwrap_or(s.len() - a);
            s.replace_range(a..a + len, TOKENS[*t]);
        }
        Edit::Delete(p, n) => {
            let a = boundary(&s, *p);
            let b = boundary(&s, (a + n).min(s.len()));
            if b > a {
                s.replace_range(a..b, "");
            }
        }
        Edit::Insert(p, c) => {
            let a = boundary(&s, *p);
            s.insert(a, *c);
        }
        Edit::DupLine(i) | Edit::DropLine(i) => {
            let mut lines: Vec<&str> = s.lines().collect();
            if !lines.is_empty() {
                let i = i % lines.len();
                if matches!(e, Edit::DupLine(_)) {
                    lines.insert(i, lines[i]);
                } else {
                    lines.remove(i);
                }
            }
            s = lines.join("\n");
        }
    }
    s
}

fn check(path: &Path, text: String) {
    // Ok or a located error: never a panic. An error's Display is one line.
    if let Err(e) = ilc_run::schema::load_str(path, text) {
        let shown = e.to_string();
        assert!(!shown.is_empty());
        assert!(!e.key.is_empty());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,400}") {
        check(Path::new("fuzz.toml"), text);
    }

    #[test]
    fn toml_like_text_never_panics(text in r#"([a-z_\[\]\.=" ,0-9\-+{}#\n]|nan|inf|\[\[run\]\]|kind = ){0,200}"#) {
        check(Path::new("fuzz.toml"), text);
    }

    #[test]
    fn mutated_configs_never_panic(
        which in 0usize..64,
        edits in proptest::collection::vec(edit(), 1..6),
    ) {
        let all = configs();
        let (path, text) = &all[which % all.len()];
        let mut t = text.clone();
        for e in &edits {
            t = apply(&t, e);
        }
        check(path, t);
    }
}
