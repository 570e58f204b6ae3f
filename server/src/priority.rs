//! CPU priorities. The threads that compute (the model's rayon pool, the inference thread,
//! the request decoders) run niced below the async workers, so that on a machine whose cores
//! the model keeps busy the workers still get a core at once: health probes, refusals and
//! each streamed step are answered in milliseconds rather than after a scheduler time slice
//! or three. Linux keeps a nice value per thread, so this touches no other thread.

use std::cell::Cell;

/// Lowers the calling thread to `nice` (0 leaves it as it is). Raising one's own nice value
/// needs no privilege; where it fails anyway (a sandbox forbids it) the thread keeps its
/// priority, which costs latency, not correctness, so the failure is logged once per thread.
pub fn lower_this_thread(nice: i32) {
    thread_local! {
        static DONE: Cell<bool> = const { Cell::new(false) };
    }
    if nice == 0 || DONE.get() {
        return;
    }
    DONE.set(true);
    let thread = rustix::thread::gettid();
    if let Err(error) = rustix::process::setpriority_process(Some(thread), nice) {
        tracing::warn!(%error, nice, "could not lower this thread's CPU priority");
    }
}

/// Makes every thread of rayon's global pool (where the model's kernels run) lower itself to
/// `nice` as it starts. The pool is built once per process; when something built it before
/// (a test process starting several servers), it stays as it was.
pub fn lower_compute_pool(nice: i32) {
    let built = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("amp-compute-{i}"))
        .start_handler(move |_| lower_this_thread(nice))
        .build_global();
    if let Err(error) = built {
        tracing::debug!(%error, "rayon's global pool was already built");
    }
}
