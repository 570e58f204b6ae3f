//! The AMP network (paper section 3) in burn: tokenizers, relative pose encodings, the context
//! encoder, the future decoder and the multi-modal detokenizer.
//!
//! Every module runs on any burn device; the tests hold it to `Device::flex()` and
//! `Device::ndarray()` alike, and with the `wgpu` feature to the wgpu device.
//!
//! - [`engine`]: the inference engine a batching scheduler drives one future token at a time.
//! - [`devices`]: the devices a build offers, by name.
//! - [`weights`]: weights files that carry their config, format version and checksum.
//! - [`flops`]: analytic operation counts of a prediction, for the benchmark.

mod attention;
mod batch;
#[cfg(test)]
mod block_tests;
mod context_batch;
mod decoder;
mod detokenizer;
pub mod devices;
pub mod dropout;
mod encoder;
pub mod engine;
pub mod flops;
pub mod interpolation;
mod kernels;
pub mod map_cache;
mod mlp;
mod model;
mod neighbors;
mod pointnet;
mod pose_encoding;
mod queries;
mod teacher;
pub mod weights;

pub use detokenizer::{ANCHOR_TYPES, Anchors, STATE_VALUES};
pub use model::AmpNetwork;
pub use teacher::{PredictingToken, TeacherForced, TrainingScene};

use burn::{prelude::*, tensor::Int};

/// A 1-D Int tensor of row indices.
pub fn int_tensor(values: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = values.iter().map(|&v| v as i64).collect();
    Tensor::from_data(TensorData::new(data, [values.len()]), device)
}
