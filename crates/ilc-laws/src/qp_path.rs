//! The seed-faithful QP path of ILC-QP (filled in on top of ilc-opt).
use crate::LawError;
use faer::MatRef;

/// min ΔuᵀΔu s.t. G Δu = e, solved by an interior-point QP each iteration.
pub(crate) struct EqualityQp;

impl EqualityQp {
    pub(crate) fn new(_g: MatRef<'_, f64>) -> Result<Self, LawError> {
        Err(LawError::Unsupported("the QP path is not available yet".into()))
    }
    pub(crate) fn solve(&mut self, _e: &[f64], _du: &mut [f64]) -> Result<u32, LawError> {
        Err(LawError::Unsupported("the QP path is not available yet".into()))
    }
}
