//! A confidence for each decoded trajectory, learned on the model's own rollouts.
//!
//! The goal classifier scores every mode at the first future token, before any mode is decoded,
//! so its score is a belief about the one-shot trajectory of that mode. The served trajectory is
//! the rollout, which drifts from it (more for vehicles than for pedestrians), and rollouts of
//! different modes often end at the same place: the first token's score alone then ranks them
//! badly (fused vehicle mAP at 8 s 0.05 against the one-shot trajectories' 0.18 with the same
//! scores). A [`Confidence`] rescores each rollout from what is known once all are decoded:
//! its first-token probability, how much probability the rollouts that end near it carry, how
//! far it drifted from its own one-shot trajectory, and how far it goes. The weights are fitted
//! per agent type on rollouts of scenes the model did not train on (`amp-model calibrate`) as a
//! conditional logit whose label is the rollout that ends nearest the truth, which is what the
//! classifier itself was trained to pick among one-shot trajectories.

use serde::{Deserialize, Serialize};

use crate::AgentType;

/// Features per candidate.
pub const FEATURES: usize = 4;

/// The weights that leave the first token's scores as they are.
pub const FIRST_TOKEN_WEIGHTS: [f64; FEATURES] = [1.0, 0.0, 0.0, 0.0];

/// Smallest probability taken into a logarithm.
const FLOOR: f64 = 1e-9;

/// The weights of the learned confidence, one row per predictable agent type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Confidence {
    /// Per agent type in [`AgentType::ALL`] order (vehicle, pedestrian, cyclist), the weight of
    /// each feature of [`features`]. `[1, 0, 0, 0]` is the first token's score unchanged.
    pub weights: Vec<[f64; FEATURES]>,
    /// Width (metres) of the Gaussian kernel of the end-point density.
    pub bandwidth: f64,
}

/// One decoded rollout of an agent, as the confidence sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Its mode's probability among all the agent's modes at the first future token.
    pub probability: f32,
    /// Where the rollout ends (scene frame).
    pub end: [f64; 2],
    /// Where its mode's one-shot trajectory is at the same step.
    pub one_shot_end: [f64; 2],
    /// Where the agent is now.
    pub start: [f64; 2],
}

/// The features of each candidate: `ln p`; `ln` of the probability carried by the candidates
/// ending near it (a Gaussian kernel of `bandwidth` over end points, itself included);
/// `ln(1 + drift)`, the distance from its one-shot end point; `ln(1 + length)`, the distance
/// from the start to its end.
pub fn features(candidates: &[Candidate], bandwidth: f64) -> Vec<[f64; FEATURES]> {
    let spread = 2.0 * bandwidth * bandwidth;
    candidates
        .iter()
        .map(|c| {
            let density: f64 = candidates
                .iter()
                .map(|o| f64::from(o.probability) * (-squared(c.end, o.end) / spread).exp())
                .sum();
            [
                f64::from(c.probability).max(FLOOR).ln(),
                density.max(FLOOR).ln(),
                squared(c.end, c.one_shot_end).sqrt().ln_1p(),
                squared(c.end, c.start).sqrt().ln_1p(),
            ]
        })
        .collect()
}

fn squared(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

impl Confidence {
    /// The first token's scores unchanged, for every type.
    pub fn first_token(bandwidth: f64) -> Self {
        Self {
            weights: vec![FIRST_TOKEN_WEIGHTS; 3],
            bandwidth,
        }
    }

    /// The weights of agents of `kind` (the first token's score for a type without a row).
    pub fn weights_of(&self, kind: AgentType) -> [f64; FEATURES] {
        self.weights
            .get(kind.index())
            .copied()
            .unwrap_or(FIRST_TOKEN_WEIGHTS)
    }

    /// The candidates' confidences: a softmax over the agent's candidates of the weighted
    /// features, so they sum to one.
    pub fn scores(&self, kind: AgentType, candidates: &[Candidate]) -> Vec<f32> {
        let weights = self.weights_of(kind);
        let logits: Vec<f64> = features(candidates, self.bandwidth)
            .iter()
            .map(|f| dot(&weights, f))
            .collect();
        softmax(&logits).into_iter().map(|p| p as f32).collect()
    }

    /// Checks that the weights can be used: a row per predictable type, finite weights, a
    /// positive bandwidth; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.weights.len() != 3 {
            return Err(format!(
                "confidence.weights has {} rows; it needs one per predictable agent type (3)",
                self.weights.len()
            ));
        }
        if self.weights.iter().flatten().any(|w| !w.is_finite()) {
            return Err("confidence.weights holds a value that is not finite".into());
        }
        if !(self.bandwidth.is_finite() && self.bandwidth > 0.0) {
            return Err(format!(
                "confidence.bandwidth is {}; it must be a positive number of metres",
                self.bandwidth
            ));
        }
        Ok(())
    }
}

/// `a · b`.
pub fn dot(a: &[f64; FEATURES], b: &[f64; FEATURES]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Softmax, shifted by the maximum for stability.
pub fn softmax(logits: &[f64]) -> Vec<f64> {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exp: Vec<f64> = logits.iter().map(|l| (l - max).exp()).collect();
    let total: f64 = exp.iter().sum();
    exp.iter().map(|e| e / total).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(probability: f32, end: [f64; 2], one_shot_end: [f64; 2]) -> Candidate {
        Candidate {
            probability,
            end,
            one_shot_end,
            start: [0.0, 0.0],
        }
    }

    #[test]
    fn the_first_token_weights_keep_the_scores_renormalised() {
        let candidates = [
            candidate(0.5, [10.0, 0.0], [10.0, 0.0]),
            candidate(0.2, [10.5, 0.0], [12.0, 0.0]),
            candidate(0.1, [0.0, 8.0], [0.0, 8.0]),
        ];
        let scores = Confidence::first_token(2.0).scores(AgentType::Vehicle, &candidates);
        for (s, p) in scores.iter().zip([0.5, 0.2, 0.1]) {
            assert!((s - p / 0.8).abs() < 1e-6, "{scores:?}");
        }
    }

    #[test]
    fn density_counts_the_probability_of_near_ends_and_drift_the_distance_from_one_shot() {
        let candidates = [
            candidate(0.3, [10.0, 0.0], [13.0, 4.0]),
            candidate(0.3, [10.0, 0.0], [10.0, 0.0]),
            candidate(0.4, [0.0, 50.0], [0.0, 50.0]),
        ];
        let f = features(&candidates, 1.0);
        assert!((f[0][1] - 0.6f64.ln()).abs() < 1e-6, "two ends share 0.6");
        assert!(
            (f[2][1] - 0.4f64.ln()).abs() < 1e-6,
            "a lone end has its own"
        );
        assert!((f[0][2] - 5.0f64.ln_1p()).abs() < 1e-12);
        assert_eq!(f[1][2], 0.0);
        assert!((f[2][3] - 50.0f64.ln_1p()).abs() < 1e-12);
        // Weight on density alone: the two that agree outrank the single likelier one.
        let density = Confidence {
            weights: vec![[0.0, 1.0, 0.0, 0.0]; 3],
            bandwidth: 1.0,
        };
        let scores = density.scores(AgentType::Pedestrian, &candidates);
        assert!(scores[0] > scores[2] && scores[1] > scores[2], "{scores:?}");
    }

    #[test]
    fn unusable_weights_are_named() {
        let mut c = Confidence::first_token(2.0);
        assert_eq!(c.validate(), Ok(()));
        c.weights.pop();
        assert!(c.validate().unwrap_err().contains("(3)"));
        let mut c = Confidence::first_token(0.0);
        assert!(c.validate().unwrap_err().contains("confidence.bandwidth"));
        c.bandwidth = 1.0;
        c.weights[1][2] = f64::NAN;
        assert!(c.validate().unwrap_err().contains("not finite"));
    }
}
