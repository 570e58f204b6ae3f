//! A queued call's events as `amp.v1` messages: the inference thread sends engine types, and
//! each call kind ([`Reply`]) turns them into its own protocol-free messages here, on the
//! caller's task rather than on the inference thread, cut off at the call's deadline.

use std::time::Instant;

use amp_network::engine::StepOutput;
use amp_proto::amp::v1 as pb;
use amp_scene::PredictOptions;
use tokio::sync::mpsc;

use crate::{
    convert,
    error::ServeError,
    observability::RequestOutcome,
    scheduler::{Finished, JobEvent},
};

/// What a call is told.
#[derive(Debug, Clone)]
pub(crate) enum CallEvent<S, D> {
    /// One decoded step.
    Step(S),
    /// The final answer; nothing follows.
    Done(D),
    /// The call failed; nothing follows.
    Failed(ServeError),
}

/// How one kind of call spells the engine's outputs.
pub(crate) trait Reply: Send + 'static {
    /// A streamed step.
    type Step;
    /// The final answer.
    type Done;
    /// The caller's scene id.
    fn scene_id(&self) -> &str;
    /// One decoded step.
    fn step(&self, step: &StepOutput) -> Self::Step;
    /// The final answer of a finished job.
    fn done(&self, finished: Finished) -> Self::Done;
}

/// A prediction: the focal agents' modes at each step, their kept trajectories at the end.
#[derive(Debug)]
pub(crate) struct PredictReply {
    pub scene_id: String,
    /// The focal agents' ids, in request order.
    pub agent_ids: Vec<i32>,
    pub options: PredictOptions,
    pub seconds_per_token: f32,
}

impl Reply for PredictReply {
    type Step = pb::StepEvent;
    type Done = pb::Prediction;

    fn scene_id(&self) -> &str {
        &self.scene_id
    }

    fn step(&self, step: &StepOutput) -> pb::StepEvent {
        convert::step_event(step, &self.agent_ids, &self.options, self.seconds_per_token)
    }

    fn done(&self, finished: Finished) -> pb::Prediction {
        convert::prediction(
            &self.scene_id,
            &finished.agents,
            &finished.joint,
            &self.agent_ids,
            &self.options,
            finished.timing,
        )
    }
}

/// A rollout: every rollout's new token at each step, every rollout whole at the end.
#[derive(Debug)]
pub(crate) struct RolloutReply {
    pub scene_id: String,
    /// The simulated agents' ids, in request order.
    pub agent_ids: Vec<i32>,
    pub seconds_per_token: f32,
}

impl Reply for RolloutReply {
    type Step = pb::RolloutStep;
    type Done = pb::RolloutResult;

    fn scene_id(&self) -> &str {
        &self.scene_id
    }

    fn step(&self, step: &StepOutput) -> pb::RolloutStep {
        convert::rollout_step(step, &self.agent_ids, self.seconds_per_token)
    }

    fn done(&self, finished: Finished) -> pb::RolloutResult {
        convert::rollout_result(
            &self.scene_id,
            &finished.rollouts,
            &self.agent_ids,
            finished.timing,
        )
    }
}

/// A queued call's events.
#[derive(Debug)]
pub(crate) struct Events<R> {
    pub(crate) receiver: mpsc::UnboundedReceiver<JobEvent>,
    pub(crate) outcome: RequestOutcome,
    pub(crate) deadline: Option<Instant>,
    pub(crate) received: Instant,
    pub(crate) reply: R,
}

impl<R: Reply> Events<R> {
    /// The next event; after `Done` or `Failed`, `None`.
    pub(crate) async fn next(&mut self) -> Option<CallEvent<R::Step, R::Done>> {
        let event = match self.deadline {
            None => self.receiver.recv().await,
            Some(deadline) => {
                match tokio::time::timeout_at(deadline.into(), self.receiver.recv()).await {
                    Ok(event) => event,
                    Err(_) => Some(JobEvent::Failed(ServeError::DeadlineExceeded {
                        deadline_ms: deadline.duration_since(self.received).as_millis() as u64,
                    })),
                }
            }
        };
        Some(match event? {
            JobEvent::Step(step) => CallEvent::Step(self.reply.step(&step)),
            JobEvent::Done(finished) => {
                self.receiver.close();
                self.outcome.finish("ok");
                CallEvent::Done(self.reply.done(finished))
            }
            JobEvent::Failed(error) => {
                self.receiver.close();
                self.outcome.finish(error.kind().outcome());
                CallEvent::Failed(error)
            }
        })
    }

    /// Skips the steps and waits for the final answer.
    pub(crate) async fn answer(mut self) -> Result<R::Done, ServeError> {
        loop {
            match self.next().await {
                Some(CallEvent::Step(_)) => continue,
                Some(CallEvent::Done(answer)) => return Ok(answer),
                Some(CallEvent::Failed(error)) => return Err(error),
                None => {
                    return Err(ServeError::Internal(
                        "the inference thread dropped the request".into(),
                    ));
                }
            }
        }
    }
}
