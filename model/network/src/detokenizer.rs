//! The multi-modal detokenizer (paper section 3.5): goal-conditioned decoding of a focal token
//! into short-term (next `steps_per_token` states) and long-term (the whole horizon) predictions.
//!
//! Each of the `modes` long-term goals has a learnable embedding tied to its k-means anchor (per
//! agent type): embedding plus an MLP of the anchor's end point. A token is paired with a goal
//! (eq. 8), a short-term classifier over the short anchors weights their embeddings, and the
//! result updates the pair's feature before the two decoders (eq. 9). Mode scores are dot
//! products of one projection of the token with every goal: cheap for all `modes` at once, so
//! training decodes trajectories for the positive mode only.

use burn::{
    module::{Param, ParamId},
    nn::Initializer,
    prelude::*,
    tensor::{Int, activation::softmax},
};

use super::mlp::{Mlp, MlpConfig};
use amp_scene::{AgentType, config::AmpConfig};

/// Values per predicted state: x, y, cos and sin of the heading, in the token's frame.
pub const STATE_VALUES: usize = 4;

/// The anchors of the goal modes, per predictable agent type: end points at the horizon
/// (`long`, `types x modes x 2`) and at one token ahead (`short`, `types x short_modes x 2`), in
/// the agent's frame at the current step.
#[derive(Clone, Debug, PartialEq)]
pub struct Anchors {
    /// `types * modes * 2` values.
    pub long: Vec<f32>,
    /// `types * short_modes * 2` values.
    pub short: Vec<f32>,
}

/// Agent types that have anchors: every predictable one.
pub const ANCHOR_TYPES: usize = 3;

impl Anchors {
    /// A fixed spread of end points for a model that has not seen training data: a sunflower
    /// pattern over a forward half-disc sized by how far each type travels in 8 s. Training
    /// replaces these with k-means centres of the training set.
    pub fn spread(config: &AmpConfig) -> Self {
        let reach = [60.0f32, 10.0, 30.0];
        let horizon = config.future_steps() as f32;
        let short = reach.map(|r| r * config.steps_per_token as f32 / horizon);
        Self {
            long: sunflower(&reach, config.modes),
            short: sunflower(&short, config.short_modes),
        }
    }

    /// The type row of an agent type, for the predictable types.
    pub fn type_row(kind: AgentType) -> Option<usize> {
        match kind {
            AgentType::Vehicle => Some(0),
            AgentType::Pedestrian => Some(1),
            AgentType::Cyclist => Some(2),
            AgentType::Other => None,
        }
    }
}

fn sunflower(reach: &[f32], count: usize) -> Vec<f32> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    reach
        .iter()
        .flat_map(|&r| {
            (0..count).flat_map(move |i| {
                let radius = r * ((i as f32 + 0.5) / count as f32).sqrt();
                let angle = (i as f32 * golden).rem_euclid(std::f32::consts::PI)
                    - std::f32::consts::FRAC_PI_2;
                [radius * angle.cos(), radius * angle.sin()]
            })
        })
        .collect()
}

/// What the detokenizer produces for a batch of (token, goal) pairs.
#[derive(Clone, Debug)]
pub struct Decoded {
    /// `[pairs, short_modes]` short-term classifier logits.
    pub short_logits: Tensor<2>,
    /// `[pairs, steps_per_token, STATE_VALUES]`.
    pub short: Tensor<3>,
    /// `[pairs, future_steps, STATE_VALUES]`.
    pub long: Tensor<3>,
}

/// Goal embeddings, anchors, classifiers and decoders.
#[derive(Module, Debug)]
pub struct Detokenizer {
    goal_embedding: Param<Tensor<2>>,
    goal_anchor: Mlp,
    long_anchors: Param<Tensor<2>>,
    short_embedding: Param<Tensor<2>>,
    short_anchors: Param<Tensor<2>>,
    goal_query: Mlp,
    short_classifier: Mlp,
    short_update: Mlp,
    short_decoder: Mlp,
    long_decoder: Mlp,
    modes: usize,
    short_modes: usize,
    steps_per_token: usize,
    future_steps: usize,
    /// Whether the short-term classifier's weighted short-goal embeddings feed the short-term
    /// decoder (the ablation switch of the same name).
    short_goals: bool,
}

/// A non-trainable tensor that is saved with the weights.
fn constant(values: &[f32], rows: usize, device: &Device) -> Param<Tensor<2>> {
    let tensor = Tensor::from_data(TensorData::new(values.to_vec(), [rows, 2]), device);
    Param::initialized(ParamId::new(), tensor)
}

impl Detokenizer {
    /// Builds the detokenizer on `device` around `anchors`.
    pub fn new(config: &AmpConfig, anchors: &Anchors, device: &Device) -> Self {
        let h = config.hidden;
        let embedding = |rows: usize| {
            Initializer::Normal {
                mean: 0.0,
                std: 0.1,
            }
            .init([rows, h], device)
        };
        Self {
            goal_embedding: embedding(ANCHOR_TYPES * config.modes),
            goal_anchor: MlpConfig::new(2, h, h).init(device),
            long_anchors: constant(&anchors.long, ANCHOR_TYPES * config.modes, device),
            short_embedding: embedding(ANCHOR_TYPES * config.short_modes),
            short_anchors: constant(&anchors.short, ANCHOR_TYPES * config.short_modes, device),
            goal_query: MlpConfig::new(h, h, h).init(device),
            short_classifier: MlpConfig::new(2 * h, h, config.short_modes).init(device),
            short_update: MlpConfig::new(3 * h, h, h).init(device),
            short_decoder: MlpConfig::new(h, h, config.steps_per_token * STATE_VALUES).init(device),
            long_decoder: MlpConfig::new(h, h, config.future_steps() * STATE_VALUES).init(device),
            modes: config.modes,
            short_modes: config.short_modes,
            steps_per_token: config.steps_per_token,
            future_steps: config.future_steps(),
            short_goals: config.ablation.short_goals,
        }
    }

    /// The anchors this model was built around.
    pub fn anchors(&self) -> Result<Anchors, burn::tensor::TensorReadError> {
        Ok(Anchors {
            long: self.long_anchors.val().try_into_vec_as::<f32>()?,
            short: self.short_anchors.val().try_into_vec_as::<f32>()?,
        })
    }

    /// `[types * modes, hidden]`: every goal's embedding, tied to its anchor.
    fn goals(&self) -> Tensor<2> {
        self.goal_embedding.val() + self.goal_anchor.forward(self.long_anchors.val())
    }

    /// # Shapes
    /// - `tokens`: `[n, hidden]`; `types`: `[n]` anchor type rows
    /// - returns `[n, modes]`: every mode's logit for each token
    pub fn mode_logits(&self, tokens: Tensor<2>, types: Tensor<1, Int>) -> Tensor<2> {
        let n = tokens.dims()[0];
        let query = self.goal_query.forward(tokens);
        let all = query.matmul(self.goals().transpose());
        all.gather(1, block_index(types, self.modes, n))
    }

    /// # Shapes
    /// - `tokens`: `[n, hidden]`; `types`: `[n]` anchor type rows; `modes`: `[n]` goal modes
    pub fn decode(
        &self,
        tokens: Tensor<2>,
        types: Tensor<1, Int>,
        modes: Tensor<1, Int>,
    ) -> Decoded {
        let n = tokens.dims()[0];
        let h = tokens.dims()[1];
        let goal_rows = types.clone() * (self.modes as i64) + modes;
        let paired = Tensor::cat(vec![tokens, self.goals().select(0, goal_rows)], 1);
        let short_logits = self.short_classifier.forward(paired.clone());
        let intention = if self.short_goals {
            let weights = softmax(short_logits.clone(), 1);
            let short_rows =
                block_index(types, self.short_modes, n).reshape([n * self.short_modes]);
            let short_goals =
                self.short_embedding
                    .val()
                    .select(0, short_rows)
                    .reshape([n, self.short_modes, h]);
            (weights.unsqueeze_dim::<3>(2) * short_goals)
                .sum_dim(1)
                .reshape([n, h])
        } else {
            Tensor::zeros([n, h], &paired.device())
        };
        let feature = self
            .short_update
            .forward(Tensor::cat(vec![intention, paired], 1));
        Decoded {
            short_logits,
            short: self.short_decoder.forward(feature.clone()).reshape([
                n,
                self.steps_per_token,
                STATE_VALUES,
            ]),
            long: self
                .long_decoder
                .forward(feature)
                .reshape([n, self.future_steps, STATE_VALUES]),
        }
    }
}

/// `[n, width]` indices `type * width + j`: each row's block of a per-type table.
fn block_index(types: Tensor<1, Int>, width: usize, n: usize) -> Tensor<2, Int> {
    let device = types.device();
    let offsets = Tensor::<1, Int>::arange(0..width as i64, &device).reshape([1, width]);
    (types * (width as i64)).reshape([n, 1]) + offsets
}
