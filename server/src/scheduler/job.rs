//! A request in the scheduler: what it asks for and where its events go.

use std::time::Instant;

use amp_model::{scene::PredictOptions, tokens::SceneTokens};
use amp_proto::amp::v1 as pb;
use tokio::sync::mpsc;

use crate::error::ServeError;

/// What the inference thread tells a request.
#[derive(Debug, Clone)]
pub enum JobEvent {
    /// One decoded step, as soon as it exists.
    Step(pb::StepEvent),
    /// The final prediction; nothing follows.
    Done(pb::Prediction),
    /// The request failed; nothing follows.
    Failed(ServeError),
}

/// One scene to predict.
#[derive(Debug)]
pub struct Job {
    /// The caller's scene id, echoed back.
    pub scene_id: String,
    /// The scene's tokens.
    pub tokens: SceneTokens,
    /// Focal agent ids, in the tokens' focal order.
    pub agent_ids: Vec<i32>,
    /// Validated options.
    pub options: PredictOptions,
    /// When the request arrived.
    pub received: Instant,
    /// When it must be done by, if ever.
    pub deadline: Option<Instant>,
    /// Where its events go. Unbounded: the inference thread never waits on a slow client, and
    /// a request produces at most `horizon + 1` events.
    pub events: mpsc::UnboundedSender<JobEvent>,
    /// The request's span, which the batch spans link to.
    pub span: tracing::Span,
}

impl Job {
    /// Whether the client is gone (its receiver dropped).
    pub fn is_cancelled(&self) -> bool {
        self.events.is_closed()
    }

    /// Whether its deadline has passed.
    pub fn is_expired(&self, now: Instant) -> bool {
        self.deadline.is_some_and(|d| now >= d)
    }

    /// Sends an event; a gone client is noticed at the next step.
    pub fn send(&self, event: JobEvent) {
        let _ = self.events.send(event);
    }

    /// Fails the job because its deadline passed.
    pub fn expire(&self, now: Instant) {
        self.send(JobEvent::Failed(ServeError::DeadlineExceeded {
            elapsed_ms: now.duration_since(self.received).as_millis() as u64,
        }));
    }
}
