//! Size and range limits on incoming scenes: configuration, not constants, because a server
//! operator sizes them to the machine and the model (see `amp-server --help`).

use super::MAX_FOCAL_AGENTS;

/// The most agents a rollout request may simulate by default.
pub const MAX_SIMULATED_AGENTS: usize = 128;

/// The bounds every incoming scene must respect.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneLimits {
    /// Agents per scene, focal ones included.
    pub max_agents: usize,
    /// Focal agents per scene; at most [`MAX_FOCAL_AGENTS`].
    pub max_focal_agents: usize,
    /// Agents one rollout request may simulate.
    pub max_simulated_agents: usize,
    /// Polylines per map.
    pub max_polylines: usize,
    /// Points in one polyline.
    pub max_points_per_polyline: usize,
    /// Points over all polylines of a map.
    pub max_total_points: usize,
    /// Largest |x| or |y|, metres. Generous enough for UTM frames.
    pub max_abs_coordinate: f64,
    /// Largest speed component, m/s.
    pub max_speed: f32,
    /// Largest agent length or width, metres.
    pub max_agent_size: f32,
    /// Longest scene id, bytes.
    pub max_scene_id_bytes: usize,
}

impl Default for SceneLimits {
    fn default() -> Self {
        Self {
            max_agents: 1024,
            max_focal_agents: MAX_FOCAL_AGENTS,
            max_simulated_agents: MAX_SIMULATED_AGENTS,
            max_polylines: 16_384,
            max_points_per_polyline: 10_000,
            max_total_points: 500_000,
            max_abs_coordinate: 1.0e7,
            max_speed: 100.0,
            max_agent_size: 100.0,
            max_scene_id_bytes: 256,
        }
    }
}
