//! One scene to predict, as the model consumes it, and everything about scenes that needs no
//! network: the model's hyper-parameters, tokenization, the fuse and NMS of trajectories, and
//! generated scenes.
//!
//! - [`config`]: every hyper-parameter of the network, with the `tiny`, `small` and `paper`
//!   presets.
//! - [`tokens`]: a scene cut into the token tables the network reads, in plain Rust.
//! - [`trajectory`]: the fuse of short- and long-term predictions and the NMS that picks the
//!   returned trajectories.
//! - [`synthetic`]: WOMD-like scenes of exact sizes, for benchmarks, warm-up and load tests.
//!
//! The scene types at the root are built only through validation ([`Scene::from_proto`],
//! `amp_womd::scenario_to_scene`), so code downstream can rely on their invariants: exactly
//! [`HISTORY_STEPS`] states per agent, finite numbers, focal agents that are valid at the current
//! step and of a predictable type, and polylines of at least two points; a request's scene also
//! keeps within the configured bounds, with unique agent ids and 1 to [`MAX_FOCAL_AGENTS`] focal
//! agents (a WOMD file is taken as the official tools wrote it).

pub mod config;
mod error;
mod from_proto;
mod kinds;
mod limits;
mod options;
mod polyline;
mod rollout;
mod roster;
mod session;
pub mod synthetic;
mod to_proto;
pub mod tokens;
pub mod trajectory;

pub use error::SceneError;
pub use from_proto::{ParsedRequest, parse_map, parse_map_id, parse_request};
pub use kinds::{AgentType, PolylineType};
pub use limits::{MAX_SIMULATED_AGENTS, SceneLimits};
pub use options::{
    MAX_DECODE_MODES, MAX_HORIZON_TOKENS, MAX_TRAJECTORIES, PredictOptions, StepModes,
};
pub use polyline::{PolylineChunking, chunk_polyline, close_polygon};
pub use rollout::{
    DEFAULT_ROLLOUTS, MAX_ROLLOUTS, MAX_TEMPERATURE, ParsedRollout, RolloutOptions,
    parse_rollout_request,
};
pub use roster::RosterChange;
pub use session::{
    MAX_ANCHOR_TOKENS, ParsedSession, ParsedTick, SessionOptions, TICK_SECONDS, moved_to,
    observed_only, parse_session_request, parse_tick, slide_window,
};

/// Observed states per agent: 1.1 s at 10 Hz, the last one being "now".
pub const HISTORY_STEPS: usize = 11;
/// Index of the current step in an agent's history.
pub const CURRENT_STEP: usize = HISTORY_STEPS - 1;
/// The most focal agents one scene may ask for (the WOMD challenge's maximum).
pub const MAX_FOCAL_AGENTS: usize = 8;

/// One observed state of an agent, in the scene frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgentState {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians, counter-clockwise from +x, wrapped to (-pi, pi].
    pub heading: f32,
    /// Metres per second.
    pub vx: f32,
    /// Metres per second.
    pub vy: f32,
    /// False where the agent was not observed; the other fields are then all zero.
    pub valid: bool,
}

/// A road user with its observed history.
#[derive(Clone, Debug, PartialEq)]
pub struct Agent {
    /// Unique within the scene.
    pub id: i32,
    /// What kind of road user it is.
    pub kind: AgentType,
    /// Bounding box length, metres.
    pub length: f32,
    /// Bounding box width, metres.
    pub width: f32,
    /// Oldest first; `history[CURRENT_STEP]` is now.
    pub history: [AgentState; HISTORY_STEPS],
}

impl Agent {
    /// The state at the current step.
    pub fn current(&self) -> &AgentState {
        &self.history[CURRENT_STEP]
    }

    /// Its pose at the current step (position and heading).
    pub fn current_pose(&self) -> tokens::Pose {
        let s = self.current();
        tokens::Pose::new(s.x, s.y, f64::from(s.heading))
    }

    /// Whether the model can predict or drive it: observed now, and a vehicle, pedestrian or
    /// cyclist.
    pub fn is_drivable(&self) -> bool {
        self.current().valid && self.kind.is_predictable()
    }
}

/// A map element: an ordered list of at least two points.
#[derive(Clone, Debug, PartialEq)]
pub struct Polyline {
    /// The caller's id for the element; several polylines may share one (chunks of a feature).
    pub id: i64,
    /// What kind of map element it is.
    pub kind: PolylineType,
    /// Points in the scene frame, metres.
    pub points: Vec<[f64; 2]>,
}

/// The static map of a scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Map {
    /// In no particular order.
    pub polylines: Vec<Polyline>,
}

/// A validated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The caller's id, echoed back.
    pub id: String,
    /// Every agent, focal or not, in the caller's order.
    pub agents: Vec<Agent>,
    /// The map (empty when a request names a stored map instead: [`ParsedRequest::map_id`]).
    pub map: Map,
    /// Indices into `agents` of the agents to predict, in the caller's order.
    pub focal: Vec<usize>,
}

impl Scene {
    /// The focal agents, in request order.
    pub fn focal_agents(&self) -> impl Iterator<Item = &Agent> {
        self.focal.iter().map(|&i| &self.agents[i])
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(angle: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let wrapped = (angle + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}
