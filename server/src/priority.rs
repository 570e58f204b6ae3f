//! CPU priorities. The threads that compute (the model's rayon pool, the inference thread,
//! the request decoders) run below the async workers, so that on a machine whose cores the
//! model keeps busy the workers still get a core at once: health probes, refusals and each
//! streamed step are answered in milliseconds rather than after a scheduler time slice or
//! three. Linux keeps a nice value and a policy per thread, so this touches no other thread.

use std::cell::Cell;

use thread_priority::{
    NormalThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// How far the computing threads stand back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ComputePriority {
    /// A nice value, 0 to 19 (0 leaves them as they are). The kernel weighs a nice-10 thread
    /// at a tenth of a nice-0 one, but a woken async worker may still wait for the running
    /// computing thread's slice to end (milliseconds on EEVDF).
    Nice(i32),
    /// `SCHED_IDLE`: they run only when no other thread of their scheduling group (the
    /// container's cgroup, or the whole machine outside one) wants the core, and a woken
    /// async worker takes the core from them at once. Outside a container any other busy
    /// process starves the model, hence not the default.
    Idle,
}

impl ComputePriority {
    /// Applies this priority to the calling thread, once per thread. Standing back needs no
    /// privilege; where it fails anyway (a sandbox forbids it) the thread keeps its priority,
    /// which costs latency, not correctness, so the failure is logged once per thread.
    pub fn apply_to_this_thread(self) {
        thread_local! {
            static DONE: Cell<bool> = const { Cell::new(false) };
        }
        if self == Self::Nice(0) || DONE.get() {
            return;
        }
        DONE.set(true);
        let applied = match self {
            Self::Nice(nice) => {
                rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice)
                    .map_err(|e| e.to_string())
            }
            Self::Idle => set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Min,
                ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
            )
            .map_err(|e| format!("{e:?}")),
        };
        if let Err(error) = applied {
            tracing::warn!(%error, priority = ?self, "could not lower this thread's CPU priority");
        }
    }
}

/// Makes every thread of rayon's global pool (where the model's kernels run) take `priority`
/// as it starts. The pool is built once per process; when something built it before (a test
/// process starting several servers), it stays as it was.
pub(crate) fn lower_compute_pool(priority: ComputePriority) {
    let built = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("amp-compute-{i}"))
        .start_handler(move |_| priority.apply_to_this_thread())
        .build_global();
    if let Err(error) = built {
        tracing::debug!(%error, "rayon's global pool was already built");
    }
}
