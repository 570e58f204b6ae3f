//! Joint rollouts of an interacting pair: each joint mode decodes one mode of each agent, and
//! at every future step the two agents' new tokens attend to each other through the decoder's
//! spatial self-attention, the attention focal agents share on observed steps. A joint mode
//! thereby pairs the two futures that condition on each other, which products of independent
//! marginal modes cannot.
//!
//! The train-inference gap (paper section 3.4: spatial attention on observed steps only, since
//! at future steps "which mode meets which is undefined"): a joint mode defines which mode meets
//! which, so the attention is well-posed, but the weights were trained only on observed tokens
//! of ground-truth states. The rollout uses them as trained (zero-shot); `amp-model eval
//! --joint` measures what that gives against the product of marginal modes.

use super::state::{SceneState, Sequence, Trajectory};
use amp_scene::{
    tokens::Pose,
    trajectory::{best_products, nms},
};

/// One joint future of the pair.
#[derive(Clone, Debug, PartialEq)]
pub struct JointTrajectory {
    /// The joint mode it came from (as the steps' [`super::JointStep::joint_mode`]).
    pub joint_mode: usize,
    /// The product of the two modes' first-token probabilities, renormalised over the
    /// returned joint futures.
    pub probability: f32,
    /// The pair's trajectories, in the pair's order (their `probability` is the joint one).
    pub agents: [Trajectory; 2],
}

/// Joint modes a joint rollout decodes per joint future it returns: the final joint NMS picks
/// from three times as many (on the 420 interactive validation pairs, 18 decoded for 6 kept).
pub const JOINT_MODES_PER_RETURNED: usize = 3;

/// Joint modes considered at the first token per one decoded: the most likely products are
/// thinned by joint NMS from this many.
const CANDIDATES_PER_DECODED: usize = 8;

impl SceneState {
    /// Adds to this freshly admitted scene `decode` joint modes of focal agents `pair`
    /// (positions among the focal agents, two different ones): the most likely products of the
    /// two agents' decoded modes at the first token, thinned by joint NMS over their one-shot
    /// end points (`distance` metres, the agents' end points taken together). They decode after
    /// the marginal sequences, as pairs, each agent's first chunk as decoded already.
    pub(super) fn add_joint_rollout(&mut self, pair: [usize; 2], decode: usize, distance: f32) {
        let agents = pair.map(|a| self.agent_sequences(a));
        let scores: Vec<Vec<f32>> = agents
            .iter()
            .map(|sequences| sequences.iter().map(|s| s.score).collect())
            .collect();
        let scores: Vec<&[f32]> = scores.iter().map(Vec::as_slice).collect();
        let candidates = best_products(&scores, decode * CANDIDATES_PER_DECODED);
        // Fresh from prefill, a sequence's states are its first chunk: steps per token.
        let end = |s: &Sequence| -> [f32; 2] {
            let long = &s.long[0];
            let at = (self.horizon * s.states.len()).saturating_sub(1);
            let p = long.get(at).or(long.last());
            p.map_or([0.0, 0.0], |p| [p.x as f32, p.y as f32])
        };
        let ends: Vec<[f32; 4]> = candidates
            .iter()
            .map(|c| {
                let [a, b] = [end(agents[0][c.picks[0]]), end(agents[1][c.picks[1]])];
                [a[0], a[1], b[0], b[1]]
            })
            .collect();
        let products: Vec<f32> = candidates.iter().map(|c| c.score).collect();
        let mut joint = Vec::with_capacity(2 * decode);
        let base = self.sequences.len();
        for kept in nms(&ends, &products, distance, decode) {
            let picks = &candidates[kept.mode].picks;
            let first = base + joint.len();
            for (&pick, own) in picks.iter().zip(&agents) {
                joint.push(Sequence {
                    group: Some(first..first + 2),
                    ..own[pick].clone()
                });
            }
        }
        self.sequences.extend(joint);
    }

    /// The `count` best joint futures of a finished scene's joint rollout (none without one),
    /// by joint NMS over the pair's fused end points (`distance` metres, taken together) with
    /// the joint modes' first-token scores.
    pub fn finish_joint(&self, count: usize, distance: f32) -> Vec<JointTrajectory> {
        let pairs = self.joint_pairs();
        let last = |s: &Sequence| s.states.last().copied().unwrap_or(Pose::new(0.0, 0.0, 0.0));
        let ends: Vec<[f32; 4]> = pairs
            .iter()
            .map(|[a, b]| {
                let (a, b) = (last(a), last(b));
                [a.x as f32, a.y as f32, b.x as f32, b.y as f32]
            })
            .collect();
        let scores: Vec<f32> = pairs.iter().map(|[a, b]| a.score * b.score).collect();
        nms(&ends, &scores, distance, count)
            .into_iter()
            .map(|kept| {
                let trajectory = |s: &Sequence| Trajectory {
                    mode: s.mode,
                    probability: kept.probability,
                    states: s.states.clone(),
                };
                let [a, b] = pairs[kept.mode];
                JointTrajectory {
                    joint_mode: kept.mode,
                    probability: kept.probability,
                    agents: [trajectory(a), trajectory(b)],
                }
            })
            .collect()
    }
}
