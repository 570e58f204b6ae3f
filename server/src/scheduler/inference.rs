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
    Finished, Job, JobEvent, SchedulerConfig, Timing, Work,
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
            settle(&scene.job, outcome);
            if outcome == Outcome::Finished {
                answer(scene, &selection, now);
            }
        }
        let sequences: usize = active.iter().map(|a| a.state.sequences()).sum();
        let idle = active.is_empty().then_some(IDLE_POLL);
        let admission = queue.take(idle, |waiting| {
            admit(waiting, sequences, budget, pace, Instant::now())
        });
        for (job, outcome) in &admission.dropped {
            settle(job, *outcome);
        }
        let (held, fresh): (Vec<Job>, Vec<Job>) = admission
            .admitted
            .into_iter()
            .partition(|j| matches!(j.work, Work::Held(_)));
        active.extend(held.into_iter().filter_map(resume));
        if !fresh.is_empty() {
            prefill(&engine, fresh, &mut active, &mut pace);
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

/// A session's held scene joins the running batch for one more token; `None` (the job told
/// why) for a job that holds none.
fn resume(mut job: Job) -> Option<Scene> {
    let Work::Held(state) = std::mem::replace(&mut job.work, Work::Resumed) else {
        job.send(JobEvent::Failed(ServeError::Internal(
            "a session job without its scene".into(),
        )));
        return None;
    };
    let now = Instant::now();
    Some(Active {
        job,
        until: state.produced() + 1,
        state: *state,
        admitted: now,
        prefill_ms: 0.0,
        last_step: now,
    })
}

/// Sends a finished scene its kept trajectories, or its rollouts; a session's job, its scene.
fn answer(scene: Scene, selection: &Selection, now: Instant) {
    let Active {
        job,
        state,
        admitted,
        prefill_ms,
        ..
    } = scene;
    let (agents, joint, rollouts, held) = if job.work.is_held() {
        (Vec::new(), Vec::new(), Vec::new(), Some(Box::new(state)))
    } else if job.plan.rollouts().is_some() {
        (Vec::new(), Vec::new(), state.finish_rollouts(), None)
    } else {
        let kept = job.options.num_trajectories;
        (
            state.finish(kept, selection),
            state.finish_joint(kept, selection.nms_distance),
            Vec::new(),
            None,
        )
    };
    let ms = |from: Instant, to: Instant| to.duration_since(from).as_secs_f64() * 1000.0;
    let total_ms = ms(job.received, now);
    let queue_ms = ms(job.received, admitted);
    job.send(JobEvent::Done(Finished {
        agents,
        joint,
        rollouts,
        held,
        timing: Timing {
            queue_ms,
            context_ms: prefill_ms,
            decode_ms: total_ms - queue_ms - prefill_ms,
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
        .filter_map(|j| match &j.work {
            Work::Scene { tokens, .. } => Some(DecodeRequest {
                tokens,
                plan: j.plan,
            }),
            Work::Held(_) | Work::Resumed => None,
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
                if !job.work.is_held() {
                    observability::first_step(job.received, now);
                }
                let until = if job.work.is_held() { 1 } else { usize::MAX };
                active.push(Active {
                    job,
                    state,
                    until,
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
    let mut running: Vec<&mut Scene> = active.iter_mut().filter(|a| !a.is_done()).collect();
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
                if !job.work.is_held() {
                    observability::inter_step(*last, now);
                }
                *last = now;
            }
        }
        Err(error) => {
            let message = error.to_string();
            fail(jobs.iter().map(|(j, _)| *j), &message);
            drop(jobs);
            drop(states);
            drop(running);
            active.retain(|a| a.is_done());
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
