//! The AMP network (paper section 3) in burn: tokenizers, relative pose encodings, the context
//! encoder, the future decoder and the multi-modal detokenizer.
//!
//! Every module runs on any burn device; the tests hold it to `Device::flex()` and
//! `Device::ndarray()` alike.

pub mod attention;
pub mod context_batch;
pub mod decoder;
pub mod detokenizer;
pub mod encoder;
pub mod mlp;
pub mod model;
pub mod neighbors;
pub mod observed;
pub mod pointnet;
pub mod pose_encoding;
pub mod queries;
pub mod teacher;

use burn::{prelude::*, tensor::Int};

/// A 1-D Int tensor of row indices.
pub(crate) fn int_tensor(values: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = values.iter().map(|&v| v as i64).collect();
    Tensor::from_data(TensorData::new(data, [values.len()]), device)
}
