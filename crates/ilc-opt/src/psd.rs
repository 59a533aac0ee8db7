//! Checks on the Hessian P that clarabel does not make: symmetry and positive semidefiniteness.
//!
//! ```
//! use ilc_opt::{OptError, QpMatrix, QpProblem, QpSettings, QpSolver};
//! // [[1, 2], [2, 1]] has eigenvalues 3 and −1.
//! let p = QpMatrix::from_dense(faer::mat![[1.0, 2.0], [2.0, 1.0]].as_ref());
//! match QpSolver::new(&QpProblem::new(p, vec![0.0; 2]), &QpSettings::default()) {
//!     Err(OptError::NotPositiveSemidefinite { min_eigenvalue, .. }) => {
//!         assert!((min_eigenvalue + 1.0).abs() < 1e-12)
//!     }
//!     other => panic!("expected a PSD error, got {other:?}"),
//! }
//! ```
use crate::{OptError, QpMatrix};
use faer::{Mat, Side};

/// Relative tolerance of the symmetry check: |P_ij − P_ji| ≤ `SYMMETRY_TOL` · max |P|.
pub(crate) const SYMMETRY_TOL: f64 = 1e-10;
/// Relative tolerance of the PSD check: λ_min ≥ −`PSD_TOL` · max |λ| of the block.
pub(crate) const PSD_TOL: f64 = 1e-10;

/// Checks that `p` is symmetric and returns its (averaged) upper triangle.
pub(crate) fn symmetric_upper(p: &QpMatrix, what: &'static str) -> Result<QpMatrix, OptError> {
    let scale = p.entries().fold(0.0_f64, |m, e| m.max(e.2.abs()));
    let mut worst = (0, 0, 0.0_f64);
    for (i, j, v) in p.entries() {
        if i != j {
            let d = (v - p.get(j, i)).abs();
            if d > worst.2 {
                worst = (i, j, d);
            }
        }
    }
    if worst.2 > SYMMETRY_TOL * scale {
        return Err(OptError::NotSymmetric {
            what,
            row: worst.0,
            col: worst.1,
            difference: worst.2,
        });
    }
    let upper: Vec<_> = p
        .entries()
        .map(|(i, j, v)| {
            if i == j {
                (i, j, v)
            } else {
                (i.min(j), i.max(j), 0.5 * v)
            }
        })
        .collect();
    QpMatrix::from_triplets(p.nrows(), p.ncols(), &upper)
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Checks that the symmetric matrix whose upper triangle is `upper` is PSD.
///
/// The sparsity graph of P splits into connected components; P is PSD if and only if every
/// component's principal block is (rows without entries contribute zero eigenvalues). Blocks
/// of 1 or 2 variables are checked in closed form, blocks of size ≤ `max_block` by a dense
/// eigenvalue decomposition; larger blocks only by the necessary conditions P_ii ≥ 0 and
/// P_ij² ≤ P_ii·P_jj.
pub(crate) fn check_psd(upper: &QpMatrix, max_block: usize) -> Result<(), OptError> {
    let n = upper.ncols();
    let mut parent: Vec<usize> = (0..n).collect();
    let mut used = vec![false; n];
    for (i, j, _) in upper.entries() {
        used[i] = true;
        used[j] = true;
        let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
        if ri != rj {
            parent[ri] = rj;
        }
    }
    // Members of each component, in index order.
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in (0..n).filter(|&i| used[i]) {
        let r = find(&mut parent, i);
        members[r].push(i);
    }
    let mut local = vec![usize::MAX; n];
    let mut block_entries: Vec<Vec<(usize, usize, f64)>> = vec![Vec::new(); n];
    for (i, j, v) in upper.entries() {
        let r = find(&mut parent, i);
        block_entries[r].push((i, j, v));
    }
    for r in 0..n {
        let idx = &members[r];
        if idx.is_empty() {
            continue;
        }
        let entries = &block_entries[r];
        if idx.len() <= 2 {
            // Closed form for 1×1 and 2×2 blocks (the common diagonal / small-W case).
            let (i, j) = (idx[0], idx[idx.len() - 1]);
            let (a, c, b) = (upper.get(i, i), upper.get(j, j), upper.get(i, j));
            let root = (0.25 * (a - c) * (a - c) + b * b).sqrt();
            let (lmin, lmax) = (0.5 * (a + c) - root, 0.5 * (a + c) + root);
            let scale = lmin.abs().max(lmax.abs());
            if lmin < -PSD_TOL * scale {
                return Err(OptError::NotPositiveSemidefinite {
                    min_eigenvalue: lmin,
                    tolerance: PSD_TOL * scale,
                    block_size: idx.len(),
                });
            }
        } else if idx.len() <= max_block {
            for (k, &i) in idx.iter().enumerate() {
                local[i] = k;
            }
            let k = idx.len();
            let mut m = Mat::<f64>::zeros(k, k);
            for &(i, j, v) in entries {
                m[(local[i], local[j])] += v;
                if i != j {
                    m[(local[j], local[i])] += v;
                }
            }
            let eig = m
                .self_adjoint_eigenvalues(Side::Lower)
                .map_err(|_| OptError::Backend("eigenvalues of P did not converge".into()))?;
            let scale = eig.iter().fold(0.0_f64, |a, l| a.max(l.abs()));
            let min = eig.first().copied().unwrap_or(0.0);
            if min < -PSD_TOL * scale {
                return Err(OptError::NotPositiveSemidefinite {
                    min_eigenvalue: min,
                    tolerance: PSD_TOL * scale,
                    block_size: k,
                });
            }
        } else {
            let diag = |i: usize| upper.get(i, i);
            let scale = idx.iter().fold(0.0_f64, |a, &i| a.max(diag(i).abs()));
            for &(i, j, v) in entries {
                let (pii, pjj) = (diag(i), diag(j));
                let bad_diag = pii.min(pjj) < -PSD_TOL * scale;
                let bad_minor = i != j && v * v > pii * pjj * (1.0 + PSD_TOL) + PSD_TOL * scale;
                if bad_diag || bad_minor {
                    // The 2×2 principal minor's smaller eigenvalue certifies indefiniteness.
                    let (a, c, b) = (pii, pjj, if i == j { 0.0 } else { v });
                    let lmin = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
                    return Err(OptError::NotPositiveSemidefinite {
                        min_eigenvalue: lmin,
                        tolerance: PSD_TOL * scale,
                        block_size: idx.len(),
                    });
                }
            }
        }
    }
    Ok(())
}
