#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

pub mod cli;
pub mod config;
pub mod execute;
pub mod output;
pub mod plot;
pub mod scenario;
pub mod source;
pub mod sweep;
