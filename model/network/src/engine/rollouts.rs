//! Closed-loop rollouts of a whole scene: every focal agent decoded in each rollout, its goal
//! mode drawn from the model's first-token probabilities, and at every future step each
//! agent's new token attends to the other agents' tokens of the same rollout (the spatial
//! attention of observed steps), so agents react to what the others do in this rollout. The
//! observed prefix and the map are encoded once for all rollouts; each token is projected once
//! into the cache, as for marginal modes.

use amp_scene::trajectory::softmax;
use amp_support::seeded::{Uniform, mix};

use super::{
    request::Rollouts,
    state::{ModeStep, SceneState, Sequence, Trajectory},
};

/// The goal mode of focal agent `agent` in each rollout: drawn from `logits` divided by the
/// temperature, by a generator seeded only with the seed, the rollout and the agent.
pub(super) fn draw_modes(logits: &[f32], rollouts: &Rollouts, agent: usize) -> Vec<usize> {
    let scaled: Vec<f64> = logits
        .iter()
        .map(|&l| f64::from(l) / rollouts.temperature)
        .collect();
    let probabilities = softmax(&scaled);
    (0..rollouts.count)
        .map(|r| {
            let rollout = (rollouts.first + r) as u64;
            let key = mix(mix(rollouts.seed) ^ mix(rollout) ^ mix(!(agent as u64)));
            let u = Uniform::new(key).next_f64();
            let mut cumulative = 0.0;
            probabilities
                .iter()
                .position(|p| {
                    cumulative += p;
                    u < cumulative
                })
                .unwrap_or(probabilities.len().saturating_sub(1))
        })
        .collect()
}

impl SceneState {
    /// Orders a freshly admitted rollout scene's sequences (agent-major, each agent's in
    /// rollout order) rollout-major and, for interactive rollouts, groups each rollout's
    /// agents.
    pub(super) fn arrange_rollouts(&mut self, count: usize, interactive: bool) {
        let agents = self.focal.len();
        let mut by_agent: Vec<std::vec::IntoIter<Sequence>> = Vec::with_capacity(agents);
        let mut sequences = std::mem::take(&mut self.sequences).into_iter();
        for _ in 0..agents {
            by_agent.push(
                sequences
                    .by_ref()
                    .take(count)
                    .collect::<Vec<_>>()
                    .into_iter(),
            );
        }
        for r in 0..count {
            let group = r * agents..(r + 1) * agents;
            for own in &mut by_agent {
                if let Some(sequence) = own.next() {
                    self.sequences.push(Sequence {
                        group: interactive.then(|| group.clone()),
                        ..sequence
                    });
                }
            }
        }
        self.rollouts = count;
    }

    /// Per rollout, each focal agent's sequence.
    fn rollout_sequences(&self) -> Vec<&[Sequence]> {
        if self.rollouts == 0 {
            return Vec::new();
        }
        self.sequences.chunks(self.focal.len().max(1)).collect()
    }

    /// The latest chunk of every rollout.
    pub(super) fn rollout_steps(&self, chunk: usize, steps_per_token: usize) -> Vec<Vec<ModeStep>> {
        self.rollout_sequences()
            .into_iter()
            .map(|agents| {
                agents
                    .iter()
                    .map(|s| s.mode_step(chunk, steps_per_token))
                    .collect()
            })
            .collect()
    }

    /// Per rollout, every focal agent's trajectory (request order); empty unless the plan
    /// decoded rollouts. A trajectory's probability is its mode's first-token probability.
    pub fn finish_rollouts(&self) -> Vec<Vec<Trajectory>> {
        self.rollout_sequences()
            .into_iter()
            .map(|agents| {
                agents
                    .iter()
                    .map(|s| Trajectory {
                        mode: s.mode,
                        probability: s.score,
                        states: s.states.clone(),
                    })
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rollouts(count: usize, seed: u64, temperature: f64) -> Rollouts {
        Rollouts {
            count,
            seed,
            temperature,
            interactive: true,
            first: 0,
        }
    }

    #[test]
    fn draws_follow_the_probabilities_and_the_seed() {
        let logits = [0.0, (3.0_f32).ln(), f32::NEG_INFINITY];
        let many = draw_modes(&logits, &rollouts(4000, 1, 1.0), 0);
        let ones = many.iter().filter(|&&m| m == 1).count() as f64 / 4000.0;
        assert!((ones - 0.75).abs() < 0.03, "{ones}");
        assert!(
            many.iter().all(|&m| m < 2),
            "a mode of probability 0 is never drawn"
        );
        assert_eq!(draw_modes(&logits, &rollouts(32, 1, 1.0), 0), many[..32]);
        assert_ne!(draw_modes(&logits, &rollouts(32, 2, 1.0), 0), many[..32]);
        assert_ne!(draw_modes(&logits, &rollouts(32, 1, 1.0), 1), many[..32]);
        let cold = draw_modes(&logits, &rollouts(200, 1, 1e-3), 0);
        assert!(
            cold.iter().all(|&m| m == 1),
            "a cold draw takes the most likely mode"
        );
    }
}
