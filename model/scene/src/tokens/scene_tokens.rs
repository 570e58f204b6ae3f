//! The token tables of one scene.
//!
//! Map tokens and context agents are chosen nearest the focal agents and listed nearest first.
//! Ties (two chunks sharing their nearest point are common) are broken by the tokens' features,
//! which are frame-free: the tables depend only on the scene's content, never on the order in
//! which the caller listed agents or polylines, nor on the frame it used.

use std::cmp::Ordering;

use super::{
    features::{AGENT_FEATURES, MAP_FEATURES, agent_token, future_states, map_token},
    gaps::bridge_gaps,
    geometry::Pose,
};
use crate::{
    Agent, AgentType, CURRENT_STEP, HISTORY_STEPS, Map, PolylineChunking, Scene, chunk_polyline,
    config::AmpConfig,
};

/// One polyline chunk.
#[derive(Clone, Debug, PartialEq)]
pub struct MapToken {
    /// Its frame: first point, x along the first segment.
    pub pose: Pose,
    /// `map_points x MAP_FEATURES`, zero-padded.
    pub features: Vec<f32>,
    /// Real points (the rest is padding).
    pub points: usize,
    /// Distance to the nearest focal agent, metres.
    pub distance: f64,
}

/// One observed interval of an agent.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentToken {
    /// Its frame: the interval's last valid state.
    pub pose: Pose,
    /// `steps_per_token x AGENT_FEATURES`.
    pub features: Vec<f32>,
    /// Which states are valid.
    pub mask: Vec<bool>,
    /// Index of the agent in the scene.
    pub agent: usize,
    /// Index of the interval among the observed tokens (0 = oldest).
    pub step: usize,
}

/// What the decoder needs to know of a focal agent to build its future tokens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocalAgent {
    /// Its pose at the current step.
    pub current: Pose,
    /// Its type.
    pub kind: AgentType,
    /// Box length, metres.
    pub length: f32,
    /// Box width, metres.
    pub width: f32,
}

impl FocalAgent {
    /// The token of `poses` (one interval at 10 Hz) following `previous`: the input of the next
    /// decoder step, whether the poses are predicted or, in training, the ground truth. Every
    /// future state is valid; an empty interval gives a fully masked token at `previous`.
    pub fn future_token(&self, previous: Pose, poses: &[Pose]) -> (Pose, Vec<f32>, Vec<bool>) {
        let states = future_states(previous, poses, STEP_SECONDS);
        agent_token(&states, self.kind, self.length, self.width).unwrap_or((
            previous,
            vec![0.0; states.len() * AGENT_FEATURES],
            vec![false; states.len()],
        ))
    }
}

/// Seconds between two states.
pub const STEP_SECONDS: f64 = 0.1;

/// Everything the network needs of one scene, before any learned weight touches it.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneTokens {
    /// Map tokens, nearest the focal agents first, at most `max_map_tokens`.
    pub map: Vec<MapToken>,
    /// Observed tokens of the kept non-focal agents (nearest first, oldest token first).
    pub context_agents: Vec<AgentToken>,
    /// Per focal agent (request order), its observed tokens; `None` where an interval has no
    /// valid state. The last one is always present (focal agents are valid now).
    pub focal_history: Vec<Vec<Option<AgentToken>>>,
    /// Per focal agent (request order), what its future tokens are built from.
    pub focal: Vec<FocalAgent>,
}

impl SceneTokens {
    /// Tokenizes a scene whose map has been resolved to `map`.
    pub fn new(scene: &Scene, map: &Map, config: &AmpConfig) -> Self {
        Self::with_encoded_map(scene, &EncodedMap::new(map, config), config)
    }

    /// Tokenizes a scene whose map was encoded before.
    pub fn with_encoded_map(scene: &Scene, map: &EncodedMap, config: &AmpConfig) -> Self {
        let focal: Vec<Pose> = scene.focal_agents().map(Agent::current_pose).collect();
        Self {
            map: map.nearest(&focal, config),
            context_agents: context_agents(scene, &focal, config),
            focal_history: scene
                .focal
                .iter()
                .map(|&i| observed_tokens(&scene.agents[i], i, config))
                .collect(),
            focal: scene
                .focal_agents()
                .map(|a| FocalAgent {
                    current: a.current_pose(),
                    kind: a.kind,
                    length: a.length,
                    width: a.width,
                })
                .collect(),
        }
    }
}

/// Distance from a point to the nearest focal agent.
fn focal_distance(focal: &[Pose], x: f64, y: f64) -> f64 {
    focal
        .iter()
        .map(|f| (f.x - x).hypot(f.y - y))
        .fold(f64::INFINITY, f64::min)
}

/// Nearest first; equal distances ordered by the (frame-free) features, compared at a
/// resolution of 1/1024 so that rounding noise from the frame change cannot decide.
fn by_distance_then_features(a: (f64, &[f32]), b: (f64, &[f32])) -> Ordering {
    let quantized = |v: &f32| (f64::from(*v) * 1024.0).round() as i64;
    a.0.total_cmp(&b.0)
        .then_with(|| a.1.iter().map(quantized).cmp(b.1.iter().map(quantized)))
}

/// A map cut into its tokens once, for a map that many requests share (an uploaded map, an
/// open session): each request then only picks the tokens nearest its focal agents.
///
/// Its tokens lie in a few flat buffers, not a pair of vectors per token: a real scene's map
/// is a thousand tokens or more, and a thousand sessions of one scene would otherwise hold
/// over a million 2 KiB blocks in some 680,000 one-page slabs, whose records the allocator
/// keeps after the sessions close (docs/results.md, Sessions, Memory).
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedMap {
    /// Per token: its frame and real point count.
    tokens: Vec<(Pose, usize)>,
    /// Every token's features, `map_points x MAP_FEATURES` each, in token order.
    features: Vec<f32>,
    /// Floats per token in `features`.
    width: usize,
    /// Every token's points, world frame, in token order.
    outlines: Vec<[f64; 2]>,
    /// Token `i`'s points are `outlines[ends[i - 1]..ends[i]]` (from 0 for the first).
    ends: Vec<usize>,
}

impl EncodedMap {
    /// Cuts and encodes every polyline of `map`. Caller polylines may be of any length and
    /// spacing: they are only cut, never split at gaps.
    pub fn new(map: &Map, config: &AmpConfig) -> Self {
        let chunking = PolylineChunking {
            max_points: config.map_points,
            max_gap: f64::INFINITY,
        };
        let mut encoded = Self {
            tokens: Vec::new(),
            features: Vec::new(),
            width: config.map_points * MAP_FEATURES,
            outlines: Vec::new(),
            ends: Vec::new(),
        };
        for polyline in &map.polylines {
            for chunk in chunk_polyline(&polyline.points, &chunking) {
                if let Some((pose, features, points)) =
                    map_token(&chunk, polyline.kind, config.map_points)
                {
                    encoded.tokens.push((pose, points));
                    encoded.features.extend_from_slice(&features);
                    encoded.outlines.extend_from_slice(&chunk);
                    encoded.ends.push(encoded.outlines.len());
                }
            }
        }
        encoded.tokens.shrink_to_fit();
        encoded.features.shrink_to_fit();
        encoded.outlines.shrink_to_fit();
        encoded.ends.shrink_to_fit();
        encoded
    }

    /// Number of map tokens.
    pub fn tokens(&self) -> usize {
        self.tokens.len()
    }

    /// Each map token's points, world frame: what is left of the map once encoded, enough to
    /// draw it.
    pub fn outlines(&self) -> impl Iterator<Item = &[[f64; 2]]> {
        (0..self.tokens.len()).map(|i| self.outline(i))
    }

    /// Approximate heap bytes held, for memory-bounded caches.
    pub fn heap_bytes(&self) -> usize {
        self.tokens.len() * std::mem::size_of::<(Pose, usize)>()
            + self.features.len() * std::mem::size_of::<f32>()
            + self.outlines.len() * std::mem::size_of::<[f64; 2]>()
            + self.ends.len() * std::mem::size_of::<usize>()
    }

    /// A hash of its content, to find an equal map without comparing every float.
    pub fn fingerprint(&self) -> u64 {
        use std::hash::{DefaultHasher, Hash, Hasher};
        let mut hasher = DefaultHasher::new();
        self.width.hash(&mut hasher);
        self.ends.hash(&mut hasher);
        for value in &self.features {
            value.to_bits().hash(&mut hasher);
        }
        for point in &self.outlines {
            point.map(f64::to_bits).hash(&mut hasher);
        }
        hasher.finish()
    }

    fn outline(&self, token: usize) -> &[[f64; 2]] {
        let start = token.checked_sub(1).map_or(0, |i| self.ends[i]);
        &self.outlines[start..self.ends[token]]
    }

    fn features(&self, token: usize) -> &[f32] {
        &self.features[token * self.width..(token + 1) * self.width]
    }

    /// The `max_map_tokens` tokens nearest the focal agents, nearest first. Ranks indices and
    /// copies out only the kept tokens: an uploaded city map holds thousands.
    fn nearest(&self, focal: &[Pose], config: &AmpConfig) -> Vec<MapToken> {
        let mut ranked: Vec<(f64, usize)> = (0..self.tokens.len())
            .map(|i| {
                let distance = self
                    .outline(i)
                    .iter()
                    .map(|p| focal_distance(focal, p[0], p[1]))
                    .fold(f64::INFINITY, f64::min);
                (distance, i)
            })
            .collect();
        let order = |a: &(f64, usize), b: &(f64, usize)| {
            by_distance_then_features((a.0, self.features(a.1)), (b.0, self.features(b.1)))
        };
        if ranked.len() > config.max_map_tokens {
            ranked.select_nth_unstable_by(config.max_map_tokens - 1, order);
            ranked.truncate(config.max_map_tokens);
        }
        ranked.sort_by(order);
        ranked
            .into_iter()
            .map(|(distance, i)| {
                let (pose, points) = self.tokens[i];
                MapToken {
                    pose,
                    features: self.features(i).to_vec(),
                    points,
                    distance,
                }
            })
            .collect()
    }
}

fn context_agents(scene: &Scene, focal: &[Pose], config: &AmpConfig) -> Vec<AgentToken> {
    let mut ranked: Vec<(f64, Vec<AgentToken>)> = scene
        .agents
        .iter()
        .enumerate()
        .filter(|(i, _)| !scene.focal.contains(i))
        .filter_map(|(i, agent)| {
            let tokens: Vec<AgentToken> = observed_tokens(agent, i, config)
                .into_iter()
                .flatten()
                .collect();
            let latest = tokens.last()?.pose;
            Some((focal_distance(focal, latest.x, latest.y), tokens))
        })
        .collect();
    // Rank by the current (latest) token; its features break distance ties.
    let key = |entry: &(f64, Vec<AgentToken>)| -> (f64, Vec<f32>) {
        let features = entry
            .1
            .last()
            .map(|t| t.features.clone())
            .unwrap_or_default();
        (entry.0, features)
    };
    ranked.sort_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        by_distance_then_features((ka.0, &ka.1), (kb.0, &kb.1))
    });
    ranked.truncate(config.max_context_agents);
    ranked.into_iter().flat_map(|(_, tokens)| tokens).collect()
}

/// The observed tokens of an agent: the last `history_tokens x steps_per_token` states, cut
/// into intervals, oldest first. Gaps are bridged over the whole history first, so an observed
/// state older than the tokens can bound a bridged one inside them.
fn observed_tokens(agent: &Agent, index: usize, config: &AmpConfig) -> Vec<Option<AgentToken>> {
    let first = HISTORY_STEPS - config.history_tokens * config.steps_per_token;
    let history = bridge_gaps(&agent.history);
    (0..config.history_tokens)
        .map(|step| {
            let start = first + step * config.steps_per_token;
            let states = &history[start..start + config.steps_per_token];
            debug_assert!(start + config.steps_per_token - 1 <= CURRENT_STEP);
            let (pose, features, mask) =
                agent_token(states, agent.kind, agent.length, agent.width)?;
            Some(AgentToken {
                pose,
                features,
                mask,
                agent: index,
                step,
            })
        })
        .collect()
}
