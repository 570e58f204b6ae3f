//! Small helpers with users on both sides of the wire (data generation and training, the load
//! generator), kept apart so that the client needs nothing else of the model.
//!
//! - [`seeded`]: seeded randomness for data generation, training and retry jitter.
//! - [`plot`]: line charts as SVG (loss curves, load sweeps).
//! - [`report`]: an error and its causes on one line, for the command-line tools.
//! - [`unique`]: ids and keys no two calls share (session ids, session affinity keys).

pub mod plot;
pub mod report;
pub mod seeded;
pub mod unique;
