//! Every hyper-parameter of the AMP network, in one serialisable struct that travels with the
//! weights. Three presets: `tiny` for tests, `small` (the shipped default) and `paper` (the
//! paper's main model).

use serde::{Deserialize, Serialize};

use crate::trajectory::Confidence;

/// The shape and behaviour of one AMP model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AmpConfig {
    /// Preset name, for reports.
    pub name: String,
    /// Token width H.
    pub hidden: usize,
    /// Attention heads; `hidden` must be a multiple.
    pub heads: usize,
    /// Context encoder layers.
    pub encoder_layers: usize,
    /// Future decoder layers.
    pub decoder_layers: usize,
    /// Width of a relative pose encoding `Pos(i, j)`: the per-pair part of every attention,
    /// kept small because it is computed for every pair.
    pub pose_hidden: usize,
    /// Fourier frequencies per relative pose component.
    pub fourier_bands: usize,
    /// Points per map token (a polyline chunk).
    pub map_points: usize,
    /// Map tokens kept per scene, nearest the focal agents first.
    pub max_map_tokens: usize,
    /// Non-focal agents kept as context per scene, nearest the focal agents first.
    pub max_context_agents: usize,
    /// Neighbours of each token in the context encoder's local self-attention.
    pub encoder_neighbors: usize,
    /// Map tokens each focal token attends to in the decoder.
    pub decoder_map_neighbors: usize,
    /// Non-focal tokens each focal token attends to in the decoder.
    pub decoder_agent_neighbors: usize,
    /// Long-term goal modes K_long (one sequence per mode at inference).
    pub modes: usize,
    /// Short-term goal anchors K_short.
    pub short_modes: usize,
    /// States per token T_token (10 Hz steps).
    pub steps_per_token: usize,
    /// Observed tokens per agent L_obs.
    pub history_tokens: usize,
    /// Future tokens per agent L_future.
    pub future_tokens: usize,
    /// Dropout rate in training.
    pub dropout: f64,
    /// Exponent of the fuse weights (eq. 10).
    pub fuse_tau: f64,
    /// End points closer than this (metres) are suppressed by NMS.
    pub nms_distance: f64,
    /// The confidence of each final trajectory, learned on the model's own rollouts
    /// (`amp-model calibrate`); without one, the first token's scores rank them. Weights files
    /// written before it existed have none.
    #[serde(default)]
    pub confidence: Option<Confidence>,
    /// The paper's ablations as switches (all on: the full model). Weights files written
    /// before they existed have every switch on.
    #[serde(default)]
    pub ablation: Ablation,
}

/// Parts of the model the paper ablates (Tables 3-5, section 3.6), each of which can be switched
/// off; a switched-off part is skipped in training and at inference alike, so a model trained
/// without it serves without it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Ablation {
    /// The relative pose encoding of eq. 3 in every attention (off: every pair is encoded as
    /// if its two elements stood at the same pose, so no attention knows where its keys are,
    /// the paper's "w/o Spatial"; the neighbour lists are still chosen by distance).
    pub relative_pose: bool,
    /// The learnable temporal position embedding (TPE) added to the queries of the decoder's
    /// map and agent cross-attentions.
    pub temporal_embedding: bool,
    /// RoPE on the queries and keys of the decoder's temporal self-attention (off: no temporal
    /// position there but what the relative poses carry).
    pub rope: bool,
    /// The decoder's spatial self-attention among focal agents on observed steps (and between
    /// a joint rollout's pair, which without it decodes as two marginal rollouts).
    pub spatial_attention: bool,
    /// The short-term classifier and the short-goal embeddings it weights (eq. 8): off, the
    /// short-term decoder sees the token and its goal alone, and the classifier is not trained.
    pub short_goals: bool,
    /// Moving non-focal agents as extra training targets (section 3.6).
    pub extra_targets: bool,
    /// Freezing BatchNorm's running statistics from the training's freeze epoch on (section
    /// 3.6, "F-BN"); off, they follow the data to the last epoch. Training only: inference
    /// reads the statistics either way.
    pub batch_norm_freeze: bool,
}

impl Default for Ablation {
    fn default() -> Self {
        Self {
            relative_pose: true,
            temporal_embedding: true,
            rope: true,
            spatial_attention: true,
            short_goals: true,
            extra_targets: true,
            batch_norm_freeze: true,
        }
    }
}

impl AmpConfig {
    /// A model small enough for unit tests.
    pub fn tiny() -> Self {
        Self {
            name: "tiny".into(),
            hidden: 32,
            heads: 2,
            encoder_layers: 1,
            decoder_layers: 1,
            pose_hidden: 16,
            fourier_bands: 4,
            map_points: 20,
            max_map_tokens: 64,
            max_context_agents: 16,
            encoder_neighbors: 8,
            decoder_map_neighbors: 8,
            decoder_agent_neighbors: 4,
            modes: 16,
            short_modes: 8,
            ..Self::small()
        }
    }

    /// The shipped default.
    pub fn small() -> Self {
        Self {
            name: "small".into(),
            hidden: 128,
            heads: 4,
            encoder_layers: 2,
            decoder_layers: 2,
            pose_hidden: 32,
            fourier_bands: 8,
            map_points: 20,
            max_map_tokens: 256,
            max_context_agents: 64,
            encoder_neighbors: 16,
            decoder_map_neighbors: 32,
            decoder_agent_neighbors: 16,
            modes: 64,
            short_modes: 16,
            steps_per_token: 5,
            history_tokens: 2,
            future_tokens: 16,
            dropout: 0.1,
            fuse_tau: 0.5,
            nms_distance: 2.5,
            confidence: None,
            ablation: Ablation::default(),
        }
    }

    /// The paper's main model: H = 512, 6 + 6 layers, 768 map tokens.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            hidden: 512,
            heads: 8,
            encoder_layers: 6,
            decoder_layers: 6,
            pose_hidden: 64,
            fourier_bands: 16,
            max_map_tokens: 768,
            max_context_agents: 128,
            short_modes: 64,
            ..Self::small()
        }
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "small" => Some(Self::small()),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// Checks the relations between fields; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("hidden", self.hidden),
            ("heads", self.heads),
            ("encoder_layers", self.encoder_layers),
            ("decoder_layers", self.decoder_layers),
            ("pose_hidden", self.pose_hidden),
            ("fourier_bands", self.fourier_bands),
            ("max_map_tokens", self.max_map_tokens),
            ("encoder_neighbors", self.encoder_neighbors),
            ("decoder_map_neighbors", self.decoder_map_neighbors),
            ("decoder_agent_neighbors", self.decoder_agent_neighbors),
            ("modes", self.modes),
            ("short_modes", self.short_modes),
            ("steps_per_token", self.steps_per_token),
            ("history_tokens", self.history_tokens),
            ("future_tokens", self.future_tokens),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(format!("{name} must be positive"));
        }
        if !self.hidden.is_multiple_of(self.heads) {
            return Err(format!(
                "hidden ({}) must be a multiple of heads ({})",
                self.hidden, self.heads
            ));
        }
        if self.map_points < 2 {
            return Err(format!(
                "map_points must be at least 2, got {}",
                self.map_points
            ));
        }
        let observed = self.history_tokens * self.steps_per_token;
        if observed + 1 > crate::HISTORY_STEPS {
            return Err(format!(
                "history_tokens x steps_per_token ({observed}) must leave one of the {} observed states before the first token",
                crate::HISTORY_STEPS
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout must be in [0, 1), got {}", self.dropout));
        }
        self.confidence
            .as_ref()
            .map_or(Ok(()), Confidence::validate)
    }

    /// States of the full predicted future.
    pub fn future_steps(&self) -> usize {
        self.future_tokens * self.steps_per_token
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_distinct() {
        for name in ["tiny", "small", "paper"] {
            let config = AmpConfig::preset(name).unwrap();
            assert_eq!(config.name, name);
            config.validate().unwrap();
        }
        assert_eq!(AmpConfig::small().future_steps(), 80);
        assert_eq!(AmpConfig::paper().hidden, 512);
        assert!(AmpConfig::preset("huge").is_none());
    }

    #[test]
    fn inconsistent_configs_are_refused_by_field() {
        let bad = AmpConfig {
            heads: 3,
            ..AmpConfig::small()
        };
        assert!(bad.validate().unwrap_err().contains("multiple of heads"));
        let bad = AmpConfig {
            history_tokens: 3,
            ..AmpConfig::small()
        };
        assert!(bad.validate().unwrap_err().starts_with("history_tokens"));
        let bad = AmpConfig {
            modes: 0,
            ..AmpConfig::small()
        };
        assert_eq!(bad.validate().unwrap_err(), "modes must be positive");
    }
}
