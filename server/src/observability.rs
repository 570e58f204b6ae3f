//! Prometheus metrics and logs.
//!
//! Metric names (all prefixed `amp_`): `queue_size`, `active_scenes`, `active_sequences`
//! (gauges); `batch_scenes` (scenes per batched engine call, by `phase`), `step_seconds` (by
//! `phase`: prefill, decode), `time_to_first_step_seconds`, `inter_step_seconds`,
//! `request_seconds` (by `outcome`) (histograms); `requests_total` (prediction calls, by
//! `protocol` and `outcome`: ok, invalid, queue_full, deadline, cancelled, unknown_map,
//! internal, unavailable; each call counted exactly once), `map_cache_total` (by `result`: hit,
//! miss), `map_tokens_total` (map tokens prefilled, by `result`: cached, encoded: the engine's map
//! token cache), `unauthenticated_total` (calls refused for want of a valid token) (counters).
//! Sessions: `sessions_active`, `session_cache_bytes` (what the open sessions hold against
//! their memory budget: engine states and shares of inline maps) (gauges), `session_tick_seconds` (by
//! `decoded`: whether the tick ran the model) (histogram), `session_ticks_total` (by
//! `outcome`: ok or the error's), `session_evictions_total` (by `reason`: closed, idle,
//! failed, drained) (counters). The allocator: `allocator_allocated_bytes` (what the server's
//! objects hold), `allocator_resident_bytes` (the pages jemalloc keeps resident for them),
//! `allocator_retained_bytes` (address space kept, not resident) (gauges, read at each scrape).

use std::{
    io::IsTerminal,
    sync::OnceLock,
    time::{Duration, Instant},
};

use metrics::{counter, gauge, histogram};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use crate::config::LogFormat;

static RECORDER: OnceLock<Option<PrometheusHandle>> = OnceLock::new();

/// Installs the process's metrics recorder (once; later calls share it) and returns the
/// handle that renders `/metrics`.
pub(crate) fn metrics_handle() -> Option<PrometheusHandle> {
    RECORDER
        .get_or_init(|| {
            let seconds = [
                0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
            ];
            let scenes = [1.0, 2.0, 4.0, 8.0, 12.0, 16.0, 24.0, 32.0, 64.0];
            PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), &seconds)
                .and_then(|b| {
                    b.set_buckets_for_metric(Matcher::Full("amp_batch_scenes".into()), &scenes)
                })
                .and_then(|b| b.install_recorder())
                .map_err(|e| eprintln!("amp-server: metrics disabled: {e}"))
                .ok()
        })
        .clone()
}

/// Sets up logging: human-readable or one JSON object per line; `RUST_LOG` filters.
pub fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colours only on a terminal: in a file or a log collector the codes are noise.
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().with_current_span(true).try_init(),
    };
}

/// jemalloc's figures (the server binary's allocator, `amp-allocator`), so that RSS above a fresh
/// server's can be told apart: live objects (a cache, a leak) or pages not yet given back. A
/// program that links this library with another allocator reads jemalloc's own few bytes.
pub(crate) fn allocator() {
    use tikv_jemalloc_ctl::{epoch, stats};
    // The statistics are a snapshot taken when the epoch advances.
    if epoch::advance().is_err() {
        return;
    }
    for (name, read) in [
        (
            "amp_allocator_allocated_bytes",
            stats::allocated::read as fn() -> _,
        ),
        ("amp_allocator_resident_bytes", stats::resident::read),
        ("amp_allocator_retained_bytes", stats::retained::read),
    ] {
        if let Ok(bytes) = read() {
            gauge!(name).set(bytes as f64);
        }
    }
}

pub(crate) fn queue_size(queued: usize) {
    gauge!("amp_queue_size").set(queued as f64);
}

pub(crate) fn sessions(open: usize, cache_bytes: usize) {
    gauge!("amp_sessions_active").set(open as f64);
    gauge!("amp_session_cache_bytes").set(cache_bytes as f64);
}

/// A session tick answered (`decoded`: it ran the model), or refused with `error`'s outcome.
pub(crate) fn session_tick(started: Instant, decoded: Result<bool, &'static str>) {
    match decoded {
        Ok(decoded) => {
            let decoded = if decoded { "true" } else { "false" };
            histogram!("amp_session_tick_seconds", "decoded" => decoded)
                .record(started.elapsed().as_secs_f64());
            counter!("amp_session_ticks_total", "outcome" => "ok").increment(1);
        }
        Err(outcome) => counter!("amp_session_ticks_total", "outcome" => outcome).increment(1),
    }
}

pub(crate) fn session_evicted(reason: &'static str, sessions: usize) {
    counter!("amp_session_evictions_total", "reason" => reason).increment(sessions as u64);
}

pub(crate) fn active(scenes: usize, sequences: usize) {
    gauge!("amp_active_scenes").set(scenes as f64);
    gauge!("amp_active_sequences").set(sequences as f64);
}

pub(crate) fn step_duration(phase: &'static str, started: Instant, scenes: usize) {
    histogram!("amp_step_seconds", "phase" => phase).record(started.elapsed().as_secs_f64());
    histogram!("amp_batch_scenes", "phase" => phase).record(scenes as f64);
}

pub(crate) fn first_step(received: Instant, now: Instant) {
    histogram!("amp_time_to_first_step_seconds").record(now.duration_since(received).as_secs_f64());
}

/// How often histogram samples are folded into their buckets.
const UPKEEP_INTERVAL: Duration = Duration::from_secs(5);

/// Folds recorded histogram samples into their buckets every few seconds until `stopped`.
/// The recorder keeps each sample until a scrape or an upkeep drains it, so a server nobody
/// scraped (run locally, or an admin port Prometheus does not reach) would grow by every step
/// it timed (deploy/README.md, "Reliability", has the soak that found it).
pub(crate) async fn upkeep(handle: PrometheusHandle, stopped: impl Future<Output = ()>) {
    let mut tick = tokio::time::interval(UPKEEP_INTERVAL);
    tokio::pin!(stopped);
    loop {
        tokio::select! {
            _ = tick.tick() => handle.run_upkeep(),
            () = &mut stopped => return,
        }
    }
}

pub(crate) fn inter_step(previous: Instant, now: Instant) {
    histogram!("amp_inter_step_seconds").record(now.duration_since(previous).as_secs_f64());
}

/// A rollout call queued: its rollouts, and its sequences (rollouts x simulated agents).
pub(crate) fn rollout_queued(rollouts: usize, sequences: usize) {
    counter!("amp_rollouts_total").increment(rollouts as u64);
    histogram!("amp_rollout_sequences").record(sequences as f64);
}

pub(crate) fn request_finished(outcome: &'static str, received: Instant) {
    histogram!("amp_request_seconds", "outcome" => outcome)
        .record(received.elapsed().as_secs_f64());
}

/// The front end a prediction request came through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Protocol {
    /// gRPC.
    Grpc,
    /// HTTP.
    Http,
}

impl Protocol {
    /// Its `protocol` label.
    pub(crate) fn label(self) -> &'static str {
        match self {
            Self::Grpc => "grpc",
            Self::Http => "http",
        }
    }
}

/// A prediction request's one count in `amp_requests_total`: by [`Self::finish`], or as
/// `cancelled` when it is dropped unfinished (the client went away mid-stream).
#[derive(Debug)]
pub(crate) struct RequestOutcome {
    protocol: Protocol,
    counted: bool,
}

impl RequestOutcome {
    pub(crate) fn new(protocol: Protocol) -> Self {
        Self {
            protocol,
            counted: false,
        }
    }

    /// One that counts nothing (a placeholder until a call's own outcome replaces it).
    pub(crate) fn uncounted() -> Self {
        Self {
            protocol: Protocol::Grpc,
            counted: true,
        }
    }

    /// Counts the request with `outcome`; later calls and the drop count nothing.
    pub(crate) fn finish(&mut self, outcome: &'static str) {
        if !self.counted {
            self.counted = true;
            request(self.protocol, outcome);
        }
    }
}

impl Drop for RequestOutcome {
    fn drop(&mut self) {
        self.finish("cancelled");
    }
}

/// Counts a prediction request that ended with `outcome`.
pub(crate) fn request(protocol: Protocol, outcome: &'static str) {
    counter!("amp_requests_total", "protocol" => protocol.label(), "outcome" => outcome)
        .increment(1);
}

pub(crate) fn unauthenticated() {
    counter!("amp_unauthenticated_total").increment(1);
}

/// Counts map tokens prefilled: found in the engine's map token cache, or encoded.
pub(crate) fn map_tokens(cached: u64, encoded: u64) {
    counter!("amp_map_tokens_total", "result" => "cached").increment(cached);
    counter!("amp_map_tokens_total", "result" => "encoded").increment(encoded);
}

pub(crate) fn map_cache(hit: bool) {
    counter!("amp_map_cache_total", "result" => if hit { "hit" } else { "miss" }).increment(1);
}
