//! From a validated scene to the token tables the network consumes, in plain Rust.
//!
//! Everything here is per-scene preparation with no learned weights: choosing the map tokens
//! and context agents nearest the focal agents, bridging the states a track misses between two
//! observed ones, expressing every token's points in its own frame, and the nearest-neighbour
//! tables the attentions gather through. The network only ever sees these features and the
//! relative poses between tokens, never a scene-frame coordinate.

mod features;
mod gaps;
mod geometry;
mod nearest;
mod scene_tokens;

pub use features::{AGENT_FEATURES, MAP_FEATURES, agent_token, future_states, map_token};
pub use geometry::{Frame, Pose};
pub use nearest::nearest;
pub use scene_tokens::{AgentToken, EncodedMap, FocalAgent, MapToken, STEP_SECONDS, SceneTokens};
