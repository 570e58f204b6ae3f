//! Waymo Open Motion Dataset I/O: the format the whole field trains and scores on.
//!
//! - [`tfrecord`]: the record framing of WOMD files, CRC-checked both ways.
//! - [`scenario`]: decoding `Scenario` protos and turning one into a [`amp_scene::Scene`].
//! - [`summary`]: the per-scenario counts that `amp-model inspect` prints.
//! - [`submission`]: `MotionChallengeSubmission` files, the format predictions are scored in.
//! - [`metrics`]: the official WOMD motion metrics (minADE, minFDE, miss rate, overlap rate,
//!   mAP), reproduced to the official op's outputs.
//! - [`baseline`]: constant-velocity and constant-turn-rate baselines, as submissions.
//! - [`joint`]: joint predictions of an interacting pair from the pair's own predictions.
//! - [`traffic`]: the traffic a file holds as distributions, to compare two sources by.
//! - [`sim_agents`]: the official Sim Agents Challenge metrics of closed-loop rollouts, and
//!   their submission files.

pub mod baseline;
mod error;
pub mod joint;
pub mod metrics;
pub mod scenario;
pub mod sim_agents;
pub mod submission;
pub mod summary;
pub mod tfrecord;
pub mod traffic;

pub use amp_proto::waymo::open_dataset as pb;
pub use error::WomdError;
pub use scenario::{
    decode_scenario, map_from_features, read_scenarios, scenario_to_scene, scenarios_in,
    tracks_to_predict,
};
