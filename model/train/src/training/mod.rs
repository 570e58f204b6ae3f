//! Training AMP on WOMD scenarios (paper sections 3.6 and 6).
//!
//! - [`sample`]: a scenario as tokens plus the ground truth of its targets.
//! - [`anchors`]: k-means goal anchors of a training set.
//! - [`loss`]: the objective of eq. 11.
//! - [`trainer`]: the loop, its schedule and checkpoints.
//! - [`parallel`]: a batch split across devices (data parallelism).
//! - [`curve`]: the loss curve as CSV and SVG.

pub mod anchors;
pub mod curve;
pub mod loss;
mod parallel;
pub mod sample;
pub mod trainer;

pub use anchors::fit_anchors;
pub use loss::LossParts;
pub use sample::{TrainingSample, training_sample};
pub use trainer::{TrainOptions, Trainer};

/// A training run that cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    /// Weights could not be read or written.
    #[error(transparent)]
    Weights(#[from] amp_network::weights::WeightsError),
    /// The optimizer state or the run state could not be read or written.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The worker of a data-parallel device stopped (its thread panicked or could not start).
    #[error("the data-parallel worker of device {0} stopped")]
    Replica(String),
    /// A tensor could not be read back.
    #[error("reading a tensor: {0:?}")]
    Tensor(burn::tensor::TensorReadError),
    /// The loss stopped being a number.
    #[error("the loss diverged at step {step}: {loss}")]
    Diverged {
        /// The optimizer step.
        step: usize,
        /// Its loss.
        loss: f32,
    },
}

impl From<burn::tensor::TensorReadError> for TrainingError {
    fn from(error: burn::tensor::TensorReadError) -> Self {
        Self::Tensor(error)
    }
}
