//! The training forward (paper section 3.6): teacher forcing. Every focal agent's observed
//! tokens and its ground-truth future tokens go through the decoder at once; causality comes
//! from the temporal neighbour lists, which only ever list a token's own past and itself.

use burn::prelude::*;

use super::{
    detokenizer::{Anchors, Decoded},
    int_tensor,
    model::AmpNetwork,
    observed::push_observed,
    queries::{Key, QueryLists, context_table},
};
use amp_scene::tokens::{Pose, SceneTokens};

/// One training scene: its tokens and, per focal agent, the ground-truth future poses
/// (`future_steps` of them at 10 Hz, the first 0.1 s after now).
#[derive(Clone, Copy, Debug)]
pub struct TrainingScene<'a> {
    /// The scene's tokens.
    pub tokens: &'a SceneTokens,
    /// Ground truth per focal agent.
    pub futures: &'a [Vec<Pose>],
}

/// A token whose output predicts a chunk of the future.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictingToken {
    /// Scene in the batch.
    pub scene: usize,
    /// Focal agent in the scene.
    pub agent: usize,
    /// The chunk it predicts (0 = the first 0.5 s).
    pub chunk: usize,
    /// The frame its predictions are in.
    pub pose: Pose,
}

/// The teacher-forced outputs of every predicting token (the last observed token and every
/// future token but the last), scene-major, agent-major, chunk-minor.
#[derive(Clone, Debug)]
pub struct TeacherForced {
    /// Which token each row is.
    pub tokens: Vec<PredictingToken>,
    /// `[rows, modes]`.
    pub mode_logits: Tensor<2>,
    /// Decoded for the mode asked of each row.
    pub decoded: Decoded,
    /// `[rows, hidden]` decoder output features.
    pub features: Tensor<2>,
    /// The context encoder's dense future of every context agent token (see
    /// [`AmpNetwork::encode_context_with_dense`]).
    pub dense_future: Option<Tensor<2>>,
}

impl AmpNetwork {
    /// Teacher-forced forward over `scenes`; `modes[r]` is the goal mode decoded for row `r`.
    pub fn teacher_forced(
        &self,
        scenes: &[TrainingScene<'_>],
        modes: &[usize],
        device: &Device,
    ) -> TeacherForced {
        let config = self.config().clone();
        let token_list: Vec<&SceneTokens> = scenes.iter().map(|s| s.tokens).collect();
        let (contexts, dense_future) = self.encode_context_with_dense(&token_list, None, device);
        let (table, offsets) =
            context_table(&contexts.iter().collect::<Vec<_>>(), device, config.hidden);
        let mut lists = QueryLists::new(&config);
        let mut states = Vec::new();
        let mut mask = Vec::new();
        let mut predicting = Vec::new();
        let mut predicting_rows = Vec::new();
        for (s, scene) in scenes.iter().enumerate() {
            let first = lists.len();
            let observed = push_observed(
                &mut lists,
                scene.tokens,
                &contexts[s],
                offsets[s],
                first,
                &config,
            );
            states.extend(observed.states.iter().copied());
            mask.extend(observed.mask.iter().copied());
            let steps = config.steps_per_token;
            for (a, focal) in scene.tokens.focal.iter().enumerate() {
                let mut keys = observed.agent_keys(a);
                predicting_rows.push(first + (a + 1) * config.history_tokens - 1);
                predicting.push(PredictingToken {
                    scene: s,
                    agent: a,
                    chunk: 0,
                    pose: focal.current,
                });
                let future = &scene.futures[a];
                for u in 0..config.future_tokens - 1 {
                    let previous = if u == 0 {
                        focal.current
                    } else {
                        future[u * steps - 1]
                    };
                    let chunk = &future[u * steps..(u + 1) * steps];
                    let (pose, token_states, token_mask) = focal.future_token(previous, chunk);
                    let row = lists.len();
                    let t = config.history_tokens + u;
                    keys.push(Key {
                        row,
                        pose,
                        token: t,
                    });
                    lists.push(pose, t, &contexts[s], offsets[s], &keys, None);
                    states.extend(token_states);
                    mask.extend(token_mask);
                    predicting_rows.push(row);
                    predicting.push(PredictingToken {
                        scene: s,
                        agent: a,
                        chunk: u + 1,
                        pose,
                    });
                }
            }
        }
        let x = self.agent_tokens(&states, &mask, device);
        let neighbors = self.neighbors(&lists, device);
        let context = self.context_key_values(table);
        let tables: Vec<_> = context.iter().map(|c| c.tables()).collect();
        let out = self.decode(x, &tables, &neighbors, None);
        let rows = int_tensor(&predicting_rows, device);
        let features = out.features.select(0, rows);
        let types: Vec<usize> = predicting
            .iter()
            .map(|p| {
                let kind = scenes[p.scene].tokens.focal[p.agent].kind;
                Anchors::type_row(kind).unwrap_or(0)
            })
            .collect();
        let types = int_tensor(&types, device);
        TeacherForced {
            mode_logits: self
                .detokenizer()
                .mode_logits(features.clone(), types.clone()),
            decoded: self
                .detokenizer()
                .decode(features.clone(), types, int_tensor(modes, device)),
            features,
            tokens: predicting,
            dense_future,
        }
    }
}
