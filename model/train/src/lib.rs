//! Making and judging models: training data simulated with Eclipse SUMO, the training loop,
//! and evaluation with the official metrics and scene pictures. The `amp-model` binary is the
//! command line over all of it.
//!
//! - [`sumo`]: training data simulated with Eclipse SUMO, cut into WOMD scenarios.
//! - [`training`]: samples, anchors, the eq. 11 objective and the training loop.
//! - [`evaluation`]: a model's predictions over scenarios as submissions, and scene pictures.

pub mod evaluation;
pub mod sumo;
pub mod training;
