//! Sparse matrices for the QP data, from dense faer matrices or from triplets.
//!
//! ```
//! use ilc_opt::QpMatrix;
//! let dense = faer::mat![[2.0, 0.0], [0.0, 3.0]];
//! let a = QpMatrix::from_dense(dense.as_ref());
//! let b = QpMatrix::from_triplets(2, 2, &[(0, 0, 2.0), (1, 1, 1.0), (1, 1, 2.0)])?; // repeats add up
//! assert_eq!((a.nrows(), a.ncols(), a.nnz()), (2, 2, 2));
//! assert_eq!(a.to_dense(), b.to_dense());
//! # Ok::<(), ilc_opt::OptError>(())
//! ```
use crate::OptError;
use clarabel::algebra::CscMatrix;
use faer::{Mat, MatRef};
use ilc_model::DimensionError;

/// A sparse matrix (compressed sparse column) holding QP data: P, A_eq or A_ineq.
///
/// Exact zeros of a dense input are not stored. The entries are checked for finiteness when
/// a [`crate::QpSolver`] is built, where the error can name the matrix's role.
#[derive(Debug, Clone)]
pub struct QpMatrix {
    pub(crate) csc: CscMatrix<f64>,
}

impl QpMatrix {
    /// From `(row, col, value)` triplets in any order; repeated positions are summed.
    ///
    /// # Errors
    /// [`OptError::Dimension`] for an index outside `nrows × ncols` (the rows or columns the
    /// triplets span exceed the matrix's).
    pub fn from_triplets(
        nrows: usize,
        ncols: usize,
        entries: &[(usize, usize, f64)],
    ) -> Result<Self, OptError> {
        let spans = [
            (
                "rows spanned by the triplets",
                nrows,
                entries.iter().map(|e| e.0 + 1).max(),
            ),
            (
                "columns spanned by the triplets",
                ncols,
                entries.iter().map(|e| e.1 + 1).max(),
            ),
        ];
        for (what, expected, needed) in spans {
            let found = needed.unwrap_or(0);
            if found > expected {
                return Err(DimensionError {
                    what,
                    expected,
                    found,
                }
                .into());
            }
        }
        let rows = entries.iter().map(|e| e.0).collect();
        let cols = entries.iter().map(|e| e.1).collect();
        let vals = entries.iter().map(|e| e.2).collect();
        Ok(Self {
            csc: CscMatrix::new_from_triplets(nrows, ncols, rows, cols, vals),
        })
    }

    /// From a dense faer matrix; exact zeros are dropped.
    pub fn from_dense(m: MatRef<'_, f64>) -> Self {
        let (nrows, ncols) = (m.nrows(), m.ncols());
        let mut colptr = Vec::with_capacity(ncols + 1);
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        colptr.push(0);
        for j in 0..ncols {
            for i in 0..nrows {
                let v = m[(i, j)];
                if v != 0.0 {
                    rowval.push(i);
                    nzval.push(v);
                }
            }
            colptr.push(nzval.len());
        }
        Self {
            csc: CscMatrix::new(nrows, ncols, colptr, rowval, nzval),
        }
    }

    /// An `nrows × ncols` matrix without entries.
    pub fn zeros(nrows: usize, ncols: usize) -> Self {
        Self {
            csc: CscMatrix::zeros((nrows, ncols)),
        }
    }

    /// Number of rows.
    pub fn nrows(&self) -> usize {
        self.csc.m
    }

    /// Number of columns.
    pub fn ncols(&self) -> usize {
        self.csc.n
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.csc.nzval.len()
    }

    /// A dense copy (for tests and small problems).
    pub fn to_dense(&self) -> Mat<f64> {
        let mut m = Mat::zeros(self.nrows(), self.ncols());
        for (i, j, v) in self.entries() {
            m[(i, j)] += v;
        }
        m
    }

    /// The stored entries as `(row, col, value)`, column by column.
    pub(crate) fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.csc.n).flat_map(move |j| {
            (self.csc.colptr[j]..self.csc.colptr[j + 1])
                .map(move |k| (self.csc.rowval[k], j, self.csc.nzval[k]))
        })
    }

    /// The value at `(i, j)`, zero when not stored (indices must be in range).
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        self.csc.get_entry((i, j)).unwrap_or(0.0)
    }

    pub(crate) fn check_finite(&self, what: &'static str) -> Result<(), OptError> {
        match self.entries().find(|e| !e.2.is_finite()) {
            Some((row, col, value)) => Err(OptError::NonFinite {
                what,
                row,
                col,
                value,
            }),
            None => Ok(()),
        }
    }
}
