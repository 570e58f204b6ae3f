//! The host-side half of context encoding: the map and context-agent tokens of several scenes
//! laid out as one ragged table, with each token's nearest neighbours inside its own scene.
//!
//! Rows are all map tokens (scene after scene), then all agent tokens (scene after scene).
//! Neighbour indices point into that table, so scenes of any sizes share one batched forward
//! and never see each other.

use super::{neighbors::HostNeighbors, pointnet::PointIndex};
use amp_scene::{
    config::AmpConfig,
    tokens::{AGENT_FEATURES, MAP_FEATURES, Pose, SceneTokens},
};

/// The context tokens of a batch of scenes.
#[derive(Clone, Debug)]
pub(crate) struct ContextBatch {
    /// Map token points, `map_tokens x map_points x MAP_FEATURES`.
    pub map_points: Vec<f32>,
    /// Which map points are real.
    pub map_index: PointIndex,
    /// How many points of each map token are real (its first ones).
    pub map_used: Vec<usize>,
    /// Agent token states, `agent_tokens x steps_per_token x AGENT_FEATURES`.
    pub agent_points: Vec<f32>,
    /// Which agent states are real.
    pub agent_index: PointIndex,
    /// Pose of every table row.
    pub poses: Vec<Pose>,
    /// Per scene, its map rows and its agent rows in the table.
    pub scenes: Vec<SceneRows>,
    /// The context encoder's neighbours of every row.
    pub neighbors: HostNeighbors,
}

/// Where one scene's tokens sit in the table.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct SceneRows {
    /// Its map token rows.
    pub map: std::ops::Range<usize>,
    /// Its agent token rows.
    pub agents: std::ops::Range<usize>,
}

impl ContextBatch {
    /// Lays out the context tokens of `scenes`.
    pub(crate) fn new(scenes: &[&SceneTokens], config: &AmpConfig) -> Self {
        let map_rows: usize = scenes.iter().map(|s| s.map.len()).sum();
        let mut map_points = Vec::new();
        let mut map_used = Vec::with_capacity(map_rows);
        let mut agent_points = Vec::new();
        let mut agent_mask = Vec::new();
        let mut poses = Vec::new();
        let mut rows = Vec::with_capacity(scenes.len());
        let mut map_start = 0;
        let mut agent_start = map_rows;
        let mut agent_poses = Vec::new();
        for scene in scenes {
            for token in &scene.map {
                map_points.extend_from_slice(&token.features);
                map_used.push(token.points);
                poses.push(token.pose);
            }
            for token in &scene.context_agents {
                agent_points.extend_from_slice(&token.features);
                agent_mask.extend_from_slice(&token.mask);
                agent_poses.push(token.pose);
            }
            let map_end = map_start + scene.map.len();
            let agent_end = agent_start + scene.context_agents.len();
            rows.push(SceneRows {
                map: map_start..map_end,
                agents: agent_start..agent_end,
            });
            (map_start, agent_start) = (map_end, agent_end);
        }
        poses.extend(agent_poses);

        let mut neighbors = HostNeighbors::new(config.encoder_neighbors);
        for scene in &rows {
            let candidates: Vec<(usize, Pose)> = scene
                .map
                .clone()
                .chain(scene.agents.clone())
                .map(|r| (r, poses[r]))
                .collect();
            for (_, pose) in &candidates {
                neighbors.push_nearest(pose, &candidates);
            }
        }
        // Rows were visited scene by scene (map then agents); reorder them to table order.
        let neighbors = reorder(neighbors, &rows);
        debug_assert_eq!(
            map_points.len(),
            map_rows * config.map_points * MAP_FEATURES
        );
        debug_assert_eq!(
            agent_points.len() % (config.steps_per_token * AGENT_FEATURES),
            0
        );
        Self {
            map_index: PointIndex::from_counts(&map_used, config.map_points),
            map_used,
            agent_index: PointIndex::from_mask(&agent_mask, config.steps_per_token),
            map_points,
            agent_points,
            poses,
            scenes: rows,
            neighbors,
        }
    }
}

/// Puts neighbour rows computed scene by scene (each scene's map rows, then its agent rows)
/// into table order (all map rows, then all agent rows).
fn reorder(visited: HostNeighbors, scenes: &[SceneRows]) -> HostNeighbors {
    let k = visited.k;
    let order: Vec<usize> = scenes
        .iter()
        .flat_map(|s| s.map.clone().chain(s.agents.clone()))
        .collect();
    let mut position = vec![0; order.len()];
    for (visit, &row) in order.iter().enumerate() {
        position[row] = visit;
    }
    let mut out = HostNeighbors::new(k);
    for &visit in &position {
        let slots = visit * k..(visit + 1) * k;
        out.index.extend_from_slice(&visited.index[slots.clone()]);
        out.mask.extend_from_slice(&visited.mask[slots.clone()]);
        let triples = slots.start * 3..slots.end * 3;
        out.relative_query
            .extend_from_slice(&visited.relative_query[triples.clone()]);
        out.relative_key
            .extend_from_slice(&visited.relative_key[triples]);
    }
    out
}
