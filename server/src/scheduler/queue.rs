//! The bounded queue between the request handlers and the inference thread. Its length is
//! counted in one place, the deque itself; a job the budget cannot take yet stays at its front.

use std::{
    collections::VecDeque,
    sync::{Condvar, Mutex, MutexGuard},
    time::Duration,
};

use super::Job;
use crate::{
    error::ServeError,
    lifecycle::{Lifecycle, Phase},
    observability,
};

#[derive(Debug, Default)]
struct Waiting {
    jobs: VecDeque<Job>,
    /// The inference thread has exited: nothing would ever take a job.
    stopped: bool,
}

/// Jobs waiting for admission, oldest first.
#[derive(Debug)]
pub(super) struct JobQueue {
    waiting: Mutex<Waiting>,
    arrived: Condvar,
    capacity: usize,
    retry_after_s: u64,
}

impl JobQueue {
    pub(super) fn new(capacity: usize, retry_after_s: u64) -> Self {
        Self {
            waiting: Mutex::new(Waiting::default()),
            arrived: Condvar::new(),
            capacity,
            retry_after_s,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Waiting> {
        // A panic elsewhere while holding the lock leaves a deque that is still consistent.
        self.waiting.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues `job`, or refuses it at once. The phase is read under the queue's lock, so a job
    /// is never queued after the thread decided to exit.
    pub(super) fn push(&self, job: Job, lifecycle: &Lifecycle) -> Result<(), ServeError> {
        let mut waiting = self.lock();
        if lifecycle.phase() >= Phase::Draining {
            return Err(ServeError::Unavailable("the server is shutting down"));
        }
        if waiting.stopped {
            return Err(ServeError::Unavailable("the inference thread has stopped"));
        }
        // A session's jobs are bounded by the sessions the server keeps (--max-sessions), not
        // by the queue: refusing one would lose the session's scene, which the job carries.
        if !job.work.is_held() {
            self.room(&waiting)?;
        }
        waiting.jobs.push_back(job);
        observability::queue_size(waiting.jobs.len());
        self.arrived.notify_one();
        Ok(())
    }

    /// Refuses when the queue is full.
    pub(super) fn has_room(&self) -> Result<(), ServeError> {
        self.room(&self.lock())
    }

    fn room(&self, waiting: &Waiting) -> Result<(), ServeError> {
        if waiting.jobs.len() >= self.capacity {
            return Err(ServeError::QueueFull {
                capacity: self.capacity,
                retry_after_s: self.retry_after_s,
            });
        }
        Ok(())
    }

    /// Runs `take` on the waiting jobs, first waiting up to `idle` for one to arrive when there
    /// is none and `idle` is given.
    pub(super) fn take<T>(
        &self,
        idle: Option<Duration>,
        take: impl FnOnce(&mut VecDeque<Job>) -> T,
    ) -> T {
        let mut waiting = self.lock();
        if let Some(timeout) = idle.filter(|_| waiting.jobs.is_empty()) {
            waiting = match self.arrived.wait_timeout(waiting, timeout) {
                Ok((guard, _)) => guard,
                Err(poisoned) => poisoned.into_inner().0,
            };
        }
        let taken = take(&mut waiting.jobs);
        observability::queue_size(waiting.jobs.len());
        taken
    }

    /// Whether the thread may exit: draining and nothing left waiting. Once it says yes, no
    /// job is queued any more.
    pub(super) fn may_exit(&self, lifecycle: &Lifecycle) -> bool {
        let mut waiting = self.lock();
        let exit = lifecycle.phase() >= Phase::Draining && waiting.jobs.is_empty();
        waiting.stopped |= exit;
        exit
    }

    /// Marks the thread gone and hands back whatever still waited.
    pub(super) fn stop(&self) -> Vec<Job> {
        let mut waiting = self.lock();
        waiting.stopped = true;
        let left = waiting.jobs.drain(..).collect();
        observability::queue_size(0);
        left
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        error::ErrorKind,
        scheduler::{Work, job::testing::job},
    };

    #[test]
    fn a_sessions_jobs_are_queued_beyond_the_capacity_and_predictions_are_not() {
        let queue = JobQueue::new(1, 1);
        let lifecycle = Lifecycle::default();
        let (first, _r1) = job("first", 1, None);
        queue.push(first, &lifecycle).unwrap();
        let (mut held, _r2) = job("held", 1, None);
        // Stands in for a session's held scene: the queue reads only the job's kind.
        held.work = Work::Resumed;
        queue.push(held, &lifecycle).unwrap();
        let (late, _r3) = job("late", 1, None);
        let refused = queue.push(late, &lifecycle).unwrap_err();
        assert_eq!(refused.kind(), ErrorKind::QueueFull);
        lifecycle.advance(Phase::Draining);
        let (mut draining, _r4) = job("draining", 1, None);
        draining.work = Work::Resumed;
        assert_eq!(
            queue.push(draining, &lifecycle).unwrap_err().kind(),
            ErrorKind::Unavailable,
            "a drain refuses a session's jobs too"
        );
    }
}
