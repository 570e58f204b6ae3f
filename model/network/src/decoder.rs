//! One future decoder layer (paper section 3.4): three attentions run in parallel on every
//! focal token, then the layer-updating MLP of eq. 7 over their concatenation.
//!
//! - context cross-attention to the nearest map tokens and non-focal tokens, with the learnable
//!   temporal embedding TPE added to the query;
//! - temporal self-attention over the agent's own earlier tokens (causal by construction of the
//!   neighbour lists), with RoPE on queries and keys;
//! - spatial self-attention among the focal agents at the same step, observed steps only (at
//!   future steps each agent has many modes, and which mode meets which is undefined).

use burn::{
    nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig},
    prelude::*,
};

use super::{
    attention::{Neighbors, RelativeAttention, RelativeAttentionConfig, Rotary},
    mlp::{Mlp, MlpConfig},
};
use amp_scene::config::AmpConfig;

/// Who the queries of one decoder layer call attend to. The lists are the same for every layer
/// of one forward; the key tables differ per layer.
#[derive(Clone, Debug)]
pub struct DecoderNeighbors {
    /// Into the context table: nearest map tokens.
    pub map: Neighbors,
    /// Into the context table: nearest non-focal agent tokens.
    pub agents: Neighbors,
    /// Into the temporal key table: the agent's tokens up to and including the query's.
    pub temporal: Neighbors,
    /// Token indices for RoPE.
    pub rotary: Rotary,
    /// `[queries, hidden]`: TPE of each query's token index.
    pub temporal_embedding: Tensor<2>,
    /// For observed queries: their rows among the queries and their neighbours (rows of the
    /// query table itself). `None` when no query is observed.
    pub spatial: Option<(Tensor<1, burn::tensor::Int>, Neighbors)>,
}

/// One decoder layer.
#[derive(Module, Debug)]
pub(crate) struct DecoderLayer {
    map_attention: RelativeAttention,
    agent_attention: RelativeAttention,
    temporal_attention: RelativeAttention,
    spatial_attention: RelativeAttention,
    update: Mlp,
    norm: LayerNorm,
    dropout: Dropout,
}

impl DecoderLayer {
    /// Builds a layer on `device`.
    pub(crate) fn new(config: &AmpConfig, device: &Device) -> Self {
        let h = config.hidden;
        let attention =
            || RelativeAttentionConfig::new(h, config.pose_hidden, config.heads).init(device);
        Self {
            map_attention: attention(),
            agent_attention: attention(),
            temporal_attention: attention(),
            spatial_attention: attention(),
            update: MlpConfig::new(5 * h, 2 * h, h).init(device),
            norm: LayerNormConfig::new(h).init(device),
            dropout: DropoutConfig::new(config.dropout).init(),
        }
    }

    /// # Shapes
    /// - `x`: `[queries, hidden]`, this layer's input features of the queried tokens
    /// - `context`: `[rows, hidden]`, the encoded context table
    /// - `temporal_keys`: `[rows, hidden]`, this layer's input features of every token the
    ///   temporal lists point to (the queries themselves included)
    /// - returns `[queries, hidden]`
    pub(crate) fn forward(
        &self,
        x: Tensor<2>,
        context: Tensor<2>,
        temporal_keys: Tensor<2>,
        neighbors: &DecoderNeighbors,
    ) -> Tensor<2> {
        let tpe = || Some(neighbors.temporal_embedding.clone());
        let map =
            self.map_attention
                .forward(x.clone(), tpe(), context.clone(), &neighbors.map, None);
        let agents =
            self.agent_attention
                .forward(x.clone(), tpe(), context, &neighbors.agents, None);
        let temporal = self.temporal_attention.forward(
            x.clone(),
            None,
            temporal_keys,
            &neighbors.temporal,
            Some(&neighbors.rotary),
        );
        let spatial = match &neighbors.spatial {
            Some((rows, spatial)) => {
                let observed = x.clone().select(0, rows.clone());
                let attended =
                    self.spatial_attention
                        .forward(observed, None, x.clone(), spatial, None);
                Tensor::zeros(x.dims(), &x.device()).select_assign(
                    0,
                    rows.clone(),
                    attended,
                    burn::tensor::IndexingUpdateOp::Add,
                )
            }
            None => Tensor::zeros(x.dims(), &x.device()),
        };
        let updated = self.update.forward(Tensor::cat(
            vec![x.clone(), agents, map, temporal, spatial],
            1,
        ));
        self.norm.forward(x + self.dropout.forward(updated))
    }
}
