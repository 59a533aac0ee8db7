//! placeholder
pub mod riccati;
