//! Generates the Rust code of every `.proto` in this crate without a system `protoc`:
//! protox parses them into a descriptor set, tonic-prost-build writes messages and services,
//! and pbjson-build writes the proto3-JSON serde impls of the public API.

use std::{error::Error, path::PathBuf};

use prost::Message;

const PROTOS: &[&str] = &[
    "amp/v1/scene.proto",
    "amp/v1/prediction.proto",
    "amp/v1/service.proto",
    "waymo_open_dataset/protos/map.proto",
    "waymo_open_dataset/protos/scenario.proto",
    "waymo_open_dataset/protos/motion_submission.proto",
    "waymo_open_dataset/protos/sim_agents_submission.proto",
];

fn main() -> Result<(), Box<dyn Error>> {
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={proto}");
    }
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let descriptors = protox::compile(PROTOS, ["."])?;
    let bytes = descriptors.encode_to_vec();
    std::fs::write(out.join("descriptors.bin"), &bytes)?;

    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(descriptors)?;
    pbjson_build::Builder::new()
        .register_descriptors(&bytes)?
        .build(&[".amp.v1"])?;
    Ok(())
}
