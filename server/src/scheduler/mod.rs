//! The batching scheduler: a bounded queue in front of one inference thread that owns the
//! model (burn's CPU kernels block; they never run on the async runtime's threads).
//!
//! Each iteration of the thread admits queued scenes within two budgets (active sequences,
//! scenes prefilled per iteration), prefills them in one batched call, runs one decode step for
//! every active scene in one batched call, sends each scene its step, and retires finished,
//! cancelled and expired scenes. Nothing is preempted once admitted. A full queue refuses at
//! once; a closed scheduler refuses new work and the thread exits when what it holds is done.

mod inference;
pub mod job;

use std::{
    sync::{
        Arc,
        atomic::{AtomicBool, AtomicUsize, Ordering},
        mpsc::{self, SyncSender, TrySendError},
    },
    thread::JoinHandle,
};

use amp_model::network::model::AmpNetwork;
use burn::prelude::Device;

use crate::{error::ServeError, observability};
pub use job::{Job, JobEvent};

/// Budgets of the scheduler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SchedulerConfig {
    /// Requests that may wait.
    pub queue_capacity: usize,
    /// Sequences (focal agents x modes) decoded together at most.
    pub max_active_sequences: usize,
    /// Scenes prefilled per iteration at most.
    pub max_prefill_scenes: usize,
    /// What a refused client is told to wait, seconds.
    pub retry_after_s: u64,
}

/// State the request handlers and the inference thread share.
#[derive(Debug, Default)]
struct Shared {
    queued: AtomicUsize,
    closing: AtomicBool,
}

/// The handle request handlers submit through.
#[derive(Debug)]
pub struct Scheduler {
    queue: SyncSender<Job>,
    shared: Arc<Shared>,
    config: SchedulerConfig,
    thread: std::sync::Mutex<Option<JoinHandle<()>>>,
}

impl Scheduler {
    /// Starts the inference thread with `network` on `device`.
    pub fn start(
        network: AmpNetwork,
        device: Device,
        config: SchedulerConfig,
    ) -> std::io::Result<Self> {
        let (queue, receiver) = mpsc::sync_channel(config.queue_capacity);
        let shared = Arc::new(Shared::default());
        let thread_shared = shared.clone();
        let thread = std::thread::Builder::new()
            .name("amp-inference".into())
            .spawn(move || inference::run(&network, device, &config, &receiver, &thread_shared))?;
        Ok(Self {
            queue,
            shared,
            config,
            thread: std::sync::Mutex::new(Some(thread)),
        })
    }

    /// Queues a job, or refuses it at once.
    pub fn submit(&self, job: Job) -> Result<(), ServeError> {
        if self.shared.closing.load(Ordering::SeqCst) {
            return Err(ServeError::Unavailable("the server is shutting down"));
        }
        self.shared.queued.fetch_add(1, Ordering::SeqCst);
        match self.queue.try_send(job) {
            Ok(()) => {
                observability::queue_size(self.shared.queued.load(Ordering::SeqCst));
                Ok(())
            }
            Err(error) => {
                self.shared.queued.fetch_sub(1, Ordering::SeqCst);
                Err(match error {
                    TrySendError::Full(_) => ServeError::QueueFull {
                        capacity: self.config.queue_capacity,
                        retry_after_s: self.config.retry_after_s,
                    },
                    TrySendError::Disconnected(_) => {
                        ServeError::Unavailable("the inference thread has stopped")
                    }
                })
            }
        }
    }

    /// Refuses new work from now on; what is queued or active still completes.
    pub fn close(&self) {
        self.shared.closing.store(true, Ordering::SeqCst);
    }

    /// Waits (blocking) until the inference thread has finished everything it held.
    pub fn join(&self) {
        let thread = self.thread.lock().ok().and_then(|mut t| t.take());
        if let Some(thread) = thread {
            let _ = thread.join();
        }
    }
}
