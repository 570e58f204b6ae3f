//! Generated protobuf code for AMP Serve.
//!
//! - [`amp::v1`]: the public prediction API (gRPC service `amp.v1.MotionPredictor`, and the same
//!   messages as proto3 JSON over HTTP through their serde impls).
//! - [`waymo::open_dataset`]: the Waymo Open Motion Dataset `Scenario`, map and challenge
//!   submission messages, with the official field numbers.
//!
//! Only generated code lives here, so every crate (the light client included) can depend on it
//! without pulling in the model.

/// The encoded `FileDescriptorSet` of every proto in this crate, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/descriptors.bin"));

/// The public API, package `amp.v1`.
pub mod amp {
    /// Version 1 of the API.
    #[allow(missing_docs, unreachable_pub, clippy::all, clippy::pedantic)]
    pub mod v1 {
        include!(concat!(env!("OUT_DIR"), "/amp.v1.rs"));
        include!(concat!(env!("OUT_DIR"), "/amp.v1.serde.rs"));
    }
}

/// The Waymo Open Motion Dataset protos, package `waymo.open_dataset`.
pub mod waymo {
    /// Scenario, map and submission messages.
    #[allow(missing_docs, unreachable_pub, clippy::all, clippy::pedantic)]
    pub mod open_dataset {
        include!(concat!(env!("OUT_DIR"), "/waymo.open_dataset.rs"));
    }
}
