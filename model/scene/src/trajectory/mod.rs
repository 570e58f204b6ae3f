//! Turning per-token predictions into trajectories: the fuse of short- and long-term
//! predictions (eq. 10), MTR's non-maximum suppression down to the returned few, a
//! learned confidence for each decoded rollout, and the joint
//! modes of several agents' trajectories.

mod confidence;
mod fuse;
mod joint;
mod nms;

pub use confidence::{
    Candidate, Confidence, FEATURES, FIRST_TOKEN_WEIGHTS, dot, features, softmax,
};
pub use fuse::fuse_weights;
pub use joint::{JointPick, best_products};
pub use nms::{Selected, nms};
