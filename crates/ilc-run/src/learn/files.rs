//! The signal files of an `ilc learn` folder: inputs written by `ilc learn` (CSV with a time
//! column, and `.npy`), measured outputs dropped by the user (CSV like a `kind = "csv"`
//! reference: a header row, one row per output step, one column per output, optionally after
//! a `t` column).
//!
//! Every file `ilc learn` writes starts with a comment line
//! `# ilc learn: fingerprint=<16 hex> run=<name> input=<stem>`. An output file that carries
//! such a line (the machine script copied it from the input) is checked against it: a
//! measurement from another folder, config or run, or of another input, is refused.
use std::fmt::Write as _;
use std::path::Path;

/// The comment line of the files of folder `fingerprint`, run `run`, for input `stem`.
pub fn tag_line(fingerprint: &str, run: &str, stem: &str) -> String {
    format!("# ilc learn: fingerprint={fingerprint} run={run} input={stem}")
}

/// The values of `key=` in the `# ilc learn:` comment lines of a file.
fn tag_value<'a>(comments: &'a [String], key: &str) -> Option<&'a str> {
    let prefix = format!("{key}=");
    comments
        .iter()
        .filter_map(|c| c.strip_prefix("# ilc learn:"))
        .flat_map(str::split_whitespace)
        .find_map(|w| w.strip_prefix(prefix.as_str()))
}

/// The CSV of a lifted input `u` (N × m, row-major): the tag, a note on what to do with it,
/// a header `t,u1,…,um`, then one row per input step with t = i·dt. Numbers are written in
/// the shortest form that reads back exactly.
#[allow(clippy::too_many_arguments)]
pub fn input_csv(
    tag: &str,
    output_name: &str,
    u: &[f64],
    m: usize,
    dt: f64,
    output_rows: usize,
    p: usize,
    first_output_step: usize,
) -> Vec<u8> {
    let mut s = String::new();
    let _ = writeln!(s, "{tag}");
    let _ = writeln!(
        s,
        "# Run this input on the machine (one row per input step, t in seconds) and save the measured output as {output_name}: a header row, then {output_rows} rows (output steps {first_output_step}..{}) of {p} column{} (one per output), optionally after a `t` column. Copy the first line into it so that `ilc learn step` can check where it belongs.",
        first_output_step + output_rows.saturating_sub(1),
        if p == 1 { "" } else { "s" }
    );
    s.push('t');
    for j in 1..=m {
        let _ = write!(s, ",u{j}");
    }
    s.push('\n');
    for (i, row) in u.chunks(m.max(1)).enumerate() {
        let _ = write!(s, "{:?}", i as f64 * dt);
        for v in row {
            let _ = write!(s, ",{v:?}");
        }
        s.push('\n');
    }
    s.into_bytes()
}

/// A signal file read: its values (row-major, rows × cols) and its comment lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    /// Row-major values, the time column dropped.
    pub values: Vec<f64>,
    /// The `#` lines.
    pub comments: Vec<String>,
}

/// Reads a signal CSV of `rows` × `cols` numbers (plus an optional first column `t` or
/// `time`). `what` describes a row for messages (e.g. "output step"). Errors name the
/// file, the line and the column, and say what was expected.
///
/// # Errors
/// An unreadable file, no header, the wrong number of rows or columns, a cell that is not a
/// finite number.
pub fn read_signal(file: &Path, rows: usize, cols: usize, what: &str) -> Result<Signal, String> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let text = std::fs::read_to_string(file).map_err(|e| format!("{}: cannot read: {e}", name))?;
    let comments: Vec<String> = text
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with('#'))
        .map(str::to_string)
        .collect();
    let mut reader = ::csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(::csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| format!("{name}: {e}"))?
        .iter()
        .map(str::to_string)
        .collect();
    let expected = format!(
        "{cols} column{} (one per {}), optionally after a `t` column",
        if cols == 1 { "" } else { "s" },
        if what.contains("input") {
            "input"
        } else {
            "output"
        }
    );
    if headers.is_empty() || headers.iter().all(|h| h.is_empty()) {
        return Err(format!(
            "{name}: empty: expected a header row, then {rows} rows of {expected}"
        ));
    }
    if headers.iter().all(|h| h.parse::<f64>().is_ok()) {
        return Err(format!(
            "{name}: line 1 is numbers, not a header row: expected a header row (e.g. `t,y1,y2`), then {rows} rows of {expected}"
        ));
    }
    let timed = matches!(headers[0].to_ascii_lowercase().as_str(), "t" | "time");
    if headers.len() != cols + usize::from(timed) {
        return Err(format!(
            "{name}: {} column{} ({}), expected {expected}",
            headers.len(),
            if headers.len() == 1 { "" } else { "s" },
            headers.join(", ")
        ));
    }
    let skip = usize::from(timed);
    let mut values = Vec::with_capacity(rows * cols);
    let mut n = 0;
    for record in reader.records() {
        let record = record.map_err(|e| format!("{name}: {e}"))?;
        let line = record.position().map_or(0, |p| p.line());
        n += 1;
        if n > rows {
            continue;
        }
        if record.len() != headers.len() {
            return Err(format!(
                "{name}: line {line}: {} values, expected {} (as the header)",
                record.len(),
                headers.len()
            ));
        }
        for j in skip..headers.len() {
            let cell = &record[j];
            let col = format!("column {} (`{}`)", j + 1, headers[j]);
            let v: f64 = cell
                .parse()
                .map_err(|_| format!("{name}: line {line}, {col}: not a number: {cell:?}"))?;
            if !v.is_finite() {
                return Err(format!(
                    "{name}: line {line}, {col}: not finite: {cell} (a measurement must be a finite number)"
                ));
            }
            values.push(v);
        }
    }
    if n != rows {
        return Err(format!(
            "{name}: {n} data rows, expected {rows} (one per {what})"
        ));
    }
    Ok(Signal { values, comments })
}

/// Reads a measured output saved by numpy (`np.save`): float64, C order, shape (rows, cols)
/// or (rows·cols,), finite. It has no tag line, so nothing checks where it belongs.
///
/// # Errors
/// An unreadable or malformed file, another dtype, Fortran order, the wrong shape, a
/// non-finite value.
pub fn read_npy(file: &Path, rows: usize, cols: usize) -> Result<Vec<f64>, String> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let bytes = std::fs::read(file).map_err(|e| format!("{name}: cannot read: {e}"))?;
    let npy =
        npyz::NpyFile::new(&bytes[..]).map_err(|e| format!("{name}: not a .npy file: {e}"))?;
    let shape: Vec<u64> = npy.shape().to_vec();
    let (r, c) = (rows as u64, cols as u64);
    if shape != [r, c] && shape != [r * c] {
        let shown: Vec<String> = shape.iter().map(u64::to_string).collect();
        return Err(format!(
            "{name}: shape ({}{}), expected ({rows}, {cols}) (one row per output step, one column per output)",
            shown.join(", "),
            if shown.len() == 1 { "," } else { "" }
        ));
    }
    if npy.order() != npyz::Order::C && shape.len() == 2 && rows > 1 && cols > 1 {
        return Err(format!(
            "{name}: Fortran order; save a C-ordered array (np.ascontiguousarray)"
        ));
    }
    let values = npy
        .into_vec::<f64>()
        .map_err(|e| format!("{name}: expected float64 numbers: {e}"))?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "{name}: row {}, column {}: not finite: {} (a measurement must be a finite number)",
            i / cols.max(1) + 1,
            i % cols.max(1) + 1,
            values[i]
        ));
    }
    Ok(values)
}

/// Checks the `# ilc learn:` tag of an output file, if it has one, against the folder's
/// `fingerprint` and the input `stem` it should be the output of.
///
/// # Errors
/// A tag from another folder, config or run, or naming another input.
pub fn check_tag(name: &str, s: &Signal, fingerprint: &str, stem: &str) -> Result<(), String> {
    if let Some(fp) = tag_value(&s.comments, "fingerprint") {
        if fp != fingerprint {
            return Err(format!(
                "{name}: fingerprint={fp} is not this folder's ({fingerprint}): it was measured for another config or run; put it in its own folder"
            ));
        }
    }
    if let Some(input) = tag_value(&s.comments, "input") {
        if input != stem {
            return Err(format!(
                "{name}: its `# ilc learn:` line says it is the output of {input}.csv, not of {stem}.csv"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn input_reads_back_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let u = [0.1, -1.0 / 3.0, 1e-300, 2.5e17, -0.0, 7.0];
        let text = input_csv(
            &tag_line("00ff", "r", "u_000"),
            "y_000.csv",
            &u,
            2,
            0.05,
            4,
            1,
            1,
        );
        let p = dir.path().join("u_000.csv");
        std::fs::write(&p, text).unwrap();
        let s = read_signal(&p, 3, 2, "input step").unwrap();
        assert_eq!(s.values.len(), u.len());
        for (a, b) in s.values.iter().zip(&u) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(tag_value(&s.comments, "fingerprint"), Some("00ff"));
        assert_eq!(tag_value(&s.comments, "input"), Some("u_000"));
    }

    #[test]
    fn bad_outputs_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let short = write(d, "y_000.csv", "a,b\n1,2\n");
        assert!(read_signal(&short, 2, 2, "output step")
            .unwrap_err()
            .contains("1 data rows, expected 2"));
        let nan = write(d, "y_001.csv", "t,a,b\n0,1,2\n1,NaN,2\n");
        let e = read_signal(&nan, 2, 2, "output step").unwrap_err();
        assert!(e.contains("line 3, column 2 (`a`): not finite"), "{e}");
        let cols = write(d, "y_002.csv", "a,b,c\n1,2,3\n");
        let e = read_signal(&cols, 1, 2, "output step").unwrap_err();
        assert!(e.contains("3 columns (a, b, c), expected 2 columns"), "{e}");
        let bare = write(d, "y_003.csv", "1,2\n3,4\n");
        let e = read_signal(&bare, 2, 2, "output step").unwrap_err();
        assert!(e.contains("not a header row"), "{e}");
        let ok = write(
            d,
            "y_004.csv",
            "# ilc learn: fingerprint=abc run=x input=u_004\nt,a\n0,1\n",
        );
        let s = read_signal(&ok, 1, 1, "output step").unwrap();
        assert_eq!(s.values, vec![1.0]);
        assert!(check_tag("y_004.csv", &s, "abc", "u_004").is_ok());
        assert!(check_tag("y_004.csv", &s, "abd", "u_004")
            .unwrap_err()
            .contains("fingerprint=abc is not this folder's (abd)"));
        assert!(check_tag("y_004.csv", &s, "abc", "u_005")
            .unwrap_err()
            .contains("output of u_004.csv, not of u_005.csv"));
    }
}
