//! The host-side half of a decoder forward: for every queried focal token, its neighbour lists
//! in the context and in the temporal and spatial key tables, with the relative poses of every
//! pair. [`crate::batch::DecoderBatch`] fills them with the rows it has resolved.

use burn::{prelude::*, tensor::Int};

use super::{
    attention::Rotary, decoder::DecoderNeighbors, neighbors::HostNeighbors,
    pose_encoding::PoseEncoding,
};
use amp_scene::{
    config::{Ablation, AmpConfig},
    tokens::Pose,
};

/// One scene's encoded context, as the decoder reads it.
#[derive(Clone, Debug)]
pub(crate) struct SceneContext {
    /// `[map tokens + agent tokens, hidden]`, map tokens first.
    pub features: Tensor<2>,
    /// Pose of each row.
    pub poses: Vec<Pose>,
    /// How many leading rows are map tokens.
    pub map_rows: usize,
}

/// A key a query's temporal attention can see, at its row of the key table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct TableKey {
    /// Row in the key table.
    pub row: usize,
    /// The key token's pose.
    pub pose: Pose,
    /// The key token's index in its sequence (for RoPE).
    pub token: usize,
}

/// Every query of one decoder forward.
#[derive(Clone, Debug, Default)]
pub(crate) struct QueryLists {
    map: HostNeighbors,
    agents: HostNeighbors,
    temporal: HostNeighbors,
    query_position: Vec<f32>,
    key_position: Vec<f32>,
    tokens: Vec<usize>,
    spatial_rows: Vec<usize>,
    spatial: HostNeighbors,
}

impl QueryLists {
    /// Empty lists whose temporal lists hold at most `slots` keys.
    pub(crate) fn with_temporal_slots(config: &AmpConfig, slots: usize) -> Self {
        Self {
            map: HostNeighbors::new(config.decoder_map_neighbors),
            agents: HostNeighbors::new(config.decoder_agent_neighbors),
            temporal: HostNeighbors::new(slots),
            spatial: HostNeighbors::new(amp_scene::MAX_FOCAL_AGENTS),
            ..Self::default()
        }
    }

    /// Appends a query: a token at `pose` with index `token` of a scene whose context sits at
    /// `context_offset` in the batch's context table, attending temporally to `temporal` (its
    /// own sequence up to itself) and, where it has spatial attention, to the queries
    /// `spatial` (rows of the query table, with their poses).
    pub(crate) fn push(
        &mut self,
        pose: Pose,
        token: usize,
        context: &SceneContext,
        context_offset: usize,
        temporal: &[TableKey],
        spatial: Option<&[(usize, Pose)]>,
    ) {
        let rows = |range: std::ops::Range<usize>| -> Vec<(usize, Pose)> {
            range
                .map(|r| (context_offset + r, context.poses[r]))
                .collect()
        };
        self.map.push_nearest(&pose, &rows(0..context.map_rows));
        self.agents
            .push_nearest(&pose, &rows(context.map_rows..context.poses.len()));
        let keys: Vec<(usize, Pose)> = temporal.iter().map(|k| (k.row, k.pose)).collect();
        self.temporal.push_listed(&pose, &keys);
        for slot in 0..self.temporal.k {
            self.query_position.push(token as f32);
            self.key_position
                .push(temporal.get(slot).map_or(0.0, |k| k.token as f32));
        }
        if let Some(spatial) = spatial {
            self.spatial_rows.push(self.tokens.len());
            // The list has the slots of the most focal agents the model learned with; a
            // larger group (a rollout of more agents) keeps each query's nearest peers, itself
            // (at distance 0) among them, instead of the group's first ones.
            if spatial.len() > self.spatial.k {
                self.spatial.push_nearest(&pose, spatial);
            } else {
                self.spatial.push_listed(&pose, spatial);
            }
        }
        self.tokens.push(token);
    }

    /// Queries so far.
    pub(crate) fn len(&self) -> usize {
        self.tokens.len()
    }

    /// The lists as tensors; `temporal_embedding` is the `[tokens, hidden]` TPE table. The
    /// parts `ablation` switches off are left out.
    pub(crate) fn to_device(
        &self,
        pose: &PoseEncoding,
        temporal_embedding: Tensor<2>,
        ablation: Ablation,
        device: &Device,
    ) -> DecoderNeighbors {
        let n = self.len();
        let k = self.temporal.k;
        let tokens: Vec<i64> = self.tokens.iter().map(|&t| t as i64).collect();
        let tokens = Tensor::<1, Int>::from_data(TensorData::new(tokens, [n]), device);
        let spatial = (ablation.spatial_attention && !self.spatial_rows.is_empty()).then(|| {
            let rows: Vec<i64> = self.spatial_rows.iter().map(|&r| r as i64).collect();
            let rows = Tensor::<1, Int>::from_data(
                TensorData::new(rows, [self.spatial_rows.len()]),
                device,
            );
            (rows, self.spatial.to_device(pose, device))
        });
        DecoderNeighbors {
            map: self.map.to_device(pose, device),
            agents: self.agents.to_device(pose, device),
            temporal: self.temporal.to_device(pose, device),
            rotary: ablation.rope.then(|| {
                Rotary::new(
                    self.query_position.clone(),
                    self.key_position.clone(),
                    [n, k],
                    device,
                )
            }),
            temporal_embedding: ablation
                .temporal_embedding
                .then(|| temporal_embedding.select(0, tokens)),
            spatial,
        }
    }
}
