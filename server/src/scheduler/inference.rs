//! The inference thread's loop.

use std::{
    sync::{
        atomic::Ordering,
        mpsc::{Receiver, RecvTimeoutError, TryRecvError},
    },
    time::{Duration, Instant},
};

use amp_model::{
    engine::{Engine, SceneState},
    network::model::AmpNetwork,
    tokens::STEP_SECONDS,
};
use amp_proto::amp::v1 as pb;
use burn::prelude::Device;

use super::{Job, JobEvent, SchedulerConfig, Shared};
use crate::{convert, error::ServeError, observability};

/// How long an idle thread waits for work before checking whether it should exit.
const IDLE_POLL: Duration = Duration::from_millis(50);

/// A scene in flight.
struct Active {
    job: Job,
    state: SceneState,
    admitted: Instant,
    prefill_ms: f64,
    last_step: Instant,
}

pub(super) fn run(
    network: &AmpNetwork,
    device: Device,
    config: &SchedulerConfig,
    queue: &Receiver<Job>,
    shared: &Shared,
) {
    let engine = Engine::new(network, device);
    let modes = network.config().modes;
    let seconds_per_token = (STEP_SECONDS * network.config().steps_per_token as f64) as f32;
    let nms_distance = network.config().nms_distance as f32;
    let mut active: Vec<Active> = Vec::new();
    let mut held: Option<Job> = None;
    loop {
        let now = Instant::now();
        active.retain(|a| keep(a, now, nms_distance));
        let mut admitted: Vec<Job> = Vec::new();
        let mut sequences: usize = active.iter().map(|a| a.state.sequences()).sum();
        while admitted.len() < config.max_prefill_scenes {
            let idle = active.is_empty() && admitted.is_empty();
            let next = match held.take() {
                Some(job) => Some(job),
                None => {
                    let received = if idle {
                        match queue.recv_timeout(IDLE_POLL) {
                            Ok(job) => Some(job),
                            Err(RecvTimeoutError::Timeout) => None,
                            Err(RecvTimeoutError::Disconnected) => return,
                        }
                    } else {
                        match queue.try_recv() {
                            Ok(job) => Some(job),
                            Err(TryRecvError::Empty) => None,
                            Err(TryRecvError::Disconnected) => return,
                        }
                    };
                    if received.is_some() {
                        shared.queued.fetch_sub(1, Ordering::SeqCst);
                        observability::queue_size(shared.queued.load(Ordering::SeqCst));
                    }
                    received
                }
            };
            let Some(job) = next else { break };
            if job.is_cancelled() {
                observability::request_finished("cancelled", job.received);
                continue;
            }
            let now = Instant::now();
            if job.is_expired(now) {
                job.expire(now);
                continue;
            }
            let need = job.tokens.focal.len() * modes;
            if sequences + need > config.max_active_sequences
                && !(active.is_empty() && admitted.is_empty())
            {
                held = Some(job);
                break;
            }
            sequences += need;
            admitted.push(job);
        }
        if !admitted.is_empty() {
            prefill(&engine, admitted, &mut active, seconds_per_token);
        }
        observability::active(
            active.len(),
            active.iter().map(|a| a.state.sequences()).sum(),
        );
        if active.is_empty() {
            if held.is_none()
                && shared.closing.load(Ordering::SeqCst)
                && shared.queued.load(Ordering::SeqCst) == 0
            {
                return;
            }
            continue;
        }
        step(&engine, &mut active, seconds_per_token);
    }
}

/// Whether an active scene stays: finished ones are answered, gone or late ones dropped.
fn keep(active: &Active, now: Instant, nms_distance: f32) -> bool {
    if active.job.is_cancelled() {
        observability::request_finished("cancelled", active.job.received);
        return false;
    }
    if active.job.is_expired(now) {
        active.job.expire(now);
        observability::request_finished("deadline", active.job.received);
        return false;
    }
    if active.state.is_finished() {
        let options = &active.job.options;
        let agents = active.state.finish(options.num_trajectories, nms_distance);
        let total_ms = now.duration_since(active.job.received).as_secs_f64() * 1000.0;
        let queue_ms = active
            .admitted
            .duration_since(active.job.received)
            .as_secs_f64()
            * 1000.0;
        let timing = pb::Timing {
            queue_ms,
            context_ms: active.prefill_ms,
            decode_ms: total_ms - queue_ms - active.prefill_ms,
            total_ms,
        };
        active.job.send(JobEvent::Done(convert::prediction(
            &active.job.scene_id,
            &agents,
            &active.job.agent_ids,
            timing,
        )));
        observability::request_finished("ok", active.job.received);
        return false;
    }
    true
}

fn prefill(engine: &Engine<'_>, jobs: Vec<Job>, active: &mut Vec<Active>, seconds_per_token: f32) {
    let span = tracing::info_span!("prefill", scenes = jobs.len());
    for job in &jobs {
        span.follows_from(job.span.id());
    }
    let _entered = span.enter();
    let started = Instant::now();
    let requests: Vec<(&amp_model::tokens::SceneTokens, usize)> = jobs
        .iter()
        .map(|j| (&j.tokens, j.options.horizon_tokens))
        .collect();
    match engine.prefill(&requests) {
        Ok(states) => {
            let ms = started.elapsed().as_secs_f64() * 1000.0;
            observability::step_duration("prefill", started, jobs.len());
            let now = Instant::now();
            for (job, (state, first)) in jobs.into_iter().zip(states) {
                job.send(JobEvent::Step(convert::step_event(
                    &first,
                    &job.agent_ids,
                    &job.options,
                    seconds_per_token,
                )));
                observability::first_step(job.received, now);
                active.push(Active {
                    job,
                    state,
                    admitted: started,
                    prefill_ms: ms,
                    last_step: now,
                });
            }
        }
        Err(error) => fail(jobs.iter(), &error.to_string()),
    }
}

fn step(engine: &Engine<'_>, active: &mut Vec<Active>, seconds_per_token: f32) {
    let mut running: Vec<&mut Active> = active
        .iter_mut()
        .filter(|a| !a.state.is_finished())
        .collect();
    if running.is_empty() {
        return;
    }
    let span = tracing::info_span!("decode_step", scenes = running.len());
    for a in &running {
        span.follows_from(a.job.span.id());
    }
    let _entered = span.enter();
    let started = Instant::now();
    let mut states: Vec<&mut SceneState> = Vec::with_capacity(running.len());
    let mut jobs: Vec<(&Job, &mut Instant)> = Vec::with_capacity(running.len());
    for a in running.iter_mut() {
        let Active {
            job,
            state,
            last_step,
            ..
        } = &mut **a;
        states.push(state);
        jobs.push((job, last_step));
    }
    let scenes = states.len();
    match engine.step(&mut states) {
        Ok(outputs) => {
            observability::step_duration("decode", started, scenes);
            let now = Instant::now();
            for ((job, last), output) in jobs.into_iter().zip(outputs) {
                job.send(JobEvent::Step(convert::step_event(
                    &output,
                    &job.agent_ids,
                    &job.options,
                    seconds_per_token,
                )));
                observability::inter_step(*last, now);
                *last = now;
            }
        }
        Err(error) => {
            let message = error.to_string();
            fail(jobs.iter().map(|(j, _)| *j), &message);
            drop(jobs);
            drop(states);
            drop(running);
            active.retain(|a| a.state.is_finished());
        }
    }
}

fn fail<'a>(jobs: impl Iterator<Item = &'a Job>, message: &str) {
    for job in jobs {
        tracing::error!(scene_id = %job.scene_id, "model failure: {message}");
        job.send(JobEvent::Failed(ServeError::Internal(message.to_owned())));
        observability::request_finished("internal", job.received);
    }
}
