#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

// The layers, each importing only those above it in this list:
pub mod batch;
pub mod certify;
pub mod check;
pub mod cli;
pub mod diagnosis;
pub mod encoding;
pub mod engine;
pub mod feedforward;
pub mod figures;
pub mod guard;
pub mod identify;
pub mod learn;
pub mod methods;
pub mod noise;
pub mod overrides;
pub mod plants;
pub mod record;
pub mod references;
pub mod results;
pub mod robust;
pub mod scenario;
pub mod schema;
pub mod source;
pub mod sweep;
pub mod uncertainty;
