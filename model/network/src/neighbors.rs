//! Neighbour lists: built on the host by nearest-neighbour search, then turned into the
//! tensors an attention gathers through, with the relative pose encodings of every pair.

use burn::{
    prelude::*,
    tensor::{Bool, Int},
};

use std::sync::Arc;

use super::{
    attention::{Neighbors, PoseEncodings, Slots},
    pose_encoding::PoseEncoding,
};
use amp_scene::tokens::{Pose, nearest};

/// Neighbour lists on the host: `rows x k` indices, validity, and the relative poses both
/// ways (`rows x k x 3`).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct HostNeighbors {
    /// Slots per row.
    pub k: usize,
    /// Table row of each neighbour; padding slots hold 0.
    pub index: Vec<usize>,
    /// True for a real neighbour.
    pub mask: Vec<bool>,
    /// The neighbour seen from the row's token.
    pub relative_query: Vec<f32>,
    /// The row's token seen from the neighbour.
    pub relative_key: Vec<f32>,
}

impl HostNeighbors {
    /// Empty lists with `k` slots per row.
    pub(crate) fn new(k: usize) -> Self {
        Self {
            k,
            ..Self::default()
        }
    }

    /// Appends one row: the `k` nearest of `candidates` (table rows with their poses) to `query`.
    pub(crate) fn push_nearest(&mut self, query: &Pose, candidates: &[(usize, Pose)]) {
        let poses: Vec<Pose> = candidates.iter().map(|c| c.1).collect();
        let chosen: Vec<(usize, Pose)> = nearest(query, &poses, self.k)
            .into_iter()
            .map(|c| candidates[c])
            .collect();
        self.push_listed(query, &chosen);
    }

    /// Appends one row holding exactly `keys` (at most `k` of them), padded.
    pub(crate) fn push_listed(&mut self, query: &Pose, keys: &[(usize, Pose)]) {
        let from_query = query.frame();
        for slot in 0..self.k {
            match keys.get(slot) {
                Some(&(row, pose)) => {
                    self.index.push(row);
                    self.mask.push(true);
                    self.relative_query.extend(from_query.relative(&pose));
                    self.relative_key.extend(pose.relative(query));
                }
                None => {
                    self.index.push(0);
                    self.mask.push(false);
                    self.relative_query.extend([0.0; 3]);
                    self.relative_key.extend([0.0; 3]);
                }
            }
        }
    }

    /// Rows so far.
    pub(crate) fn rows(&self) -> usize {
        self.mask.len() / self.k.max(1)
    }
}

impl HostNeighbors {
    /// The lists as tensors on `device`, with both pose encodings of every slot: as tensors
    /// on an autodiff device, on the host (with a host copy of the lists) for the fused
    /// attention off one.
    pub(crate) fn to_device(&self, pose: &PoseEncoding, device: &Device) -> Neighbors {
        let (rows, k) = (self.rows(), self.k);
        let index: Vec<i64> = self.index.iter().map(|&i| i as i64).collect();
        let poses = if device.is_autodiff() {
            let encode = |relative: &[f32]| {
                let encoded = pose.encode(relative, device);
                let width = encoded.dims()[1];
                encoded.reshape([rows, k, width])
            };
            PoseEncodings::Tensors(Box::new([
                encode(&self.relative_query),
                encode(&self.relative_key),
            ]))
        } else {
            let [pose_query, pose_key] =
                pose.encode_host([&self.relative_query, &self.relative_key]);
            PoseEncodings::Host(Arc::new(Slots {
                k,
                index: self.index.clone(),
                mask: self.mask.clone(),
                d_pose: pose.width(),
                pose_query,
                pose_key,
            }))
        };
        Neighbors {
            index: Tensor::<2, Int>::from_data(TensorData::new(index, [rows, k]), device),
            mask: Tensor::<2, Bool>::from_data(
                TensorData::new(self.mask.clone(), [rows, k]),
                device,
            ),
            poses,
        }
    }
}
