//! The context encoder (paper section 3.3): map tokens and non-focal agent tokens refine each
//! other through local self-attention over their nearest neighbours, then MTR's dense future
//! head predicts every context agent's future and folds it back into its feature. Run once
//! per scene; the decoder only reads its output.

use burn::{
    nn::{LayerNorm, LayerNormConfig},
    prelude::*,
};

use super::{
    attention::{Neighbors, RelativeAttention, RelativeAttentionConfig},
    context_batch::ContextBatch,
    dropout::Dropout,
    map_cache::{MapTokenCache, MapTokenKey},
    mlp::{Mlp, MlpConfig},
    pointnet::{PointIndex, PointNet, PointNetConfig},
    pose_encoding::PoseEncoding,
};
use amp_scene::{
    config::AmpConfig,
    tokens::{AGENT_FEATURES, MAP_FEATURES},
};

/// One context encoder layer: attention, residual, LayerNorm, feed-forward, residual,
/// LayerNorm.
#[derive(Module, Debug)]
pub(crate) struct EncoderLayer {
    attention: RelativeAttention,
    attention_norm: LayerNorm,
    feed_forward: Mlp,
    feed_forward_norm: LayerNorm,
    dropout: Dropout,
}

impl EncoderLayer {
    fn new(config: &AmpConfig, device: &Device) -> Self {
        let h = config.hidden;
        Self {
            attention: RelativeAttentionConfig::new(h, config.pose_hidden, config.heads)
                .init(device),
            attention_norm: LayerNormConfig::new(h).init(device),
            feed_forward: MlpConfig::new(h, 2 * h, h).init(device),
            feed_forward_norm: LayerNormConfig::new(h).init(device),
            dropout: Dropout::new(config.dropout),
        }
    }

    /// # Shapes
    /// - `x`: `[rows, hidden]`, attending to rows of itself -> `[rows, hidden]`
    pub(crate) fn forward(&self, x: Tensor<2>, neighbors: &Neighbors) -> Tensor<2> {
        let attended = self
            .attention
            .forward(x.clone(), None, x.clone(), neighbors, None);
        let x = self
            .attention_norm
            .forward(x + self.dropout.forward(attended));
        let fed = self.feed_forward.forward(x.clone());
        self.feed_forward_norm
            .forward(x + self.dropout.forward(fed))
    }
}

/// Tokenizers, encoder layers and the dense future head.
#[derive(Module, Debug)]
pub(crate) struct ContextEncoder {
    map_tokens: PointNet,
    agent_tokens: PointNet,
    layers: Vec<EncoderLayer>,
    dense_future: Mlp,
    dense_fuse: Mlp,
    hidden: usize,
}

/// What the context encoder hands the decoder.
#[derive(Clone, Debug)]
pub(crate) struct EncodedContext {
    /// `[rows, hidden]`, one per row of the [`ContextBatch`] table.
    pub features: Tensor<2>,
    /// `[agent rows, future_steps * 2]`: each context agent token's predicted future (x, y) in
    /// its own frame, for the dense regression loss.
    pub dense_future: Option<Tensor<2>>,
}

impl ContextEncoder {
    /// Builds the encoder on `device`.
    pub(crate) fn new(config: &AmpConfig, device: &Device) -> Self {
        let h = config.hidden;
        let future = 2 * config.future_steps();
        Self {
            map_tokens: PointNetConfig::new(MAP_FEATURES, h, h).init(device),
            agent_tokens: PointNetConfig::new(AGENT_FEATURES, h, h).init(device),
            layers: (0..config.encoder_layers)
                .map(|_| EncoderLayer::new(config, device))
                .collect(),
            dense_future: MlpConfig::new(h, h, future).init(device),
            dense_fuse: MlpConfig::new(h + future, h, h).init(device),
            hidden: h,
        }
    }

    /// Encodes agent tokens with the PointNet that every agent, focal or not, shares.
    pub(crate) fn agent_tokens(&self, points: Tensor<2>, index: &PointIndex) -> Tensor<2> {
        self.agent_tokens.forward(points, index)
    }

    /// Encodes the context of a batch of scenes; map tokens through `map_cache` when given
    /// (inference only: the cache holds encodings made with the weights as they are now).
    pub(crate) fn forward(
        &self,
        batch: &ContextBatch,
        pose: &PoseEncoding,
        map_cache: Option<&MapTokenCache>,
        device: &Device,
    ) -> EncodedContext {
        let mut parts = Vec::new();
        if batch.map_index.tokens > 0 {
            parts.push(self.encode_map(batch, map_cache, device));
        }
        if batch.agent_index.tokens > 0 {
            parts.push(self.agent_tokens.forward(
                points(&batch.agent_points, AGENT_FEATURES, device),
                &batch.agent_index,
            ));
        }
        if parts.is_empty() {
            return EncodedContext {
                features: Tensor::zeros([0, self.hidden], device),
                dense_future: None,
            };
        }
        let neighbors = batch.neighbors.to_device(pose, device);
        let mut x = Tensor::cat(parts, 0);
        for layer in &self.layers {
            x = layer.forward(x, &neighbors);
        }
        let map_rows = batch.map_index.tokens;
        if batch.agent_index.tokens == 0 {
            return EncodedContext {
                features: x,
                dense_future: None,
            };
        }
        let rows = x.dims()[0];
        let agents = x.clone().slice_dim(0, map_rows..rows);
        let future = self.dense_future.forward(agents.clone());
        let fused = self
            .dense_fuse
            .forward(Tensor::cat(vec![agents, future.clone()], 1));
        let features = Tensor::cat(vec![x.slice_dim(0, 0..map_rows), fused], 0);
        EncodedContext {
            features,
            dense_future: Some(future),
        }
    }

    /// The map tokens' encodings, `[map tokens, hidden]`: from `cache` where it has them, the
    /// others through the PointNet.
    fn encode_map(
        &self,
        batch: &ContextBatch,
        cache: Option<&MapTokenCache>,
        device: &Device,
    ) -> Tensor<2> {
        let Some(cache) = cache else {
            return self.map_tokens.forward(
                points(&batch.map_points, MAP_FEATURES, device),
                &batch.map_index,
            );
        };
        let slots = batch.map_index.points;
        let grid = slots * MAP_FEATURES;
        let keys: Vec<MapTokenKey<'_>> = batch
            .map_points
            .chunks_exact(grid)
            .zip(&batch.map_used)
            .map(|(features, &points)| MapTokenKey { features, points })
            .collect();
        cache.encode(&keys, self.hidden, device, |missing| {
            let values: Vec<f32> = missing
                .iter()
                .flat_map(|&t| keys[t].features.iter().copied())
                .collect();
            let used: Vec<usize> = missing.iter().map(|&t| keys[t].points).collect();
            self.map_tokens.forward(
                points(&values, MAP_FEATURES, device),
                &PointIndex::from_counts(&used, slots),
            )
        })
    }
}

/// A `[rows, width]` tensor of row-major `values`.
fn points(values: &[f32], width: usize, device: &Device) -> Tensor<2> {
    let rows = values.len() / width;
    Tensor::<2>::from_data(TensorData::new(values.to_vec(), [rows, width]), device)
}
