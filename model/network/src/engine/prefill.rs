//! Admitting scenes: context encoding, the observed tokens, and the first future token with
//! every goal mode.

use burn::prelude::*;
use rayon::prelude::*;

use super::{
    Engine, EngineError,
    fuse::{fuse_chunk, row_states},
    state::{LayerCache, SceneState, Sequence, StepOutput},
};
use crate::{
    attention::Arena,
    detokenizer::Anchors,
    int_tensor,
    observed::push_observed,
    queries::{QueryLists, context_table},
};
use amp_scene::{tokens::SceneTokens, trajectory::softmax};

/// Scenes prefilled in one forward at most. Larger groups gain nothing on a CPU (a scene's
/// PointNet inputs are already thousands of rows) but make every intermediate tensor so large
/// that the allocator maps fresh pages for it each time: with 16 scenes per forward, zeroing
/// those pages was a third of a 32-tick batch's time and peak RSS 620 MiB (4: 400 MiB).
const PREFILL_SCENES_PER_FORWARD: usize = 4;

/// One scene to admit, and how much of it to decode.
#[derive(Clone, Copy, Debug)]
pub struct DecodeRequest<'a> {
    /// The scene.
    pub tokens: &'a SceneTokens,
    /// Chunks to decode (clamped to 1 ..= the model's future tokens).
    pub horizon: usize,
    /// Goal modes decoded per focal agent: the highest-scoring at the first future token
    /// (clamped to 1 ..= the model's modes). Marginal sequences never see each other, so a kept
    /// mode's trajectory is the same whether or not the others are decoded (a joint rollout's
    /// candidates are drawn from the decoded modes, so it does depend on them).
    pub decode_modes: usize,
    /// A joint rollout of two focal agents (positions among the focal agents) and how many
    /// joint modes it decodes ([`SceneState::finish_joint`]); ignored unless the two are
    /// different focal agents.
    pub joint: Option<([usize; 2], usize)>,
}

impl<'a> DecodeRequest<'a> {
    /// All chunks up to `horizon`, every mode.
    pub fn new(tokens: &'a SceneTokens, horizon: usize) -> Self {
        Self {
            tokens,
            horizon,
            decode_modes: usize::MAX,
            joint: None,
        }
    }

    /// Also a joint rollout of `decode` joint modes of focal agents `pair`.
    pub fn with_joint_rollout(self, pair: [usize; 2], decode: usize) -> Self {
        Self {
            joint: Some((pair, decode)),
            ..self
        }
    }

    /// Only the `decode_modes` best modes per focal agent.
    pub fn with_decode_modes(self, decode_modes: usize) -> Self {
        Self {
            decode_modes,
            ..self
        }
    }

    /// The modes decoded per focal agent by a model of `modes` modes.
    fn modes_of(&self, modes: usize) -> usize {
        self.decode_modes.clamp(1, modes)
    }
}

/// The `keep` best of `logits` (ties to the lower mode), in mode order.
fn best_modes(logits: &[f32], keep: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..logits.len()).collect();
    order.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
    order.truncate(keep);
    order.sort_unstable();
    order
}

impl Engine<'_> {
    /// Admits `scenes`, returning each scene's state and its first step. Scenes are prefilled
    /// in batched forwards of up to [`PREFILL_SCENES_PER_FORWARD`], spread over the cores (a
    /// scene's prefill never depends on the others').
    pub fn prefill(
        &self,
        scenes: &[DecodeRequest<'_>],
    ) -> Result<Vec<(SceneState, StepOutput)>, EngineError> {
        let groups = scenes.len().min(rayon::current_num_threads()).max(1);
        let size = scenes
            .len()
            .div_ceil(groups)
            .clamp(1, PREFILL_SCENES_PER_FORWARD);
        let admitted: Vec<Vec<(SceneState, StepOutput)>> = scenes
            .par_chunks(size)
            .map(|group| self.prefill_together(group))
            .collect::<Result<_, _>>()?;
        Ok(admitted.into_iter().flatten().collect())
    }

    /// Admits `scenes` in one batched forward.
    fn prefill_together(
        &self,
        scenes: &[DecodeRequest<'_>],
    ) -> Result<Vec<(SceneState, StepOutput)>, EngineError> {
        let network = self.network;
        let config = network.config();
        let device = &self.device;
        let tokens: Vec<&SceneTokens> = scenes.iter().map(|s| s.tokens).collect();
        let contexts = network.encode_context(&tokens, self.map_cache.as_ref(), device);
        let (table, offsets) =
            context_table(&contexts.iter().collect::<Vec<_>>(), device, config.hidden);
        let mut lists = QueryLists::with_temporal_slots(config, config.history_tokens);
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
        let context = network.context_key_values(table);
        let tables: Vec<_> = context.iter().map(|c| c.tables()).collect();
        let out = network.decode(x, &tables, &neighbors, None);

        // Every mode is scored on the last observed token of each focal agent; the best
        // `decode_modes` of them are decoded.
        let modes = config.modes;
        let mut agent_rows = Vec::new();
        let mut agent_types = Vec::new();
        for (s, scene) in tokens.iter().enumerate() {
            for (a, focal) in scene.focal.iter().enumerate() {
                agent_rows.push(firsts[s] + (a + 1) * config.history_tokens - 1);
                agent_types.push(Anchors::type_row(focal.kind).unwrap_or(0));
            }
        }
        let features = out
            .features
            .clone()
            .select(0, int_tensor(&agent_rows, device));
        let logits = values(
            network
                .detokenizer()
                .mode_logits(features.clone(), int_tensor(&agent_types, device)),
        )?;
        let mut kept = Vec::with_capacity(agent_rows.len());
        let mut scores: Vec<Vec<f32>> = Vec::with_capacity(agent_rows.len());
        let (mut pair_rows, mut pair_types, mut pair_modes) = (Vec::new(), Vec::new(), Vec::new());
        let mut agent = 0;
        for (scene, request) in tokens.iter().zip(scenes) {
            let keep = request.modes_of(modes);
            for _ in &scene.focal {
                let agent_logits = &logits[agent * modes..(agent + 1) * modes];
                let best = best_modes(agent_logits, keep);
                for &mode in &best {
                    pair_rows.push(agent);
                    pair_types.push(agent_types[agent]);
                    pair_modes.push(mode);
                }
                let logits: Vec<f64> = agent_logits.iter().copied().map(f64::from).collect();
                scores.push(softmax(&logits).into_iter().map(|p| p as f32).collect());
                kept.push(best);
                agent += 1;
            }
        }
        let decoded = network.detokenizer().decode(
            features.select(0, int_tensor(&pair_rows, device)),
            int_tensor(&pair_types, device),
            int_tensor(&pair_modes, device),
        );
        let short = values(decoded.short)?;
        let long = values(decoded.long)?;

        let steps = config.steps_per_token;
        let future = config.future_steps();
        let mut results = Vec::with_capacity(scenes.len());
        let mut r = 0;
        let mut agent = 0;
        for (s, (request, rows)) in scenes.iter().zip(observed).enumerate() {
            let scene = request.tokens;
            let start = firsts[s];
            let count = scene.focal.len() * config.history_tokens;
            let context_rows = offsets[s]..offsets[s] + contexts[s].poses.len();
            let per_agent = request.modes_of(modes);
            let horizon = request.horizon.clamp(1, config.future_tokens);
            let joint = request.joint.filter(|(pair, _)| {
                pair[0] != pair[1] && pair.iter().all(|&a| a < scene.focal.len())
            });
            // Room for every sequence's future rows, a joint rollout's at most 2 per joint mode.
            let sequences = scene.focal.len() * per_agent + joint.map_or(0, |(_, d)| 2 * d);
            let future_rows = sequences * horizon;
            let cache = out
                .temporal
                .iter()
                .zip(&context)
                .map(|(own, context)| {
                    let context = context.rows(context_rows.clone());
                    LayerCache {
                        map: Arena::of(&context.map, 0),
                        agents: Arena::of(&context.agents, 0),
                        temporal: Arena::of(&own.rows(start..start + count), future_rows),
                        observed: count,
                    }
                })
                .collect();
            let mut sequences = Vec::with_capacity(scene.focal.len() * per_agent);
            for (a, focal) in scene.focal.iter().enumerate() {
                let frame = rows.agent_keys(a).last().map_or(focal.current, |k| k.pose);
                for &mode in &kept[agent] {
                    let short_states = row_states(&short, r, steps, &frame);
                    let long = vec![row_states(&long, r, future, &frame)];
                    sequences.push(Sequence {
                        agent: a,
                        mode,
                        partner: None,
                        states: fuse_chunk(&short_states, &long, 0, config.fuse_tau),
                        long,
                        token_poses: Vec::new(),
                        score: scores[agent][mode],
                    });
                    r += 1;
                }
                agent += 1;
            }
            let mut state = SceneState {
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
                horizon,
            };
            if let Some((pair, decode)) = joint {
                state.add_joint_rollout(pair, decode, config.nms_distance as f32);
            }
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
