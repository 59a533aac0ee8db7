#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

pub mod era;
pub mod error;
pub mod estimate;
pub mod excitation;
pub mod frequency;
mod kernel;
pub mod trials;

pub use error::IdentError;
pub use estimate::{identify, FreeResponse, Identified, Method, Prior, Settings, KERNEL_MAX};
pub use frequency::FrequencyResponse;
pub use trials::{Trial, Trials};
