//! Admitting scenes: context encoding, the observed tokens, and the first future token with
//! every goal mode.

use burn::prelude::*;
use rayon::prelude::*;

use super::{
    Engine, EngineError,
    cache::{LayerCache, Projected},
    fuse::{fuse_chunk, row_states},
    request::DecodeRequest,
    rollouts::draw_modes,
    state::{SceneState, Sequence, StepOutput},
};
use crate::{
    batch::{BatchScene, DecoderBatch, Observed},
    detokenizer::Anchors,
    int_tensor,
    queries::SceneContext,
};
use amp_scene::{
    config::AmpConfig,
    tokens::{Pose, SceneTokens},
    trajectory::softmax,
};

/// Scenes prefilled in one forward at most: larger groups gain nothing on a CPU (a scene's
/// PointNet inputs are already thousands of rows) but make every intermediate tensor so large
/// that the allocator maps and zeroes fresh pages for it each time.
const PREFILL_SCENES_PER_FORWARD: usize = 4;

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

    /// Admits `scenes` in one batched forward: their observed tokens described, decoded, and
    /// each scene's first future token read back with its cache.
    fn prefill_together(
        &self,
        scenes: &[DecodeRequest<'_>],
    ) -> Result<Vec<(SceneState, StepOutput)>, EngineError> {
        let network = self.network;
        let config = network.config();
        let tokens: Vec<&SceneTokens> = scenes.iter().map(|s| s.tokens).collect();
        let contexts = network.encode_context(&tokens, self.map_cache.as_ref(), &self.device);
        let mut batch = DecoderBatch::new(
            config,
            config.history_tokens,
            contexts.iter().map(BatchScene::fresh),
        );
        let observed: Vec<Observed> = tokens
            .iter()
            .enumerate()
            .map(|(s, scene)| batch.observed(s, scene))
            .collect();
        let context_rows: Vec<_> = (0..scenes.len()).map(|s| batch.context_rows(s)).collect();
        let (out, context) = batch.forward_fresh(network, &self.device);
        let mut first = self
            .first_chunks(out.features, scenes, &observed)?
            .into_iter();
        let steps = config.steps_per_token;
        let mut results = Vec::with_capacity(scenes.len());
        for (s, (request, context_of_scene)) in scenes.iter().zip(contexts).enumerate() {
            let sequences = first.by_ref().take(request.tokens.focal.len()).flatten();
            let projected = Projected {
                temporal: &out.temporal,
                context: &context,
                context_rows: context_rows[s].clone(),
            };
            let state = admitted(
                request,
                context_of_scene,
                &observed[s],
                sequences.collect(),
                &projected,
                config,
            );
            let first = state.step_output(steps);
            results.push((state, first));
        }
        Ok(results)
    }

    /// Every goal mode scored on each focal agent's last observed token (`features`: the
    /// decoder's output of the batch), and the best [`super::DecodePlan::modes`] of them
    /// decoded: per focal agent (scene-major), its first-chunk sequences in mode order. A
    /// rollout plan's agents decode their drawn mode of each rollout instead, in rollout order.
    fn first_chunks(
        &self,
        features: Tensor<2>,
        scenes: &[DecodeRequest<'_>],
        observed: &[Observed],
    ) -> Result<Vec<Vec<Sequence>>, EngineError> {
        let config = self.network.config();
        let device = &self.device;
        let detokenizer = self.network.detokenizer();
        let focal: Vec<(usize, usize)> = scenes
            .iter()
            .enumerate()
            .flat_map(|(s, r)| (0..r.tokens.focal.len()).map(move |a| (s, a)))
            .collect();
        let rows: Vec<usize> = focal
            .iter()
            .map(|&(s, a)| observed[s].last_query(a))
            .collect();
        let types: Vec<usize> = focal
            .iter()
            .map(|&(s, a)| Anchors::type_row(scenes[s].tokens.focal[a].kind).unwrap_or(0))
            .collect();
        let features = features.select(0, int_tensor(&rows, device));
        let logits = values(detokenizer.mode_logits(features.clone(), int_tensor(&types, device)))?;
        let logits: Vec<&[f32]> = logits.chunks(config.modes).collect();
        // (focal agent, mode) of every first-chunk sequence, agent by agent.
        let decodes: Vec<(usize, usize)> = focal
            .iter()
            .zip(&logits)
            .enumerate()
            .flat_map(|(f, (&(s, a), logits))| {
                let modes = match scenes[s].plan.rollouts() {
                    Some(rollouts) => draw_modes(logits, &rollouts, a),
                    None => best_modes(logits, scenes[s].plan.modes()),
                };
                modes.into_iter().map(move |mode| (f, mode))
            })
            .collect();
        let column = |pick: &dyn Fn(&(usize, usize)) -> usize| {
            int_tensor(&decodes.iter().map(pick).collect::<Vec<_>>(), device)
        };
        let decoded = detokenizer.decode(
            features.select(0, column(&|d| d.0)),
            column(&|d| types[d.0]),
            column(&|d| d.1),
        );
        let (short, long) = (values(decoded.short)?, values(decoded.long)?);
        let mut sequences: Vec<Vec<Sequence>> = vec![Vec::new(); focal.len()];
        for (r, &(f, mode)) in decodes.iter().enumerate() {
            let (s, a) = focal[f];
            let frame = observed[s]
                .agent_keys(a)
                .last()
                .map_or(scenes[s].tokens.focal[a].current, |k| k.pose);
            let scores = softmax(&logits[f].iter().copied().map(f64::from).collect::<Vec<_>>());
            sequences[f].push(first_sequence(
                a,
                mode,
                scores[mode],
                (&short, &long, r),
                &frame,
                config,
            ));
        }
        Ok(sequences)
    }
}

/// Agent `agent`'s first-chunk sequence of goal mode `mode`, its predictions row `row` of the
/// decoded `(short, long)` (token frame `frame`).
fn first_sequence(
    agent: usize,
    mode: usize,
    score: f64,
    (short, long, row): (&[f32], &[f32], usize),
    frame: &Pose,
    config: &AmpConfig,
) -> Sequence {
    let long = vec![row_states(long, row, config.future_steps(), frame)];
    let short = row_states(short, row, config.steps_per_token, frame);
    Sequence {
        agent,
        mode,
        group: None,
        states: fuse_chunk(&short, &long, 0, config.fuse_tau),
        long,
        token_poses: Vec::new(),
        score: score as f32,
    }
}

/// A freshly admitted scene: its context, its observed tokens' keys and projections
/// (`observed`, as laid out in the prefill forward), its first-chunk `sequences`, and room in
/// each layer's cache for every future token its plan decodes.
fn admitted(
    request: &DecodeRequest<'_>,
    context: SceneContext,
    observed: &Observed,
    sequences: Vec<Sequence>,
    projected: &Projected<'_>,
    config: &AmpConfig,
) -> SceneState {
    let plan = request.plan;
    let focal = &request.tokens.focal;
    let mut state = SceneState {
        context,
        focal: focal.clone(),
        observed: (0..focal.len()).map(|a| observed.cached_keys(a)).collect(),
        cache: LayerCache::cut(
            projected,
            observed.queries(),
            plan.sequences() * plan.horizon(),
        ),
        sequences,
        horizon: plan.horizon(),
        rollouts: 0,
    };
    if let Some((pair, decode)) = plan.joint() {
        state.add_joint_rollout(pair, decode, config.nms_distance as f32);
    }
    if let Some(rollouts) = plan.rollouts() {
        state.arrange_rollouts(rollouts.count, rollouts.interactive);
    }
    state
}

/// A tensor's values on the host.
pub(super) fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, EngineError> {
    t.try_into_vec_as::<f32>()
        .map_err(|e| EngineError(format!("{e:?}")))
}
