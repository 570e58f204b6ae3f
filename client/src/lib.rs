//! The client of AMP Serve: a thin async library over the `amp.v1.MotionPredictor` gRPC
//! service, and the `amp` command line built on it. It depends on the protos and on the
//! burn-free half of `amp-model` (scenes, WOMD files), never on burn.
//!
//! - [`Client`]: `predict`, `predict_stream` (a [`futures::Stream`] of steps, then the
//!   prediction; both also from an [`EncodedRequest`], encoded once for many sends),
//!   `rollout` and `rollout_stream` (closed-loop rollouts of every simulated agent),
//!   `put_map`, `delete_map`, `model_info`, and `open_session` (a [`Session`] ticked by the
//!   simulator, reopened by itself when its server loses it); deadlines, retries with backoff on
//!   UNAVAILABLE and RESOURCE_EXHAUSTED (honouring `retry-after`), round-robin over several
//!   servers.
//! - [`request_from_scenario`], [`request_from_scene`], [`requests_from_file`]: requests from
//!   WOMD scenarios or the scene types.
//!
//! ```no_run
//! use amp_client::{Client, ClientConfig, StreamEvent, requests_from_file};
//! use futures::StreamExt;
//!
//! # async fn run() -> anyhow::Result<()> {
//! let client = Client::connect(ClientConfig::new(["http://localhost:50051"])).await?;
//! let request = requests_from_file("scenes.tfrecord".as_ref(), None)?.remove(0);
//! let mut stream = client.predict_stream(request).await?;
//! while let Some(event) = stream.next().await {
//!     match event? {
//!         StreamEvent::Step(step) => println!("token {} decoded", step.token_index),
//!         StreamEvent::Prediction(p) => println!("{} agents predicted", p.agents.len()),
//!     }
//! }
//! # Ok(())
//! # }
//! ```

mod balance;
mod client;
mod config;
mod encoded;
mod error;
mod request;
mod retry;
mod session;

pub use client::{Client, PredictionStream, RolloutEvent, RolloutStream, StreamEvent};
pub use config::{ClientConfig, RetryPolicy};
pub use encoded::{Encoded, EncodedRequest, EncodedRollout, SceneRequest};
pub use error::ClientError;
pub use request::{
    ask_joint, request_from_scenario, request_from_scene, requests_from_file, rollout_from_scenario,
};
pub use session::{SESSION_KEY_HEADER, Session};
