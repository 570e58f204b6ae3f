//! A request in the scheduler: what it asks for and where its events go.

use std::time::Instant;

use amp_network::engine::{
    AgentTrajectories, DecodePlan, JointTrajectory, SceneState, StepOutput, Trajectory,
};
use amp_scene::{PredictOptions, tokens::SceneTokens};
use tokio::sync::mpsc;

use crate::error::ServeError;

/// What the inference thread tells a request, in the engine's types: turning them into
/// protobuf messages is the front ends' work, off the inference thread.
#[derive(Debug)]
pub(crate) enum JobEvent {
    /// One decoded step, as soon as it exists.
    Step(StepOutput),
    /// What the finished job decoded; nothing follows.
    Done(Finished),
    /// The request failed; nothing follows.
    Failed(ServeError),
}

/// What a finished job decoded, as its plan asked.
#[derive(Debug)]
pub(crate) struct Finished {
    /// The kept trajectories per focal agent, in the tokens' focal order (none for rollouts).
    pub agents: Vec<AgentTrajectories>,
    /// The joint rollout's kept joint futures (none without a pair).
    pub joint: Vec<JointTrajectory>,
    /// Per closed-loop rollout, every focal agent's trajectory (none without rollouts, and
    /// none for a session's job).
    pub rollouts: Vec<Vec<Trajectory>>,
    /// A session's job: its scene, handed back to the session that holds it between ticks.
    pub held: Option<Box<SceneState>>,
    /// Where the request's time went.
    pub timing: Timing,
}

/// Where a request's time went, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Timing {
    /// Waiting in the queue.
    pub queue_ms: f64,
    /// Its prefill (context encoding and observed tokens), shared with its batch.
    pub context_ms: f64,
    /// Decoding, from the end of the prefill to the last step.
    pub decode_ms: f64,
    /// Arrival to answer.
    pub total_ms: f64,
}

/// What a job decodes.
#[derive(Debug)]
pub(crate) enum Work {
    /// A scene to prefill, then to decode to its plan's horizon; with `hold`, a session's
    /// (re)anchor: handed back after its prefill instead.
    Scene { tokens: SceneTokens, hold: bool },
    /// A session's held scene, to decode one more token of and hand back.
    Held(Box<SceneState>),
    /// A held scene now in the running batch (its state moved there).
    Resumed,
}

impl Work {
    /// Whether a session holds the scene between its jobs: the job hands it back, and is no
    /// request of its own in the request metrics (the session's tick is counted instead).
    pub(crate) fn is_held(&self) -> bool {
        !matches!(self, Self::Scene { hold: false, .. })
    }
}

/// One scene to predict.
#[derive(Debug)]
pub(crate) struct Job {
    /// The caller's scene id, for logs.
    pub scene_id: String,
    /// What it decodes.
    pub work: Work,
    /// Validated options.
    pub options: PredictOptions,
    /// What it decodes, resolved against the model and the server's limits.
    pub plan: DecodePlan,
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
    /// Sequences it decodes once admitted, as its plan counts them.
    pub(crate) fn sequences(&self) -> usize {
        self.plan.sequences()
    }

    /// Whether the client is gone (its receiver dropped).
    pub(crate) fn is_cancelled(&self) -> bool {
        self.events.is_closed()
    }

    /// Whether its deadline has passed.
    pub(crate) fn is_expired(&self, now: Instant) -> bool {
        self.deadline.is_some_and(|d| now >= d)
    }

    /// Sends an event; a gone client is noticed at the next step.
    pub(crate) fn send(&self, event: JobEvent) {
        let _ = self.events.send(event);
    }

    /// Fails the job because its deadline passed.
    pub(crate) fn expire(&self) {
        let deadline = self.deadline.unwrap_or(self.received);
        self.send(JobEvent::Failed(ServeError::DeadlineExceeded {
            deadline_ms: deadline.duration_since(self.received).as_millis() as u64,
        }));
    }
}

/// Jobs for the scheduler's unit tests: real tokens of a small generated scene.
#[cfg(test)]
pub(crate) mod testing {
    use amp_scene::{
        config::AmpConfig,
        synthetic::{SceneSize, womd_like_scene},
    };

    use super::*;

    /// A job named `id` that counts as `sequences` sequences, and its event receiver.
    pub(crate) fn job(
        id: &str,
        sequences: usize,
        deadline: Option<Instant>,
    ) -> (Job, mpsc::UnboundedReceiver<JobEvent>) {
        let scene = womd_like_scene(
            1,
            SceneSize {
                focal: 1,
                others: 2,
                polylines: 4,
            },
        );
        // One focal agent under a model of `sequences` modes: `sequences` sequences.
        let config = AmpConfig {
            modes: sequences,
            ..AmpConfig::tiny()
        };
        let tokens = SceneTokens::new(&scene, &scene.map, &config);
        let plan = DecodePlan::new(&config, &tokens, config.future_tokens);
        assert_eq!(plan.sequences(), sequences);
        let (events, receiver) = mpsc::unbounded_channel();
        let job = Job {
            scene_id: id.to_owned(),
            work: Work::Scene {
                tokens,
                hold: false,
            },
            options: PredictOptions::default(),
            plan,
            received: Instant::now(),
            deadline,
            events,
            span: tracing::Span::none(),
        };
        (job, receiver)
    }
}
