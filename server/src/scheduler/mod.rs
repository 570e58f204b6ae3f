//! The batching scheduler: a bounded queue in front of one inference thread that owns the
//! model (burn's CPU kernels block; they never run on the async runtime's threads).
//!
//! Each iteration of the thread admits queued scenes within two budgets (active sequences,
//! scenes prefilled per iteration), prefills them in one batched call, runs one decode step for
//! every active scene in one batched call, sends each scene its step, and retires finished,
//! cancelled and expired scenes. Nothing is preempted once admitted. A full queue refuses at
//! once; once the server's lifecycle is draining, new work is refused and the thread exits
//! when what it holds is done.
//!
//! The decisions are plain functions over plain data, tested without a model or a thread:
//! `admission` (which waiting jobs join the batch) and `retirement` (which scenes leave it,
//! and how every request's outcome is recorded). The thread sends engine types; the protobuf
//! messages are made at the edge, in [`crate::events::Events`].

mod admission;
mod inference;
pub(crate) mod job;
mod queue;
mod retirement;

use std::{sync::Arc, thread::JoinHandle};

use amp_network::AmpNetwork;
use burn::prelude::Device;

use crate::{error::ServeError, lifecycle::Lifecycle, priority::ComputePriority};
pub(crate) use job::{Finished, Job, JobEvent, Timing, Work};
use queue::JobQueue;
use retirement::Outcome;

/// Budgets of the scheduler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SchedulerConfig {
    /// Requests that may wait.
    pub queue_capacity: usize,
    /// Sequences (focal agents x modes) decoded together at most.
    pub max_active_sequences: usize,
    /// Scenes prefilled per iteration at most.
    pub max_prefill_scenes: usize,
    /// Map token encodings the engine keeps across requests.
    pub map_token_cache: usize,
    /// What a refused client is told to wait, seconds.
    pub retry_after_s: u64,
    /// Priority of the inference thread.
    pub compute_priority: ComputePriority,
}

/// The handle request handlers submit through.
#[derive(Debug)]
pub(crate) struct Scheduler {
    queue: Arc<JobQueue>,
    lifecycle: Lifecycle,
    thread: std::sync::Mutex<Option<JoinHandle<()>>>,
}

impl Scheduler {
    /// Starts the inference thread with `network` on `device`; it runs until `lifecycle` is
    /// draining and everything it was given is done.
    pub(crate) fn start(
        network: AmpNetwork,
        device: Device,
        config: SchedulerConfig,
        lifecycle: Lifecycle,
    ) -> std::io::Result<Self> {
        let queue = Arc::new(JobQueue::new(config.queue_capacity, config.retry_after_s));
        let thread = std::thread::Builder::new()
            .name("amp-inference".into())
            .spawn({
                let (queue, lifecycle) = (queue.clone(), lifecycle.clone());
                move || {
                    config.compute_priority.apply_to_this_thread();
                    inference::run(&network, device, &config, &queue, &lifecycle)
                }
            })?;
        Ok(Self {
            queue,
            lifecycle,
            thread: std::sync::Mutex::new(Some(thread)),
        })
    }

    /// Refuses at once when the queue is full: checked before a request is decoded, so that a
    /// full server spends nothing on the requests it sheds. [`Self::submit`] checks again.
    pub(crate) fn has_room(&self) -> Result<(), ServeError> {
        self.queue.has_room()
    }

    /// Queues a job, or refuses it at once (full queue, draining, or no thread).
    pub(crate) fn submit(&self, job: Job) -> Result<(), ServeError> {
        self.queue.push(job, &self.lifecycle)
    }

    /// Waits (blocking) until the inference thread has finished everything it held.
    pub(crate) fn join(&self) {
        let thread = self.thread.lock().ok().and_then(|mut t| t.take());
        if let Some(thread) = thread {
            let _ = thread.join();
        }
    }
}
