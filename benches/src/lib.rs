//! Shared fixtures for the criterion benches of the ilc workspace.
