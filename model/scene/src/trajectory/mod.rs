//! Turning per-token predictions into trajectories: the fuse of short- and long-term
//! predictions (eq. 10) and MTR's non-maximum suppression down to the returned few.

mod fuse;
mod nms;

pub use fuse::fuse_weights;
pub use nms::{Selected, nms};
