//! Evaluating a model on WOMD scenarios: its predictions as challenge submissions (the fused
//! autoregressive trajectories and, for the paper's comparison, the first token's one-shot
//! long-term trajectories), and pictures of chosen scenes.
//!
//! - [`bootstrap`]: 95% intervals by resampling the scenes.
//! - [`calibration`]: fitting the learned confidence on the model's own rollouts.
//! - [`predict`]: running the engine over scenarios in batches.
//! - [`reencode`]: the re-encoding ablation of closed-loop rollouts.
//! - [`render`]: a scene with its map, history, ground truth and predictions as SVG.
//! - [`rollouts`]: closed-loop rollouts of whole scenarios as a sim-agents submission.

pub mod bootstrap;
pub mod calibration;
pub mod predict;
pub mod reencode;
pub mod render;
pub mod rollouts;

pub use predict::{
    Decoding, JointFuture, ObjectPrediction, Predicted, ScenarioPrediction, Scored,
    predict_scenarios, to_joint_submission, to_submission,
};

/// The map chunking a network's scenes are cut with.
fn chunking(config: &amp_scene::config::AmpConfig) -> amp_scene::PolylineChunking {
    amp_scene::PolylineChunking {
        max_points: config.map_points,
        ..amp_scene::PolylineChunking::default()
    }
}

/// An evaluation that could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A scenario could not be turned into a scene.
    #[error(transparent)]
    Womd(#[from] amp_womd::WomdError),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] amp_network::engine::EngineError),
}
