//! `ilc`: TOML-driven iterative learning control experiments (see the crate README).
#![forbid(unsafe_code)]

fn main() {
    std::process::exit(ilc_run::cli::main());
}
