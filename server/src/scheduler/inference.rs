//! The inference thread's loop: retire, admit, prefill, step. The decisions are made by
//! [`super::admission::admit`] and [`super::retirement::retire`]; this file runs the engine and
//! sends each job its events.

use std::time::{Duration, Instant};

use amp_network::{
    AmpNetwork,
    engine::{DecodeRequest, Engine, SceneState, Selection},
};
use burn::prelude::Device;

use super::{
    Finished, Job, JobEvent, SchedulerConfig, Timing,
    admission::{Budget, Pace, admit},
    queue::JobQueue,
    retirement::{Active, Outcome, retire, settle},
};
use crate::{error::ServeError, lifecycle::Lifecycle, observability};

/// How long an idle thread waits for work before checking whether it should exit.
const IDLE_POLL: Duration = Duration::from_millis(50);

type Scene = Active<SceneState>;

/// Runs until the server drains and nothing is left.
pub(super) fn run(
    network: &AmpNetwork,
    device: Device,
    config: &SchedulerConfig,
    queue: &JobQueue,
    lifecycle: &Lifecycle,
) {
    let _stopped = Stopped(queue);
    let engine = Engine::new(network, device).with_map_cache(config.map_token_cache);
    let selection = Selection::of(network.config());
    let budget = Budget {
        max_active_sequences: config.max_active_sequences,
        max_prefill_scenes: config.max_prefill_scenes,
    };
    let mut active: Vec<Scene> = Vec::new();
    let mut pace = Pace::default();
    loop {
        let now = Instant::now();
        for (scene, outcome) in retire(&mut active, now) {
            if outcome == Outcome::Finished {
                answer(&scene, &selection, now);
            }
            settle(&scene.job, outcome);
        }
        let sequences: usize = active.iter().map(|a| a.state.sequences()).sum();
        let idle = active.is_empty().then_some(IDLE_POLL);
        let admission = queue.take(idle, |waiting| {
            admit(waiting, sequences, budget, pace, Instant::now())
        });
        for (job, outcome) in &admission.dropped {
            settle(job, *outcome);
        }
        if !admission.admitted.is_empty() {
            prefill(&engine, admission.admitted, &mut active, &mut pace);
        }
        observability::active(
            active.len(),
            active.iter().map(|a| a.state.sequences()).sum(),
        );
        if active.is_empty() {
            if queue.may_exit(lifecycle) {
                break;
            }
            continue;
        }
        step(&engine, &mut active, &mut pace);
    }
}

/// Refuses what still waits when the thread ends, by draining or by a panic, so that no
/// client waits for a thread that is gone.
struct Stopped<'a>(&'a JobQueue);

impl Drop for Stopped<'_> {
    fn drop(&mut self) {
        for job in self.0.stop() {
            job.send(JobEvent::Failed(ServeError::Unavailable(
                "the inference thread has stopped",
            )));
        }
    }
}

/// Sends a finished scene its kept trajectories, or its rollouts.
fn answer(scene: &Scene, selection: &Selection, now: Instant) {
    let job = &scene.job;
    let state = &scene.state;
    let (agents, joint, rollouts) = if job.plan.rollouts().is_some() {
        (Vec::new(), Vec::new(), state.finish_rollouts())
    } else {
        let kept = job.options.num_trajectories;
        (
            state.finish(kept, selection),
            state.finish_joint(kept, selection.nms_distance),
            Vec::new(),
        )
    };
    let ms = |from: Instant, to: Instant| to.duration_since(from).as_secs_f64() * 1000.0;
    let total_ms = ms(job.received, now);
    let queue_ms = ms(job.received, scene.admitted);
    job.send(JobEvent::Done(Finished {
        agents,
        joint,
        rollouts,
        timing: Timing {
            queue_ms,
            context_ms: scene.prefill_ms,
            decode_ms: total_ms - queue_ms - scene.prefill_ms,
            total_ms,
        },
    }));
}

fn prefill(engine: &Engine<'_>, jobs: Vec<Job>, active: &mut Vec<Scene>, pace: &mut Pace) {
    let span = tracing::info_span!("prefill", scenes = jobs.len());
    for job in &jobs {
        span.follows_from(job.span.id());
    }
    let _entered = span.enter();
    let started = Instant::now();
    let cache_before = engine.map_cache_stats();
    let requests: Vec<DecodeRequest<'_>> = jobs
        .iter()
        .map(|j| DecodeRequest {
            tokens: &j.tokens,
            plan: j.plan,
        })
        .collect();
    let prefilled = engine.prefill(&requests);
    if let (Some(before), Some(after)) = (cache_before, engine.map_cache_stats()) {
        observability::map_tokens(after.hits - before.hits, after.misses - before.misses);
    }
    match prefilled {
        Ok(states) => {
            pace.prefilled(started.elapsed());
            let prefill_ms = started.elapsed().as_secs_f64() * 1000.0;
            observability::step_duration("prefill", started, jobs.len());
            let now = Instant::now();
            for (job, (state, first)) in jobs.into_iter().zip(states) {
                job.send(JobEvent::Step(first));
                observability::first_step(job.received, now);
                active.push(Active {
                    job,
                    state,
                    admitted: started,
                    prefill_ms,
                    last_step: now,
                });
            }
        }
        Err(error) => fail(jobs.iter(), &error.to_string()),
    }
}

fn step(engine: &Engine<'_>, active: &mut Vec<Scene>, pace: &mut Pace) {
    let mut running: Vec<&mut Scene> = active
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
            pace.stepped(started.elapsed());
            observability::step_duration("decode", started, scenes);
            let now = Instant::now();
            for ((job, last), output) in jobs.into_iter().zip(outputs) {
                job.send(JobEvent::Step(output));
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

/// Fails the jobs of a batch the model failed on; the thread goes on with the others.
fn fail<'a>(jobs: impl Iterator<Item = &'a Job>, message: &str) {
    for job in jobs {
        tracing::error!(scene_id = %job.scene_id, "model failure: {message}");
        job.send(JobEvent::Failed(ServeError::Internal(message.to_owned())));
        settle(job, Outcome::Failed);
    }
}
