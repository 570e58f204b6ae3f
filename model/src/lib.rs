//! The AMP model crate: what a scene is, how it arrives (the public API, WOMD files), and
//! the network that predicts it.
//!
//! The modules that need burn (`network`, `engine`, `evaluation`, `training`, `weights`) sit
//! behind the default `network` feature: clients take the crate without it for scenes, WOMD
//! files, metrics and baselines, and never compile burn.
//!
//! - [`scene`]: validated domain types for one prediction request, converted from the
//!   `amp.v1` protos with errors that name the offending field and the limit it broke.
//! - [`womd`]: Waymo Open Motion Dataset I/O: TFRecord framing, `Scenario` to [`scene::Scene`],
//!   and challenge submissions.
//! - [`baseline`]: constant-velocity and constant-turn-rate baselines, as submissions.
//! - [`config`]: every hyper-parameter of the network, with the `tiny`, `small` and `paper`
//!   presets.
//! - [`network`]: the AMP network's modules in burn, and its teacher-forced forward.
//! - [`metrics`]: the official WOMD motion metrics (minADE, minFDE, miss rate, overlap rate,
//!   mAP), reproduced to the official op's outputs.
//! - [`plot`]: line charts as SVG (loss curves, load sweeps).
//! - [`flops`]: analytic operation counts of a prediction, for the benchmark.
//! - [`evaluation`]: a model's predictions over scenarios as submissions, and scene pictures.
//! - [`engine`]: the inference engine a batching scheduler drives one future token at a time.
//! - [`seeded`]: seeded randomness for data generation and training.
//! - [`sumo`]: training data simulated with Eclipse SUMO, cut into WOMD scenarios.
//! - [`synthetic`]: WOMD-like scenes of exact sizes, for benchmarks and load tests.
//! - [`training`]: samples, anchors, the eq. 11 objective and the training loop.
//! - [`tokens`]: a scene cut into the token tables the network reads, in plain Rust.
//! - [`weights`]: weights files that carry their config, format version and checksum.
//! - [`trajectory`]: the fuse of short- and long-term predictions and the NMS that picks the
//!   returned trajectories.

pub mod baseline;
pub mod config;
#[cfg(feature = "network")]
pub mod engine;
#[cfg(feature = "network")]
pub mod evaluation;
pub mod flops;
pub mod metrics;
#[cfg(feature = "network")]
pub mod network;
pub mod plot;
pub mod scene;
pub mod seeded;
pub mod sumo;
pub mod synthetic;
pub mod tokens;
#[cfg(feature = "network")]
pub mod training;
pub mod trajectory;
#[cfg(feature = "network")]
pub mod weights;
pub mod womd;
