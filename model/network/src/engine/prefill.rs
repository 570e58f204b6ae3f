//! Admitting scenes: context encoding, the observed tokens, and the first future token with
//! every goal mode.

use burn::prelude::*;

use super::{
    Engine, EngineError,
    fuse::{fuse_chunk, row_states},
    state::{LayerCache, SceneState, Sequence, StepOutput},
};
use crate::{
    detokenizer::Anchors,
    int_tensor,
    observed::push_observed,
    queries::{QueryLists, context_table},
};
use amp_scene::tokens::SceneTokens;

impl Engine<'_> {
    /// Admits `scenes` (each with the number of chunks to decode, at least 1) in one batched
    /// forward, returning each scene's state and its first step.
    pub fn prefill(
        &self,
        scenes: &[(&SceneTokens, usize)],
    ) -> Result<Vec<(SceneState, StepOutput)>, EngineError> {
        let network = self.network;
        let config = network.config();
        let device = &self.device;
        let tokens: Vec<&SceneTokens> = scenes.iter().map(|s| s.0).collect();
        let contexts = network.encode_context(&tokens, device);
        let (table, offsets) =
            context_table(&contexts.iter().collect::<Vec<_>>(), device, config.hidden);
        let mut lists = QueryLists::new(config);
        let mut states = Vec::new();
        let mut mask = Vec::new();
        let mut observed = Vec::with_capacity(scenes.len());
        let mut firsts = Vec::with_capacity(scenes.len());
        for (s, scene) in tokens.iter().enumerate() {
            let first = lists.len();
            let rows = push_observed(&mut lists, scene, &contexts[s], offsets[s], first, config);
            states.extend_from_slice(&rows.states);
            mask.extend_from_slice(&rows.mask);
            observed.push(rows);
            firsts.push(first);
        }
        let x = network.agent_tokens(&states, &mask, device);
        let neighbors = network.neighbors(&lists, device);
        let out = network.decode(x, table, &neighbors, |_, x| x.clone());

        // The last observed token of every focal agent, once per mode.
        let modes = config.modes;
        let mut rows = Vec::new();
        let mut types = Vec::new();
        let mut mode_ids = Vec::new();
        for (s, scene) in tokens.iter().enumerate() {
            for (a, focal) in scene.focal.iter().enumerate() {
                let row = firsts[s] + (a + 1) * config.history_tokens - 1;
                let kind = Anchors::type_row(focal.kind).unwrap_or(0);
                for mode in 0..modes {
                    rows.push(row);
                    types.push(kind);
                    mode_ids.push(mode);
                }
            }
        }
        let features = out.features.clone().select(0, int_tensor(&rows, device));
        let types_t = int_tensor(&types, device);
        let logits = network
            .detokenizer()
            .mode_logits(features.clone(), types_t.clone());
        let decoded =
            network
                .detokenizer()
                .decode(features, types_t, int_tensor(&mode_ids, device));
        let logits = values(logits)?;
        let short = values(decoded.short)?;
        let long = values(decoded.long)?;

        let steps = config.steps_per_token;
        let future = config.future_steps();
        let mut results = Vec::with_capacity(scenes.len());
        let mut r = 0;
        for (s, ((scene, horizon), rows)) in scenes.iter().zip(observed).enumerate() {
            let start = firsts[s];
            let count = scene.focal.len() * config.history_tokens;
            let cache = out
                .layer_inputs
                .iter()
                .map(|x| LayerCache {
                    observed: x.clone().slice_dim(0, start..start + count),
                    future: Vec::new(),
                })
                .collect();
            let mut sequences = Vec::with_capacity(scene.focal.len() * modes);
            for (a, focal) in scene.focal.iter().enumerate() {
                let frame = rows.agent_keys(a).last().map_or(focal.current, |k| k.pose);
                for mode in 0..modes {
                    let short_states = row_states(&short, r, steps, &frame);
                    let long = vec![row_states(&long, r, future, &frame)];
                    sequences.push(Sequence {
                        states: fuse_chunk(&short_states, &long, 0, config.fuse_tau),
                        long,
                        token_poses: Vec::new(),
                        logit: logits[r * modes + mode],
                    });
                    r += 1;
                }
            }
            let state = SceneState {
                context: contexts[s].clone(),
                focal: scene.focal.clone(),
                observed: (0..scene.focal.len())
                    .map(|a| {
                        rows.agent_keys(a)
                            .into_iter()
                            .map(|mut k| {
                                k.row -= start;
                                k
                            })
                            .collect()
                    })
                    .collect(),
                cache,
                sequences,
                modes,
                horizon: (*horizon).clamp(1, config.future_tokens),
            };
            let first = state.step_output(steps);
            results.push((state, first));
        }
        Ok(results)
    }
}

/// A tensor's values on the host.
pub(super) fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, EngineError> {
    t.try_into_vec_as::<f32>()
        .map_err(|e| EngineError(format!("{e:?}")))
}
