//! Driving the load: open-loop Poisson arrivals (requests start on a clock whatever the
//! server does, so queueing shows up as latency) or closed-loop callers (each waits for its
//! answer before the next, so the server sets the pace; ticking callers also wait for their
//! next period, as simulators do), with a progress line while it runs.

use std::{
    io::IsTerminal,
    sync::{
        Arc, Mutex,
        atomic::{AtomicUsize, Ordering},
    },
    time::{Duration, Instant},
};

use amp_client::{Client, ClientError, EncodedRequest, EncodedRollout, RolloutEvent, StreamEvent};
use amp_proto::amp::v1 as api;
use amp_scene::MAX_HORIZON_TOKENS;
use amp_support::seeded::{Uniform, mix};
use futures::{StreamExt, stream::BoxStream};
use tokio::task::JoinSet;

use super::report::Outcome;

/// When a run stops sending.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Stop {
    After(Duration),
    Requests(usize),
}

impl Stop {
    /// Whether a request sent at `at`, after `sent` others, would be past the stop.
    fn reached(self, started: Instant, at: Instant, sent: usize) -> bool {
        match self {
            Self::After(duration) => at.duration_since(started) >= duration,
            Self::Requests(count) => sent >= count,
        }
    }
}

/// What a run does to requests besides sending them: the faults a reliability run injects.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Faults {
    /// Fraction of requests whose stream is dropped after a random number of its steps
    /// (none to all but the last), as a simulator that quits or crashes does.
    pub(crate) disconnect: f64,
    /// Seed of which requests are dropped and after how many steps.
    pub(crate) seed: u64,
    /// Times a request whose stream broke (server gone, connection cut) is sent again, to
    /// the next server: `--retries`.
    pub(crate) resends: u32,
}

/// One call a run sends, encoded once: a prediction or a closed-loop rollout.
#[derive(Clone, Debug)]
pub(crate) enum Call {
    Predict(EncodedRequest),
    Rollout(EncodedRollout),
}

impl Call {
    /// A prediction call.
    pub(crate) fn predict(request: &api::PredictRequest) -> (Self, usize) {
        let steps = request.options.as_ref().and_then(|o| o.horizon_tokens);
        (Self::Predict(EncodedRequest::new(request)), horizon(steps))
    }

    /// A rollout call.
    pub(crate) fn rollout(request: &api::RolloutRequest) -> (Self, usize) {
        let steps = request.options.as_ref().and_then(|o| o.horizon_tokens);
        (Self::Rollout(EncodedRollout::new(request)), horizon(steps))
    }

    /// Opens the call's stream: each item says whether it is the final answer.
    async fn open(
        &self,
        client: &Client,
    ) -> Result<BoxStream<'static, Result<bool, ClientError>>, ClientError> {
        Ok(match self {
            Self::Predict(request) => client
                .predict_stream_encoded(request)
                .await?
                .map(|e| e.map(|e| matches!(e, StreamEvent::Prediction(_))))
                .boxed(),
            Self::Rollout(request) => client
                .rollout_stream_encoded(request)
                .await?
                .map(|e| e.map(|e| matches!(e, RolloutEvent::Result(_))))
                .boxed(),
        })
    }
}

/// Tokens a call decodes: its own horizon, or the whole one.
fn horizon(tokens: Option<u32>) -> usize {
    tokens.map_or(MAX_HORIZON_TOKENS, |t| t as usize)
}

/// What every run shares: the client, the calls (taken in turn, with their numbers of
/// steps), and the finished outcomes.
#[derive(Clone, Debug)]
pub(crate) struct Load {
    client: Client,
    faults: Faults,
    requests: Arc<Vec<(Call, usize)>>,
    outcomes: Arc<Mutex<Vec<Outcome>>>,
    /// Requests claimed: sent, or waiting for their send time.
    claimed: Arc<AtomicUsize>,
}

impl Load {
    pub(crate) fn new(client: Client, requests: Vec<(Call, usize)>, faults: Faults) -> Self {
        Self {
            client,
            faults,
            requests: Arc::new(requests),
            outcomes: Arc::default(),
            claimed: Arc::default(),
        }
    }

    /// Claims the next request number for a request to be sent `at`, or `None` once `stop` is
    /// reached by then. Claiming before waiting for `at` ends a run with its last answer, not a
    /// gap or a period after it.
    fn claim(&self, stop: Stop, started: Instant, at: Instant) -> Option<usize> {
        let n = self.claimed.fetch_add(1, Ordering::SeqCst);
        if stop.reached(started, at, n) {
            self.claimed.fetch_sub(1, Ordering::SeqCst);
            return None;
        }
        Some(n)
    }

    /// Streams request `n` and records how it went.
    async fn one(&self, n: usize) {
        let (request, steps) = &self.requests[n % self.requests.len()];
        let mut draw = Uniform::new(mix(self.faults.seed ^ n as u64));
        let drop_after = (draw.next_f64() < self.faults.disconnect)
            .then(|| (draw.next_f64() * *steps as f64) as usize);
        let start = Instant::now();
        let mut resends = 0;
        let outcome = loop {
            match streamed(&self.client, request, drop_after, start).await {
                Attempt::Broken(_) if resends < self.faults.resends => resends += 1,
                Attempt::Broken(outcome) | Attempt::Finished(outcome) => break outcome,
            }
        };
        self.outcomes
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .push(outcome);
    }

    fn done(&self) -> usize {
        self.outcomes
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .len()
    }

    /// Open loop: exponential gaps of mean `1 / rate`, seeded. Returns the outcomes and the
    /// time from the first request to the last answer.
    pub(crate) async fn open(&self, rate: f64, stop: Stop, seed: u64) -> (Vec<Outcome>, Duration) {
        let started = Instant::now();
        let progress = self.progress(started);
        let mut uniform = Uniform::new(seed);
        let mut tasks = JoinSet::new();
        let mut at = Duration::ZERO;
        while let Some(n) = self.claim(stop, started, started + at) {
            tokio::time::sleep_until((started + at).into()).await;
            let load = self.clone();
            tasks.spawn(async move { load.one(n).await });
            at += Duration::from_secs_f64(-(1.0 - uniform.next_f64()).ln() / rate);
        }
        while tasks.join_next().await.is_some() {}
        progress.abort();
        self.finish(started)
    }

    /// Closed loop: `callers` tasks, each sending its next request when the last is answered
    /// and, with a `period`, not before its previous one was sent a period ago (the first
    /// ticks spread evenly over one period).
    pub(crate) async fn closed(
        &self,
        callers: usize,
        period: Option<Duration>,
        stop: Stop,
    ) -> (Vec<Outcome>, Duration) {
        let started = Instant::now();
        let progress = self.progress(started);
        let mut tasks = JoinSet::new();
        let callers = callers.max(1);
        for caller in 0..callers {
            let load = self.clone();
            tasks.spawn(async move {
                let mut next = started;
                if let Some(period) = period {
                    next += period.mul_f64(caller as f64 / callers as f64);
                }
                while let Some(n) = load.claim(stop, started, next) {
                    if let Some(period) = period {
                        tokio::time::sleep_until(next.into()).await;
                        next += period;
                    }
                    load.one(n).await;
                    // A late answer starts the next tick at once (unpaced: always).
                    next = next.max(Instant::now());
                }
            });
        }
        while tasks.join_next().await.is_some() {}
        progress.abort();
        self.finish(started)
    }

    fn finish(&self, started: Instant) -> (Vec<Outcome>, Duration) {
        let elapsed = started.elapsed();
        let outcomes = std::mem::take(
            &mut *self
                .outcomes
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        );
        self.claimed.store(0, Ordering::SeqCst);
        if std::io::stderr().is_terminal() {
            eprintln!();
        }
        (outcomes, elapsed)
    }

    /// A line on stderr once a second: elapsed, requests claimed (sent or due), answered, and
    /// the difference (rewritten in place on a terminal, one line every 5 s otherwise).
    fn progress(&self, started: Instant) -> tokio::task::JoinHandle<()> {
        let load = self.clone();
        let terminal = std::io::stderr().is_terminal();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            let mut count = 0u64;
            loop {
                tick.tick().await;
                count += 1;
                let claimed = load.claimed.load(Ordering::SeqCst);
                let done = load.done();
                let line = format!(
                    "{:6.1} s  claimed {claimed:5}  answered {done:5}  unanswered {:3}",
                    started.elapsed().as_secs_f64(),
                    claimed.saturating_sub(done)
                );
                if terminal {
                    eprint!("\r{line}");
                } else if count.is_multiple_of(5) {
                    eprintln!("{line}");
                }
            }
        })
    }
}

/// How one attempt at a request ended.
enum Attempt {
    /// With an answer, a refusal or a deliberate drop.
    Finished(Outcome),
    /// The stream broke after the server accepted it, in a way that sending the request
    /// again may mend (the server went away): the outcome if it is not sent again.
    Broken(Outcome),
}

/// One streamed call, timed from `start`: first step, gaps between steps, the answer;
/// dropped after `drop_after` steps when that is set.
async fn streamed(
    client: &Client,
    request: &Call,
    drop_after: Option<usize>,
    start: Instant,
) -> Attempt {
    let failed = |error: ClientError, accepted: bool| {
        let outcome = Outcome::Failed {
            code: error
                .code()
                .map_or_else(|| "client".to_owned(), |c| format!("{c:?}")),
            accepted,
            after: start.elapsed(),
        };
        if accepted && error.is_transient() {
            Attempt::Broken(outcome)
        } else {
            Attempt::Finished(outcome)
        }
    };
    let mut stream = match request.open(client).await {
        Ok(stream) => stream,
        Err(error) => return failed(error, false),
    };
    let (mut first_step, mut last, mut inter_step) = (None, None::<Instant>, Vec::new());
    loop {
        if drop_after == Some(inter_step.len() + usize::from(first_step.is_some())) {
            return Attempt::Finished(Outcome::Disconnected);
        }
        let Some(event) = stream.next().await else {
            break;
        };
        match event {
            Ok(false) => {
                let now = Instant::now();
                first_step.get_or_insert(now - start);
                if let Some(previous) = last {
                    inter_step.push(now - previous);
                }
                last = Some(now);
            }
            Ok(true) => {
                let latency = start.elapsed();
                return Attempt::Finished(Outcome::Ok {
                    first_step: first_step.unwrap_or(latency),
                    inter_step,
                    latency,
                });
            }
            Err(error) => return failed(error, true),
        }
    }
    Attempt::Broken(Outcome::Failed {
        code: "client".to_owned(),
        accepted: true,
        after: start.elapsed(),
    })
}
