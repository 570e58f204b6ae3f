//! Which waiting jobs join the running batch this iteration: plain data in, plain data out,
//! so the rule is tested without a model or a thread.

use std::{
    collections::VecDeque,
    time::{Duration, Instant},
};

use super::{Job, Outcome, Work};

/// The fastest prefill and decode step the engine has done: a lower bound on what a job will
/// take, so that one whose deadline falls before even that bound is not started (it would
/// spend a prefill and steps on an answer nobody waits for).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Pace {
    prefill: Option<Duration>,
    step: Option<Duration>,
}

impl Pace {
    /// A prefill call took `took`.
    pub(super) fn prefilled(&mut self, took: Duration) {
        self.prefill = Some(self.prefill.map_or(took, |p| p.min(took)));
    }

    /// A decode step took `took`.
    pub(super) fn stepped(&mut self, took: Duration) {
        self.step = Some(self.step.map_or(took, |s| s.min(took)));
    }

    /// The least `job` can take from admission to its last step (nothing before the engine's
    /// first calls).
    fn least(&self, job: &Job) -> Duration {
        let steps = job.plan.horizon().saturating_sub(1) as u32;
        self.prefill.unwrap_or_default() + self.step.unwrap_or_default() * steps
    }
}

/// What one iteration may admit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Budget {
    /// Sequences (focal agents x modes) decoded together at most.
    pub(super) max_active_sequences: usize,
    /// Scenes prefilled per iteration at most.
    pub(super) max_prefill_scenes: usize,
}

/// The result of one admission.
#[derive(Debug, Default)]
pub(super) struct Admission {
    /// Jobs to prefill now, oldest first.
    pub(super) admitted: Vec<Job>,
    /// Jobs that left the queue without running: their client is gone or their deadline passed.
    pub(super) dropped: Vec<(Job, Outcome)>,
    /// Whether the oldest remaining job waits for sequences to free up (it stays at the front:
    /// nothing behind it overtakes it).
    pub(super) held: bool,
}

/// Takes jobs from the front of `waiting` while the budget allows, `active_sequences` being
/// what already decodes, at most `max_prefill_scenes` of them to prefill (a session's held
/// scene needs none); a job that cannot finish by its deadline at `pace` leaves expired. A job
/// larger than the whole budget is admitted alone when nothing else runs, so it is never
/// starved.
pub(super) fn admit(
    waiting: &mut VecDeque<Job>,
    active_sequences: usize,
    budget: Budget,
    pace: Pace,
    now: Instant,
) -> Admission {
    let mut admission = Admission::default();
    let mut sequences = active_sequences;
    let mut prefills = 0;
    while let Some(job) = waiting.front() {
        // A session's held scene joins the batch without a prefill: only prefills are bounded.
        let prefill = matches!(job.work, Work::Scene { .. });
        if prefill && prefills >= budget.max_prefill_scenes {
            break;
        }
        let dropped = if job.is_cancelled() {
            Some(Outcome::Cancelled)
        } else if job.is_expired(now + pace.least(job)) {
            Some(Outcome::Expired)
        } else {
            None
        };
        if dropped.is_none() {
            let alone = sequences == 0 && admission.admitted.is_empty();
            if sequences + job.sequences() > budget.max_active_sequences && !alone {
                admission.held = true;
                break;
            }
            sequences += job.sequences();
        }
        let Some(job) = waiting.pop_front() else {
            break;
        };
        match dropped {
            Some(outcome) => admission.dropped.push((job, outcome)),
            None => {
                prefills += usize::from(prefill);
                admission.admitted.push(job);
            }
        }
    }
    admission
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::scheduler::job::testing::job;

    const BUDGET: Budget = Budget {
        max_active_sequences: 100,
        max_prefill_scenes: 4,
    };

    fn ids(jobs: &[Job]) -> Vec<&str> {
        jobs.iter().map(|j| j.scene_id.as_str()).collect()
    }

    #[test]
    fn admits_oldest_first_within_the_sequence_budget() {
        let now = Instant::now();
        let (a, _ra) = job("a", 40, None);
        let (b, _rb) = job("b", 40, None);
        let (c, _rc) = job("c", 40, None);
        let mut waiting = VecDeque::from([a, b, c]);
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), now);
        assert_eq!(ids(&admission.admitted), ["a", "b"]);
        assert!(admission.held, "c does not fit beside a and b");
        assert_eq!(
            ids(waiting.make_contiguous()),
            ["c"],
            "c stays at the front"
        );
        let admission = admit(&mut waiting, 80, BUDGET, Pace::default(), now);
        assert!(admission.admitted.is_empty() && admission.held);
        let admission = admit(&mut waiting, 60, BUDGET, Pace::default(), now);
        assert_eq!(ids(&admission.admitted), ["c"]);
        assert!(!admission.held && waiting.is_empty());
    }

    #[test]
    fn a_held_job_is_not_overtaken_by_smaller_ones() {
        let (big, _r1) = job("big", 90, None);
        let (small, _r2) = job("small", 10, None);
        let mut waiting = VecDeque::from([big, small]);
        let admission = admit(&mut waiting, 20, BUDGET, Pace::default(), Instant::now());
        assert!(admission.admitted.is_empty());
        assert!(admission.held);
        assert_eq!(ids(waiting.make_contiguous()), ["big", "small"]);
    }

    #[test]
    fn at_most_max_prefill_scenes_per_iteration() {
        let mut receivers = Vec::new();
        let mut waiting = VecDeque::new();
        for i in 0..6 {
            let (j, r) = job(&format!("s{i}"), 1, None);
            waiting.push_back(j);
            receivers.push(r);
        }
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), Instant::now());
        assert_eq!(ids(&admission.admitted), ["s0", "s1", "s2", "s3"]);
        assert!(
            !admission.held,
            "the budget of sequences is not what stopped it"
        );
        assert_eq!(waiting.len(), 2);
    }

    #[test]
    fn held_session_scenes_need_no_prefill_and_join_beyond_the_prefill_bound() {
        let mut receivers = Vec::new();
        let mut waiting = VecDeque::new();
        for i in 0..6 {
            let (mut j, r) = job(&format!("held{i}"), 1, None);
            // Stands in for a held scene: admission reads only whether a job prefills.
            j.work = Work::Resumed;
            waiting.push_back(j);
            receivers.push(r);
        }
        for i in 0..6 {
            let (j, r) = job(&format!("s{i}"), 1, None);
            waiting.push_back(j);
            receivers.push(r);
        }
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), Instant::now());
        assert_eq!(
            admission.admitted.len(),
            6 + 4,
            "every held scene, then 4 prefills"
        );
        assert_eq!(ids(waiting.make_contiguous()), ["s4", "s5"]);
    }

    #[test]
    fn cancelled_and_expired_jobs_leave_the_queue_without_using_the_budget() {
        let now = Instant::now();
        let (gone, gone_receiver) = job("gone", 90, None);
        drop(gone_receiver);
        let (late, _r1) = job("late", 90, Some(now - Duration::from_millis(1)));
        let (fine, _r2) = job("fine", 90, Some(now + Duration::from_secs(60)));
        let mut waiting = VecDeque::from([gone, late, fine]);
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), now);
        let dropped: Vec<(&str, Outcome)> = admission
            .dropped
            .iter()
            .map(|(j, o)| (j.scene_id.as_str(), *o))
            .collect();
        assert_eq!(
            dropped,
            [("gone", Outcome::Cancelled), ("late", Outcome::Expired)]
        );
        assert_eq!(ids(&admission.admitted), ["fine"]);
        assert!(waiting.is_empty());
    }

    #[test]
    fn a_job_that_cannot_finish_by_its_deadline_is_not_started() {
        let now = Instant::now();
        let mut pace = Pace::default();
        pace.prefilled(Duration::from_millis(80));
        pace.prefilled(Duration::from_millis(50));
        pace.stepped(Duration::from_millis(20));
        // 16 tokens: at least 50 + 15 x 20 = 350 ms.
        let (hopeless, _r1) = job("hopeless", 1, Some(now + Duration::from_millis(300)));
        let (tight, _r2) = job("tight", 1, Some(now + Duration::from_millis(400)));
        let (open, _r3) = job("open", 1, None);
        let mut waiting = VecDeque::from([hopeless, tight, open]);
        let admission = admit(&mut waiting, 0, BUDGET, pace, now);
        let dropped: Vec<(&str, Outcome)> = admission
            .dropped
            .iter()
            .map(|(j, o)| (j.scene_id.as_str(), *o))
            .collect();
        assert_eq!(dropped, [("hopeless", Outcome::Expired)]);
        assert_eq!(ids(&admission.admitted), ["tight", "open"]);
        let (early, _r4) = job("early", 1, Some(now + Duration::from_millis(1)));
        let mut waiting = VecDeque::from([early]);
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), now);
        assert_eq!(
            ids(&admission.admitted),
            ["early"],
            "before any engine call nothing is known"
        );
    }

    #[test]
    fn a_job_larger_than_the_budget_runs_alone_when_nothing_is_active() {
        let (huge, _r1) = job("huge", 500, None);
        let (next, _r2) = job("next", 1, None);
        let mut waiting = VecDeque::from([huge, next]);
        let admission = admit(&mut waiting, 0, BUDGET, Pace::default(), Instant::now());
        assert_eq!(ids(&admission.admitted), ["huge"], "alone, never starved");
        assert!(
            admission.held,
            "nothing joins it while it is over the budget"
        );
        let (huge, _r3) = job("huge", 500, None);
        let mut waiting = VecDeque::from([huge]);
        let admission = admit(&mut waiting, 1, BUDGET, Pace::default(), Instant::now());
        assert!(
            admission.admitted.is_empty(),
            "it waits while anything runs"
        );
        assert!(admission.held);
    }
}
