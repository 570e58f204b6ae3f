//! What one scene asks of the engine, resolved against the model once: the engine decodes a
//! [`DecodePlan`] as it stands, and a batching scheduler budgets by the same plan's
//! [`DecodePlan::sequences`], so the two can never count differently.

use amp_scene::{config::AmpConfig, tokens::SceneTokens};

/// How much of one scene to decode: every value is one the model can decode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecodePlan {
    focal_agents: usize,
    model_modes: usize,
    horizon: usize,
    modes: usize,
    joint: Option<([usize; 2], usize)>,
    rollouts: Option<Rollouts>,
}

/// Closed-loop rollouts of every focal agent together: in each rollout every agent follows one
/// goal mode drawn from its first-token probabilities, and at every future step each agent's
/// new token attends to the other agents' tokens of the same rollout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rollouts {
    /// Rollouts of the scene.
    pub count: usize,
    /// Seed of the mode draws: rollout `r`'s draw for focal agent `a` depends only on the seed,
    /// `r`, `a` and the scene, never on batch mates.
    pub seed: u64,
    /// Temperature of the draws: the logits are divided by it (1: the model's probabilities;
    /// towards 0: the most likely mode).
    pub temperature: f64,
    /// Whether a rollout's agents attend to each other's future tokens (`false`: the
    /// independent ablation, each agent rolled out as if alone after the observed steps).
    pub interactive: bool,
    /// Index of the first rollout decoded: rollout `r` of the plan draws as rollout
    /// `first + r`, so rollouts decoded apart (one scene per rollout) draw what they would
    /// together.
    pub first: usize,
}

/// The lowest temperature a draw uses: below it the most likely mode is drawn anyway.
const MIN_TEMPERATURE: f64 = 1e-3;

impl DecodePlan {
    /// Every goal mode of every focal agent of `tokens`, `horizon` tokens ahead (clamped to
    /// 1 ..= the model's future tokens).
    pub fn new(config: &AmpConfig, tokens: &SceneTokens, horizon: usize) -> Self {
        let model_modes = config.modes.max(1);
        Self {
            focal_agents: tokens.focal.len(),
            model_modes,
            horizon: horizon.clamp(1, config.future_tokens.max(1)),
            modes: model_modes,
            joint: None,
            rollouts: None,
        }
    }

    /// Only the `decode_modes` best goal modes per focal agent at the first future token
    /// (clamped to 1 ..= the model's modes). Marginal sequences never see each other, so a
    /// kept mode's trajectory is the same whether or not the others are decoded (a joint
    /// rollout's candidates are drawn from the decoded modes, so it does depend on them).
    pub fn with_decode_modes(self, decode_modes: usize) -> Self {
        Self {
            modes: decode_modes.clamp(1, self.model_modes),
            ..self
        }
    }

    /// Also a joint rollout of `decode` joint modes of focal agents `pair` (positions among
    /// the focal agents), whose tokens attend to each other at every step
    /// ([`super::SceneState::finish_joint`]); none unless the two are different focal agents,
    /// and none in a rollout plan.
    pub fn with_joint_rollout(self, pair: [usize; 2], decode: usize) -> Self {
        let valid = pair[0] != pair[1]
            && pair.iter().all(|&a| a < self.focal_agents)
            && self.rollouts.is_none();
        Self {
            joint: (valid && decode > 0).then_some((pair, decode)),
            ..self
        }
    }

    /// Closed-loop rollouts of all focal agents instead of their marginal modes: `count`
    /// (at least 1) rollouts, modes drawn with `seed` at `temperature` (see [`Rollouts`]).
    /// A rollout plan decodes no marginal modes and no joint pair.
    pub fn with_rollouts(self, count: usize, seed: u64, temperature: f64) -> Self {
        let temperature = if temperature.is_finite() {
            temperature.max(MIN_TEMPERATURE)
        } else {
            1.0
        };
        Self {
            joint: None,
            rollouts: Some(Rollouts {
                count: count.max(1),
                seed,
                temperature,
                interactive: true,
                first: 0,
            }),
            ..self
        }
    }

    /// The same rollouts with each agent blind to the others' future tokens: the independent
    /// ablation of closed-loop rollouts (no change to a plan without rollouts).
    pub fn independent(self) -> Self {
        Self {
            rollouts: self.rollouts.map(|r| Rollouts {
                interactive: false,
                ..r
            }),
            ..self
        }
    }

    /// The same rollouts numbered from `first` (no change to a plan without rollouts): see
    /// [`Rollouts::first`].
    pub fn from_rollout(self, first: usize) -> Self {
        Self {
            rollouts: self.rollouts.map(|r| Rollouts { first, ..r }),
            ..self
        }
    }

    /// The rollouts, if this plan decodes rollouts.
    pub fn rollouts(&self) -> Option<Rollouts> {
        self.rollouts
    }

    /// Future tokens to decode.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Goal modes decoded per focal agent.
    pub fn modes(&self) -> usize {
        self.modes
    }

    /// The joint rollout's pair and joint modes, if there is one.
    pub fn joint(&self) -> Option<([usize; 2], usize)> {
        self.joint
    }

    /// The sequences the scene decodes once admitted: one per focal agent and decoded mode,
    /// then two per joint mode; or one per focal agent and rollout. The scene's cache and a
    /// scheduler's budget are sized by it.
    pub fn sequences(&self) -> usize {
        match self.rollouts {
            Some(rollouts) => self.focal_agents * rollouts.count,
            None => self.focal_agents * self.modes + self.joint.map_or(0, |(_, joint)| 2 * joint),
        }
    }
}

/// One scene to admit, and its plan.
#[derive(Clone, Copy, Debug)]
pub struct DecodeRequest<'a> {
    /// The scene.
    pub tokens: &'a SceneTokens,
    /// What to decode of it (made for these tokens: [`DecodePlan::new`]).
    pub plan: DecodePlan,
}

impl<'a> DecodeRequest<'a> {
    /// All goal modes of `tokens`, `horizon` tokens ahead, by a model of `config`.
    pub fn new(config: &AmpConfig, tokens: &'a SceneTokens, horizon: usize) -> Self {
        Self {
            tokens,
            plan: DecodePlan::new(config, tokens, horizon),
        }
    }

    /// Only the `decode_modes` best modes per focal agent ([`DecodePlan::with_decode_modes`]).
    pub fn with_decode_modes(self, decode_modes: usize) -> Self {
        Self {
            plan: self.plan.with_decode_modes(decode_modes),
            ..self
        }
    }

    /// Also a joint rollout ([`DecodePlan::with_joint_rollout`]).
    pub fn with_joint_rollout(self, pair: [usize; 2], decode: usize) -> Self {
        Self {
            plan: self.plan.with_joint_rollout(pair, decode),
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_scene::tokens::{FocalAgent, Pose};

    fn scene(focal_agents: usize) -> SceneTokens {
        let focal = FocalAgent {
            current: Pose::new(0.0, 0.0, 0.0),
            kind: amp_scene::AgentType::Vehicle,
            length: 4.5,
            width: 2.0,
        };
        SceneTokens {
            map: Vec::new(),
            context_agents: Vec::new(),
            focal_history: vec![Vec::new(); focal_agents],
            focal: vec![focal; focal_agents],
        }
    }

    #[test]
    fn a_plan_counts_every_sequence_it_decodes() {
        let config = AmpConfig::small();
        let tokens = scene(3);
        let all = DecodePlan::new(&config, &tokens, 16);
        assert_eq!(all.sequences(), 3 * config.modes);
        let some = all.with_decode_modes(6);
        assert_eq!(some.sequences(), 18);
        assert_eq!(some.with_joint_rollout([0, 2], 18).sequences(), 18 + 36);
        let rollouts = some
            .with_joint_rollout([0, 2], 18)
            .with_rollouts(32, 7, 1.0);
        assert_eq!(rollouts.sequences(), 3 * 32);
        assert_eq!(rollouts.joint(), None);
        assert_eq!(
            all.with_rollouts(0, 0, 0.0)
                .rollouts()
                .map(|r| (r.count, r.temperature)),
            Some((1, 1e-3))
        );
        assert_eq!(
            all.with_rollouts(4, 0, f64::NAN)
                .rollouts()
                .map(|r| r.temperature),
            Some(1.0)
        );
    }

    #[test]
    fn a_plan_holds_only_what_the_model_can_decode() {
        let config = AmpConfig::small();
        let tokens = scene(2);
        let plan = DecodePlan::new(&config, &tokens, 1000);
        assert_eq!(plan.horizon(), config.future_tokens);
        assert_eq!(DecodePlan::new(&config, &tokens, 0).horizon(), 1);
        assert_eq!(plan.with_decode_modes(0).modes(), 1);
        assert_eq!(plan.with_decode_modes(usize::MAX).modes(), config.modes);
        for pair in [[0, 0], [0, 2], [5, 1]] {
            let joint = plan.with_joint_rollout(pair, 6);
            assert_eq!(joint.joint(), None, "{pair:?}");
            assert_eq!(joint.sequences(), plan.sequences());
        }
        assert_eq!(plan.with_joint_rollout([1, 0], 0).joint(), None);
        assert_eq!(
            plan.with_joint_rollout([1, 0], 6).joint(),
            Some(([1, 0], 6))
        );
    }
}
