//! One future decoder layer (paper section 3.4): three attentions run in parallel on every
//! focal token, then the layer-updating MLP of eq. 7 over their concatenation.
//!
//! - context cross-attention to the nearest map tokens and non-focal tokens, with the learnable
//!   temporal embedding TPE added to the query;
//! - temporal self-attention over the agent's own earlier tokens (causal by construction of the
//!   neighbour lists), with RoPE on queries and keys;
//! - spatial self-attention among the focal agents at the same step, observed steps only (at
//!   future steps each agent has many modes, and which mode meets which is undefined), except
//!   in a joint rollout, whose joint modes define it: there the pair's two tokens of one joint
//!   mode attend to each other at every step (`engine::DecodePlan::with_joint_rollout`).

use burn::{
    nn::{LayerNorm, LayerNormConfig},
    prelude::*,
};

use super::{
    attention::{KeyValues, Neighbors, RelativeAttention, RelativeAttentionConfig, Rotary, Table},
    dropout::Dropout,
    mlp::{Mlp, MlpConfig},
};
use amp_scene::config::AmpConfig;

/// Who the queries of one decoder layer call attend to. The lists are the same for every layer
/// of one forward; the key tables differ per layer.
#[derive(Clone, Debug)]
pub(crate) struct DecoderNeighbors {
    /// Into the context table: nearest map tokens.
    pub map: Neighbors,
    /// Into the context table: nearest non-focal agent tokens.
    pub agents: Neighbors,
    /// Into the temporal key table: the agent's tokens up to and including the query's.
    pub temporal: Neighbors,
    /// Token indices for RoPE (`None`: RoPE switched off).
    pub rotary: Option<Rotary>,
    /// `[queries, hidden]`: TPE of each query's token index (`None`: TPE switched off).
    pub temporal_embedding: Option<Tensor<2>>,
    /// For observed queries (and a joint rollout's future ones): their rows among the queries
    /// and their neighbours (rows of the query table itself). `None` when there is none or
    /// the spatial attention is switched off.
    pub spatial: Option<(Tensor<1, burn::tensor::Int>, Neighbors)>,
}

/// One layer's projection of a context table: the token parts of its map and agent
/// attentions' keys and values. A scene's context never changes while it decodes, so the
/// engine projects it once, at admission.
#[derive(Clone, Debug)]
pub(crate) struct ContextKeyValues {
    /// For the map cross-attention.
    pub map: KeyValues,
    /// For the non-focal agent cross-attention.
    pub agents: KeyValues,
}

impl ContextKeyValues {
    /// Rows `range` of the table.
    pub(crate) fn rows(&self, range: std::ops::Range<usize>) -> Self {
        Self {
            map: self.map.rows(range.clone()),
            agents: self.agents.rows(range),
        }
    }

    /// The tables as a layer reads them.
    pub(crate) fn tables(&self) -> ContextTables<'_> {
        ContextTables {
            map: Table::Tensors(&self.map),
            agents: Table::Tensors(&self.agents),
        }
    }
}

/// One layer's projected context, as its cross-attentions read it.
#[derive(Clone, Debug)]
pub(crate) struct ContextTables<'a> {
    /// For the map cross-attention.
    pub map: Table<'a>,
    /// For the non-focal agent cross-attention.
    pub agents: Table<'a>,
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
            dropout: Dropout::new(config.dropout),
        }
    }

    /// The layer's projection of a context table (`[rows, hidden]`).
    pub(crate) fn context_key_values(&self, context: Tensor<2>) -> ContextKeyValues {
        ContextKeyValues {
            map: self.map_attention.key_values(context.clone()),
            agents: self.agent_attention.key_values(context),
        }
    }

    /// The temporal attention's projection of tokens (`[rows, hidden]`, this layer's input
    /// features of them): what later tokens of the same sequences attend to.
    pub(crate) fn temporal_key_values(&self, x: Tensor<2>) -> KeyValues {
        self.temporal_attention.key_values(x)
    }

    /// # Shapes
    /// - `x`: `[queries, hidden]`, this layer's input features of the queried tokens
    /// - `context`: the layer's projection of the context table
    /// - `temporal`: the projection of every token the temporal lists point to (the queries
    ///   themselves included)
    /// - returns `[queries, hidden]`
    pub(crate) fn forward(
        &self,
        x: Tensor<2>,
        context: &ContextTables,
        temporal: &Table,
        neighbors: &DecoderNeighbors,
    ) -> Tensor<2> {
        let tpe = || neighbors.temporal_embedding.clone();
        let map = self
            .map_attention
            .attend(x.clone(), tpe(), &context.map, &neighbors.map, None);
        let agents =
            self.agent_attention
                .attend(x.clone(), tpe(), &context.agents, &neighbors.agents, None);
        let temporal = self.temporal_attention.attend(
            x.clone(),
            None,
            temporal,
            &neighbors.temporal,
            neighbors.rotary.as_ref(),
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
