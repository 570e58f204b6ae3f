//! What the tests of every crate share: the real data's paths, scene transformations, tensor
//! comparisons, the README's commands and the Python tools, and (with the `server` feature) a
//! real server on loopback with a tiny model.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

pub mod data;
pub mod scenes;
#[cfg(feature = "server")]
pub mod server;
pub mod tensors;
pub mod tools;

pub use data::data;
