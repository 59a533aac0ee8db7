//! Discrete algebraic Riccati equations (being written).
