//! The PointNet of the map and agent tokenizers: a shared MLP over each point, a max over the
//! token's valid points, and an MLP to the token width.
//!
//! Only valid points go through the point MLP (they are gathered into one table first), so
//! padding neither costs work nor leaks into BatchNorm statistics, and a token's features are
//! the same however much padding its batch carries.

use burn::prelude::*;

use super::{
    int_tensor,
    mlp::{Mlp, MlpConfig},
};

/// Shape of a [`PointNet`].
#[derive(Config, Debug)]
pub(crate) struct PointNetConfig {
    /// Features per point.
    pub d_point: usize,
    /// Width of the point MLP.
    pub d_hidden: usize,
    /// Token width.
    pub d_output: usize,
}

/// Per-point MLP, masked max-pool, output MLP.
#[derive(Module, Debug)]
pub(crate) struct PointNet {
    point: Mlp,
    output: Mlp,
}

/// The valid points of a batch of tokens: which rows of the `[tokens x points]` grid hold a
/// real point, precomputed on the host.
#[derive(Clone, Debug)]
pub(crate) struct PointIndex {
    /// Tokens in the batch.
    pub tokens: usize,
    /// Point slots per token.
    pub points: usize,
    /// Indices (into the flattened grid) of the valid points.
    pub valid: Vec<usize>,
}

impl PointIndex {
    /// The index of a grid whose validity is `mask` (`tokens x points`, row-major).
    pub(crate) fn from_mask(mask: &[bool], points: usize) -> Self {
        Self {
            tokens: mask.len() / points.max(1),
            points,
            valid: mask
                .iter()
                .enumerate()
                .filter(|(_, v)| **v)
                .map(|(i, _)| i)
                .collect(),
        }
    }

    /// The index of `used.len()` tokens of `points` slots whose first `used[t]` points are
    /// real (map tokens: a polyline chunk's points come first, padding after).
    pub(crate) fn from_counts(used: &[usize], points: usize) -> Self {
        let mask: Vec<bool> = used
            .iter()
            .flat_map(|&n| (0..points).map(move |p| p < n))
            .collect();
        Self::from_mask(&mask, points)
    }
}

impl PointNetConfig {
    /// Builds the PointNet on `device`.
    pub(crate) fn init(&self, device: &Device) -> PointNet {
        PointNet {
            point: MlpConfig::new(self.d_point, self.d_hidden, self.d_hidden)
                .with_layers(3)
                .init(device),
            output: MlpConfig::new(self.d_hidden, self.d_hidden, self.d_output).init(device),
        }
    }
}

impl PointNet {
    /// # Shapes
    /// - `points`: `[tokens * points, d_point]`, the grid flattened row-major
    /// - returns `[tokens, d_output]`; a token with no valid point gets the encoding of an
    ///   all-zero pooled vector
    pub(crate) fn forward(&self, points: Tensor<2>, index: &PointIndex) -> Tensor<2> {
        let device = points.device();
        let valid = index.valid.len();
        let hidden = self
            .point
            .forward(points.select(0, int_tensor(&index.valid, &device)));
        let width = hidden.dims()[1];
        // Every grid slot gathers its point's row, or a row of -inf for padding.
        let padded = Tensor::cat(
            vec![hidden, Tensor::full([1, width], f32::NEG_INFINITY, &device)],
            0,
        );
        let mut slot = vec![valid; index.tokens * index.points];
        for (row, &grid) in index.valid.iter().enumerate() {
            slot[grid] = row;
        }
        let grid = padded.select(0, int_tensor(&slot, &device));
        let pooled = grid
            .reshape([index.tokens, index.points, width])
            .max_dim(1)
            .squeeze_dim::<2>(1);
        // Tokens without any valid point pool to -inf: make them zero instead.
        let pooled = pooled.clone().mask_fill(pooled.is_finite().bool_not(), 0.0);
        self.output.forward(pooled)
    }
}
