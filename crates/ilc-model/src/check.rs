//! Validation helpers shared by the constructors.
use crate::ModelError;
use faer::MatRef;

pub(crate) fn finite_mat(what: &'static str, m: MatRef<'_, f64>) -> Result<(), ModelError> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let value = m[(i, j)];
            if !value.is_finite() {
                return Err(ModelError::NonFinite {
                    what,
                    row: i,
                    col: j,
                    value,
                });
            }
        }
    }
    Ok(())
}

pub(crate) fn finite_slice(what: &'static str, v: &[f64]) -> Result<(), ModelError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(ModelError::NonFinite {
            what,
            row: i,
            col: 0,
            value: v[i],
        }),
        None => Ok(()),
    }
}

pub(crate) fn len(what: &'static str, v: &[f64], expected: usize) -> Result<(), ModelError> {
    Ok(crate::check_len(what, v, expected)?)
}

pub(crate) fn shape(
    what: &'static str,
    m: MatRef<'_, f64>,
    rows: usize,
    cols: usize,
) -> Result<(), ModelError> {
    if m.nrows() == rows && m.ncols() == cols {
        Ok(())
    } else {
        Err(ModelError::Dimension {
            what,
            rows: m.nrows(),
            cols: m.ncols(),
            expected: format!("{rows}×{cols}"),
        })
    }
}
