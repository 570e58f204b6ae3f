//! The inference engine (paper section 3.7), shaped for a batching scheduler: explicit scene
//! state in, per-scene step outputs out, no hidden globals.
//!
//! - [`Engine::prefill`] encodes each admitted scene's context once (and projects it once for
//!   every decoder layer's cross-attentions), runs its observed tokens through the decoder,
//!   scores every goal mode on the first future token and decodes the best
//!   [`DecodePlan::modes`] of them: from here on each focal agent carries one sequence per
//!   kept mode.
//! - [`Engine::step`] advances every active sequence of any number of scenes by one future
//!   token in one batched forward. Each decoder layer's temporal keys and values of earlier
//!   tokens are cached, projected once when the token was produced (the paper's KV-cache); an
//!   agent's observed tokens are cached once and shared by all its sequences, and the temporal
//!   lists are only as long as the longest sequence so far.
//! - [`SceneState::finish`] picks a finished scene's returned trajectories by NMS, with the
//!   probabilities of the first future token's mode scores renormalised over the kept modes.
//! - [`DecodePlan::with_joint_rollout`] also decodes joint modes of a pair whose tokens
//!   attend to each other at every step; [`SceneState::finish_joint`] picks its joint futures.
//! - [`DecodePlan::with_rollouts`] decodes closed-loop rollouts of every focal agent instead:
//!   each rollout draws every agent's goal mode (seeded, with a temperature) and its agents'
//!   tokens attend to each other at every step; [`SceneState::finish_rollouts`] returns them.
//!
//! Scenes of different sizes and at different steps share one forward through index tables;
//! nothing is padded to a common size, and a scene's outputs do not depend on its batch mates.

mod cache;
mod chunks;
mod fuse;
mod joint;
mod prefill;
mod request;
mod rollouts;
mod state;
mod step;

pub use joint::{JOINT_MODES_PER_RETURNED, JointTrajectory};
pub use request::{DecodePlan, DecodeRequest, Rollouts};
pub use state::{
    AgentTrajectories, JointStep, ModeStep, SceneState, Selection, StepOutput, Trajectory,
};

/// The one error of the engine: a tensor that could not be read back from the device (a
/// backend fault, never an input problem: inputs are validated before they reach the engine).
#[derive(Debug, thiserror::Error)]
#[error("reading a tensor back from the device: {0}")]
pub struct EngineError(String);

use burn::prelude::*;

use crate::{
    map_cache::{MapCacheStats, MapTokenCache},
    model::AmpNetwork,
};

/// Drives an [`AmpNetwork`] one future token at a time.
#[derive(Debug)]
pub struct Engine<'a> {
    network: &'a AmpNetwork,
    device: Device,
    map_cache: Option<MapTokenCache>,
}

impl<'a> Engine<'a> {
    /// An engine running `network` on `device`, encoding every map token it is given.
    pub fn new(network: &'a AmpNetwork, device: Device) -> Self {
        Self {
            network,
            device,
            map_cache: None,
        }
    }

    /// The same engine keeping the encodings of up to `tokens` map tokens across prefills
    /// (none: no cache). The cache lives as long as the engine, so it never outlives the
    /// weights its encodings were made with. On an autodiff device there is none: BatchNorm
    /// normalises by the batch there, so a token's encoding depends on its batch mates.
    pub fn with_map_cache(self, tokens: usize) -> Self {
        let cache = tokens > 0 && !self.device.is_autodiff();
        Self {
            map_cache: cache.then(|| MapTokenCache::new(tokens)),
            ..self
        }
    }

    /// The network it runs.
    pub fn network(&self) -> &'a AmpNetwork {
        self.network
    }

    /// What the map token cache has done, if there is one.
    pub fn map_cache_stats(&self) -> Option<MapCacheStats> {
        self.map_cache.as_ref().map(MapTokenCache::stats)
    }
}
