//! What the engine keeps per scene between steps, and what each step hands back.

use std::ops::Range;

use super::cache::{LayerCache, future_row};
use crate::{
    batch::{Key, Row},
    queries::SceneContext,
};
use amp_scene::{
    config::AmpConfig,
    tokens::{FocalAgent, Pose},
    trajectory::{Candidate, Confidence, nms},
};

/// One sequence: a focal agent under one goal mode.
#[derive(Clone, Debug)]
pub(super) struct Sequence {
    /// The focal agent (index into the scene's focal agents).
    pub agent: usize,
    /// The goal mode it follows.
    pub mode: usize,
    /// In a joint rollout or a closed-loop rollout, the sequences (indices in the scene) of the
    /// same joint mode or rollout, this one among them: they attend to each other at every
    /// future step. Always contiguous, so a step never separates them.
    pub group: Option<Range<usize>>,
    /// Fused predicted states so far, scene frame.
    pub states: Vec<Pose>,
    /// The long-term prediction of each decoded token, scene frame, `future_steps` each.
    pub long: Vec<Vec<Pose>>,
    /// The frames of its future tokens so far (the keys of its temporal attention).
    pub token_poses: Vec<Pose>,
    /// The probability of its mode among all the agent's modes at the first future token,
    /// where all modes are scored against the same observed history (whether or not they are
    /// decoded). Later tokens are not asked again: each sequence has by then seen its own
    /// predictions, and the classifier (trained on ground-truth inputs only) scores the mode it
    /// is following as near-certain whatever its quality, and NMS by those scores keeps bad
    /// trajectories (docs/results.md, "The fuse exponent and other inference settings", has the figures).
    pub score: f32,
}

impl Sequence {
    /// Its states of chunk `chunk`.
    pub(super) fn mode_step(&self, chunk: usize, steps_per_token: usize) -> ModeStep {
        ModeStep {
            mode: self.mode,
            score: self.score,
            states: self.states[chunk * steps_per_token..].to_vec(),
        }
    }
}

/// Everything the engine knows of one scene in flight.
#[derive(Clone, Debug)]
pub struct SceneState {
    pub(super) context: SceneContext,
    pub(super) focal: Vec<FocalAgent>,
    /// Per agent, the keys of its valid observed tokens (rows of its cache).
    pub(super) observed: Vec<Vec<Key>>,
    pub(super) cache: Vec<LayerCache>,
    /// Agent-major, each agent's decoded modes in mode order; then, with a joint rollout, its
    /// joint modes' pairs one after the other. With closed-loop rollouts instead, only those:
    /// rollout-major, every focal agent in order within each.
    pub(super) sequences: Vec<Sequence>,
    pub(super) horizon: usize,
    /// Closed-loop rollouts decoded (0: none).
    pub(super) rollouts: usize,
}

/// One mode of one agent at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeStep {
    /// The goal mode.
    pub mode: usize,
    /// Its probability among the agent's modes (fixed at the first future token).
    pub score: f32,
    /// The chunk's states, scene frame, 10 Hz.
    pub states: Vec<Pose>,
}

/// One joint mode of a joint rollout at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct JointStep {
    /// Index of the joint mode, stable across the steps of one scene.
    pub joint_mode: usize,
    /// The product of its two modes' first-token probabilities.
    pub score: f32,
    /// The pair's steps, in the pair's order.
    pub agents: [ModeStep; 2],
}

/// What one step produced for one scene.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// Index of the chunk (0 = the first 0.5 s).
    pub chunk: usize,
    /// Per focal agent (request order), every mode in mode order.
    pub agents: Vec<Vec<ModeStep>>,
    /// With a joint rollout, every joint mode in joint-mode order; else empty.
    pub joint: Vec<JointStep>,
    /// With closed-loop rollouts, per rollout every focal agent's chunk (request order); else
    /// empty.
    pub rollouts: Vec<Vec<ModeStep>>,
}

/// A returned trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The goal mode it came from.
    pub mode: usize,
    /// Probability renormalised over the returned trajectories.
    pub probability: f32,
    /// Scene frame, 10 Hz, `horizon * steps_per_token` states.
    pub states: Vec<Pose>,
}

/// The final prediction of one focal agent.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentTrajectories {
    /// Best first.
    pub trajectories: Vec<Trajectory>,
}

impl SceneState {
    /// Chunks decoded so far.
    pub fn produced(&self) -> usize {
        self.sequences.first().map_or(0, |s| s.long.len())
    }

    /// Whether every requested chunk is decoded.
    pub fn is_finished(&self) -> bool {
        self.produced() >= self.horizon
    }

    /// Chunks this scene asked for.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Active sequences (focal agents times modes, then a joint rollout's two per joint mode).
    pub fn sequences(&self) -> usize {
        self.sequences.len()
    }

    /// Rows of the observed cache of layer `layer`: one per focal agent and observed token,
    /// never one per mode (the prefix is shared).
    pub fn observed_cache_rows(&self, layer: usize) -> usize {
        self.cache.get(layer).map_or(0, |c| c.observed)
    }

    /// Rows of the future cache of layer `layer`, over all cached tokens.
    pub fn future_cache_rows(&self, layer: usize) -> usize {
        self.cache
            .get(layer)
            .map_or(0, |c| c.temporal.rows() - c.observed)
    }

    /// Rows every layer's temporal cache holds: the observed tokens, then one row per
    /// sequence for each future token decoded before the latest.
    pub(super) fn cached_rows(&self) -> usize {
        self.observed_cache_rows(0) + self.sequences.len() * (self.produced() - 1)
    }

    /// What sequence `sequence`'s next token attends to in the cache: its agent's valid
    /// observed tokens, then its own future tokens so far (`history_tokens` observed tokens
    /// come before the first). The token itself comes on top.
    pub(super) fn cached_keys(&self, sequence: usize, history_tokens: usize) -> Vec<Key> {
        let own = &self.sequences[sequence];
        let (observed, sequences) = (self.observed_cache_rows(0), self.sequences.len());
        let mut keys = self.observed[own.agent].clone();
        keys.extend(own.token_poses.iter().enumerate().map(|(u, &pose)| Key {
            row: Row::Cached(future_row(observed, sequences, u, sequence)),
            pose,
            token: history_tokens + u,
        }));
        keys
    }

    /// Replaces every sequence's latest chunk with the given one (`chunks[sequence]`,
    /// `steps_per_token` poses each): teacher forcing through the incremental path.
    pub(super) fn feed(&mut self, chunks: &[Vec<Pose>], steps_per_token: usize) {
        for (sequence, poses) in chunks.iter().enumerate() {
            self.force(sequence, poses, steps_per_token);
        }
    }

    /// Replaces sequence `sequence`'s latest chunk with `poses` (`steps_per_token` of them,
    /// scene frame): the next step decodes its next token from where it really went, not from
    /// its own prediction (a simulator session's caller-driven agents). No change for a
    /// sequence it does not have.
    pub fn force(&mut self, sequence: usize, poses: &[Pose], steps_per_token: usize) {
        let kept = self.produced().saturating_sub(1) * steps_per_token;
        if let Some(sequence) = self.sequences.get_mut(sequence) {
            sequence.states.truncate(kept);
            sequence.states.extend_from_slice(poses);
        }
    }

    /// Bytes its caches hold (the projected context and the temporal keys and values,
    /// reserved room included): what keeping it costs, beside the small per-sequence states.
    pub fn cache_bytes(&self) -> usize {
        self.cache
            .iter()
            .map(|c| c.map.bytes() + c.agents.bytes() + c.temporal.bytes())
            .sum()
    }

    /// The long-term prediction (scene frame) that agent `agent`'s mode `mode` made at chunk
    /// `chunk`: at chunk 0 the paper's one-shot ("independent") trajectory. `None` for a mode
    /// that is not decoded.
    pub fn long_prediction(&self, agent: usize, mode: usize, chunk: usize) -> Option<&[Pose]> {
        let sequence = self
            .agent_sequences(agent)
            .into_iter()
            .find(|s| s.mode == mode)?;
        sequence.long.get(chunk).map(Vec::as_slice)
    }

    /// The (marginal) sequences of focal agent `agent`, in mode order; none in a rollout scene.
    pub(super) fn agent_sequences(&self, agent: usize) -> Vec<&Sequence> {
        self.sequences
            .iter()
            .filter(|s| s.agent == agent && s.group.is_none() && self.rollouts == 0)
            .collect()
    }

    /// The scene's sequences as runs a step may cut: (sequences, unit), a cut falling only at
    /// multiples of the unit within its run. The marginal sequences cut anywhere; a joint
    /// rollout's pairs attend to each other and stay together, as do a closed-loop rollout's
    /// agents.
    pub(super) fn runs(&self) -> [(usize, usize); 3] {
        if self.rollouts > 0 {
            let grouped = self.sequences.iter().any(|s| s.group.is_some());
            let unit = if grouped { self.focal.len().max(1) } else { 1 };
            return [(0, 1), (0, 2), (self.sequences.len(), unit)];
        }
        let joint = self.sequences.iter().filter(|s| s.group.is_some()).count();
        [(self.sequences.len() - joint, 1), (joint, 2), (0, 1)]
    }

    /// The decoded rollouts of focal agent `agent`, in mode order, as the confidence sees them.
    pub fn candidates(&self, agent: usize) -> Vec<Candidate> {
        let start = self.focal.get(agent).map_or([0.0, 0.0], |f| xy(&f.current));
        self.agent_sequences(agent)
            .iter()
            .map(|s| {
                let last = s.states.len().saturating_sub(1);
                let one_shot = s.long.first().and_then(|l| l.get(last).or(l.last()));
                Candidate {
                    probability: s.score,
                    end: s.states.last().map_or(start, xy),
                    one_shot_end: one_shot.map_or(start, xy),
                    start,
                }
            })
            .collect()
    }

    /// The final trajectories: `count` per agent by NMS over the end points, ranked as
    /// `selection` says.
    pub fn finish(&self, count: usize, selection: &Selection) -> Vec<AgentTrajectories> {
        self.focal
            .iter()
            .enumerate()
            .map(|(a, focal)| {
                let sequences = self.agent_sequences(a);
                let candidates = self.candidates(a);
                let ends: Vec<[f32; 2]> = candidates
                    .iter()
                    .map(|c| [c.end[0] as f32, c.end[1] as f32])
                    .collect();
                let scores: Vec<f32> = match &selection.confidence {
                    Some(confidence) => confidence.scores(focal.kind, &candidates),
                    None => sequences.iter().map(|s| s.score).collect(),
                };
                let trajectories = nms(&ends, &scores, selection.nms_distance, count)
                    .into_iter()
                    .map(|kept| Trajectory {
                        mode: sequences[kept.mode].mode,
                        probability: kept.probability,
                        states: sequences[kept.mode].states.clone(),
                    })
                    .collect();
                AgentTrajectories { trajectories }
            })
            .collect()
    }

    /// The step output of the latest chunk.
    pub(super) fn step_output(&self, steps_per_token: usize) -> StepOutput {
        let chunk = self.produced().saturating_sub(1);
        let agents = self
            .focal
            .iter()
            .enumerate()
            .map(|(a, _)| {
                self.agent_sequences(a)
                    .iter()
                    .map(|s| s.mode_step(chunk, steps_per_token))
                    .collect()
            })
            .collect();
        let joint = self
            .joint_pairs()
            .iter()
            .enumerate()
            .map(|(joint_mode, [a, b])| JointStep {
                joint_mode,
                score: a.score * b.score,
                agents: [
                    a.mode_step(chunk, steps_per_token),
                    b.mode_step(chunk, steps_per_token),
                ],
            })
            .collect();
        StepOutput {
            chunk,
            agents,
            joint,
            rollouts: self.rollout_steps(chunk, steps_per_token),
        }
    }

    /// A joint rollout's pairs, in joint-mode order.
    pub(super) fn joint_pairs(&self) -> Vec<[&Sequence; 2]> {
        let first = self
            .sequences
            .iter()
            .position(|s| s.group.is_some())
            .filter(|_| self.rollouts == 0)
            .unwrap_or(self.sequences.len());
        self.sequences[first..]
            .chunks_exact(2)
            .map(|p| [&p[0], &p[1]])
            .collect()
    }
}

/// How the final trajectories are picked among an agent's decoded rollouts: NMS over their end
/// points, `nms_distance` metres apart, ranked by the model's learned confidence where it has
/// one and by the first token's scores where it has none.
#[derive(Clone, Debug, PartialEq)]
pub struct Selection {
    /// End points closer than this (metres) are suppressed.
    pub nms_distance: f32,
    /// The learned confidence, if the model has one.
    pub confidence: Option<Confidence>,
}

impl Selection {
    /// The selection a model's configuration asks for.
    pub fn of(config: &AmpConfig) -> Self {
        Self {
            nms_distance: config.nms_distance as f32,
            confidence: config.confidence.clone(),
        }
    }
}

fn xy(pose: &Pose) -> [f64; 2] {
    [pose.x, pose.y]
}
