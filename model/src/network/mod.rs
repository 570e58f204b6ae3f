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
pub mod neighbors;
pub mod pointnet;
pub mod pose_encoding;
