//! Which running scenes leave the batch, and how every request that leaves the scheduler is
//! accounted for: one place sends the deadline error and records the outcome, whether the job
//! left from the queue or from the batch.

use std::time::Instant;

use amp_network::engine::SceneState;

use super::Job;
use crate::observability;

/// How a request left the scheduler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Outcome {
    /// Every step decoded; the trajectories are sent.
    Finished,
    /// The client went away.
    Cancelled,
    /// The deadline passed first.
    Expired,
    /// The model failed on its batch.
    Failed,
}

impl Outcome {
    /// The `outcome` label of the request metrics.
    pub(super) fn label(self) -> &'static str {
        match self {
            Self::Finished => "ok",
            Self::Cancelled => "cancelled",
            Self::Expired => "deadline",
            Self::Failed => "internal",
        }
    }
}

/// What retirement needs to know of a scene's decoding.
pub(super) trait Progress {
    /// Whether every token of its plan is decoded.
    fn is_finished(&self) -> bool;
    /// Tokens decoded so far.
    fn produced(&self) -> usize;
}

impl Progress for SceneState {
    fn is_finished(&self) -> bool {
        SceneState::is_finished(self)
    }

    fn produced(&self) -> usize {
        SceneState::produced(self)
    }
}

/// A scene in the running batch.
#[derive(Debug)]
pub(super) struct Active<S> {
    pub(super) job: Job,
    pub(super) state: S,
    /// The job is done once this many tokens are decoded (or its plan's horizon is): a
    /// session's job decodes one token and hands its scene back.
    pub(super) until: usize,
    /// When its prefill started.
    pub(super) admitted: Instant,
    pub(super) prefill_ms: f64,
    pub(super) last_step: Instant,
}

impl<S: Progress> Active<S> {
    /// Whether the job has every token it asked for.
    pub(super) fn is_done(&self) -> bool {
        self.state.is_finished() || self.state.produced() >= self.until
    }
}

/// Takes out of `active` the scenes that leave now: cancelled, expired or finished, in that
/// order of precedence (a gone client gets nothing; a late one gets the deadline error even if
/// its last step is in).
pub(super) fn retire<S: Progress>(
    active: &mut Vec<Active<S>>,
    now: Instant,
) -> Vec<(Active<S>, Outcome)> {
    let mut retired = Vec::new();
    let mut staying = Vec::with_capacity(active.len());
    for scene in active.drain(..) {
        let outcome = if scene.job.is_cancelled() {
            Some(Outcome::Cancelled)
        } else if scene.job.is_expired(now) {
            Some(Outcome::Expired)
        } else if scene.is_done() {
            Some(Outcome::Finished)
        } else {
            None
        };
        match outcome {
            Some(outcome) => retired.push((scene, outcome)),
            None => staying.push(scene),
        }
    }
    *active = staying;
    retired
}

/// Closes the books on a job that leaves with `outcome`: an expired job is told so, and every
/// outcome is recorded in the request metrics. The answer of a finished job is sent by the
/// caller, which has its trajectories.
pub(super) fn settle(job: &Job, outcome: Outcome) {
    if outcome == Outcome::Expired {
        job.expire();
    }
    if !job.work.is_held() {
        observability::request_finished(outcome.label(), job.received);
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use metrics_util::debugging::{DebugValue, DebuggingRecorder};

    use super::*;
    use crate::scheduler::{JobEvent, job::testing::job};

    struct Decoded(bool);

    impl Progress for Decoded {
        fn is_finished(&self) -> bool {
            self.0
        }

        fn produced(&self) -> usize {
            usize::from(self.0)
        }
    }

    fn active(job: Job, finished: bool) -> Active<Decoded> {
        let now = Instant::now();
        Active {
            job,
            state: Decoded(finished),
            until: usize::MAX,
            admitted: now,
            prefill_ms: 0.0,
            last_step: now,
        }
    }

    #[test]
    fn finished_cancelled_and_expired_scenes_leave_the_rest_stay() {
        let now = Instant::now();
        let (running, _r1) = job("running", 8, None);
        let (done, _r2) = job("done", 8, None);
        let (gone, gone_receiver) = job("gone", 8, None);
        drop(gone_receiver);
        let (late, _r3) = job("late", 8, Some(now - Duration::from_millis(1)));
        let mut scenes = vec![
            active(running, false),
            active(done, true),
            active(gone, true),
            active(late, true),
        ];
        let retired: Vec<(String, Outcome)> = retire(&mut scenes, now)
            .into_iter()
            .map(|(a, o)| (a.job.scene_id, o))
            .collect();
        assert_eq!(
            retired,
            [
                ("done".to_owned(), Outcome::Finished),
                ("gone".to_owned(), Outcome::Cancelled),
                ("late".to_owned(), Outcome::Expired),
            ]
        );
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0].job.scene_id, "running");
    }

    #[test]
    fn expired_jobs_are_told_and_counted_in_the_request_metrics() {
        let recorder = DebuggingRecorder::new();
        let snapshotter = recorder.snapshotter();
        let now = Instant::now();
        let (late, mut events) = job("late", 8, Some(now - Duration::from_millis(1)));
        let (gone, gone_events) = job("gone", 8, None);
        drop(gone_events);
        metrics::with_local_recorder(&recorder, || {
            let mut scenes = vec![active(late, false), active(gone, false)];
            for (scene, outcome) in retire(&mut scenes, now) {
                settle(&scene.job, outcome);
            }
        });
        assert!(matches!(
            events.try_recv(),
            Ok(JobEvent::Failed(
                crate::error::ServeError::DeadlineExceeded { .. }
            ))
        ));
        let snapshot = snapshotter.snapshot().into_vec();
        let samples = |outcome: &str| -> usize {
            snapshot
                .iter()
                .filter(|(key, ..)| {
                    let key = key.key();
                    key.name() == "amp_request_seconds"
                        && key
                            .labels()
                            .any(|l| l.key() == "outcome" && l.value() == outcome)
                })
                .map(|(.., value)| match value {
                    DebugValue::Histogram(values) => values.len(),
                    _ => 0,
                })
                .sum()
        };
        assert_eq!(samples("deadline"), 1, "the expired job is counted");
        assert_eq!(samples("cancelled"), 1, "so is the cancelled one");
    }
}
