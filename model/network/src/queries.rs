//! The host-side half of a decoder forward: for every queried focal token, its neighbour lists
//! in the context and in the temporal and spatial key tables, with the relative poses of every
//! pair. Training (all tokens at once) and the inference engine (one new token per sequence)
//! both describe their queries this way and share the decoder code from there on.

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
pub struct SceneContext {
    /// `[map tokens + agent tokens, hidden]`, map tokens first.
    pub features: Tensor<2>,
    /// Pose of each row.
    pub poses: Vec<Pose>,
    /// How many leading rows are map tokens.
    pub map_rows: usize,
}

/// A key a query's temporal or spatial attention can see.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Key {
    /// Row in the key table.
    pub row: usize,
    /// The key token's pose.
    pub pose: Pose,
    /// The key token's index in its sequence (for RoPE).
    pub token: usize,
}

/// Every query of one decoder forward.
#[derive(Clone, Debug, Default)]
pub struct QueryLists {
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
    /// Empty lists sized by `config`, with room for a whole sequence in the temporal lists.
    pub fn new(config: &AmpConfig) -> Self {
        Self::with_temporal_slots(config, config.history_tokens + config.future_tokens)
    }

    /// Empty lists whose temporal lists hold at most `slots` keys: a decode step needs only as
    /// many as its longest sequence has tokens so far, and every slot beyond costs work in
    /// every layer.
    pub fn with_temporal_slots(config: &AmpConfig, slots: usize) -> Self {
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
    /// own sequence up to itself) and, if observed, spatially to `spatial`.
    pub fn push(
        &mut self,
        pose: Pose,
        token: usize,
        context: &SceneContext,
        context_offset: usize,
        temporal: &[Key],
        spatial: Option<&[Key]>,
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
            let keys: Vec<(usize, Pose)> = spatial.iter().map(|k| (k.row, k.pose)).collect();
            self.spatial.push_listed(&pose, &keys);
        }
        self.tokens.push(token);
    }

    /// Queries so far.
    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    /// Whether there is no query.
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// The lists as tensors; `temporal_embedding` is the `[tokens, hidden]` TPE table. The
    /// parts `ablation` switches off are left out.
    pub fn to_device(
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

/// Where each scene's rows start in a table of several scenes' context rows.
pub(crate) fn context_offsets(scenes: &[&SceneContext]) -> Vec<usize> {
    scenes
        .iter()
        .scan(0, |total, scene| {
            let start = *total;
            *total += scene.poses.len();
            Some(start)
        })
        .collect()
}

/// Context rows of several scenes as one table, with each scene's row offset.
pub(crate) fn context_table(
    scenes: &[&SceneContext],
    device: &Device,
    hidden: usize,
) -> (Tensor<2>, Vec<usize>) {
    let offsets = context_offsets(scenes);
    // One zero row at the end keeps the table non-empty: padding slots may point anywhere.
    let mut parts: Vec<Tensor<2>> = scenes
        .iter()
        .filter(|s| !s.poses.is_empty())
        .map(|s| s.features.clone())
        .collect();
    parts.push(Tensor::zeros([1, hidden], device));
    (Tensor::cat(parts, 0), offsets)
}
