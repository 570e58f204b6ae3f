//! Nothing to call: this crate only unifies the features of shared dependencies across the
//! binaries' builds (see its `Cargo.toml`).
