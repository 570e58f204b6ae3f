//! The training forward (paper section 3.6): teacher forcing. Every focal agent's observed
//! tokens and its ground-truth future tokens go through the decoder at once; causality comes
//! from the temporal neighbour lists, which only ever list a token's own past and itself.

use burn::prelude::*;

use super::{
    batch::{BatchScene, DecoderBatch, Token, future_token},
    detokenizer::{Anchors, Decoded},
    int_tensor,
    model::AmpNetwork,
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
    /// The context encoder's dense future of every context agent token, `[context agent
    /// tokens, future_steps * 2]` (`None` when no scene has one): training regresses it.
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
        let config = self.config();
        let token_list: Vec<&SceneTokens> = scenes.iter().map(|s| s.tokens).collect();
        let (contexts, dense_future) = self.encode_context_with_dense(&token_list, None, device);
        let whole_sequence = config.history_tokens + config.future_tokens;
        let mut batch = DecoderBatch::new(
            config,
            whole_sequence,
            contexts.iter().map(BatchScene::fresh),
        );
        let mut predicting = Vec::new();
        let mut predicting_rows = Vec::new();
        for (s, scene) in scenes.iter().enumerate() {
            let observed = batch.observed(s, scene.tokens);
            for (a, focal) in scene.tokens.focal.iter().enumerate() {
                let mut keys = observed.agent_keys(a);
                predicting_rows.push(observed.last_query(a));
                predicting.push(PredictingToken {
                    scene: s,
                    agent: a,
                    chunk: 0,
                    pose: focal.current,
                });
                for u in 0..config.future_tokens - 1 {
                    let (pose, states, mask) =
                        future_token(focal, &scene.futures[a], u, config.steps_per_token);
                    let token = Token {
                        pose,
                        index: config.history_tokens + u,
                        states: &states,
                        mask: &mask,
                    };
                    predicting_rows.push(batch.push_next(s, token, &mut keys, None));
                    predicting.push(PredictingToken {
                        scene: s,
                        agent: a,
                        chunk: u + 1,
                        pose,
                    });
                }
            }
        }
        let (out, _) = batch.forward_fresh(self, device);
        let features = out.features.select(0, int_tensor(&predicting_rows, device));
        let types: Vec<usize> = predicting
            .iter()
            .map(|p| Anchors::type_row(scenes[p.scene].tokens.focal[p.agent].kind).unwrap_or(0))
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
