//! What a load run measured: per-request timings gathered as they finish, summarised into
//! percentiles, throughput, goodput and errors by code.

use std::{collections::BTreeMap, time::Duration};

use serde::Serialize;

/// How one request went.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Outcome {
    /// The final prediction arrived.
    Ok {
        /// Until the first step.
        first_step: Duration,
        /// Between consecutive steps.
        inter_step: Vec<Duration>,
        /// Until the prediction.
        latency: Duration,
    },
    /// The call failed with this code (its gRPC name; `client` for local failures), `after`
    /// it was sent. `accepted`: the server had opened the stream first, so it had queued the
    /// request; such a failure is a lost request.
    Failed {
        code: String,
        accepted: bool,
        after: Duration,
    },
    /// The load generator dropped the stream on purpose after some steps (`--disconnect`).
    Disconnected,
}

/// Percentiles of one timing, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub(crate) struct Percentiles {
    pub(crate) p50: f64,
    pub(crate) p90: f64,
    pub(crate) p99: f64,
    pub(crate) mean: f64,
    pub(crate) count: usize,
}

impl Percentiles {
    /// Nearest-rank percentiles of `samples` (all zero when there are none).
    pub(crate) fn of(samples: &[Duration]) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        let mut ms: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e3).collect();
        ms.sort_by(f64::total_cmp);
        let rank = |q: f64| ms[((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
        Self {
            p50: rank(0.50),
            p90: rank(0.90),
            p99: rank(0.99),
            mean: ms.iter().sum::<f64>() / ms.len() as f64,
            count: ms.len(),
        }
    }
}

/// The summary `amp load` prints (and writes as JSON).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct Report {
    /// `open` (Poisson arrivals at `rate`) or `closed` (`concurrency` callers).
    pub(crate) mode: String,
    pub(crate) rate: Option<f64>,
    pub(crate) concurrency: Option<usize>,
    /// Closed loop: the rate each caller ticks at at most (`--tick-hz`).
    pub(crate) tick_hz: Option<f64>,
    /// From the first request to the last answer.
    pub(crate) elapsed_s: f64,
    pub(crate) sent: usize,
    /// Requests the server queued (it opened their streams).
    pub(crate) accepted: usize,
    pub(crate) ok: usize,
    pub(crate) failed: usize,
    /// Accepted requests that ended without their prediction (not dropped on purpose).
    pub(crate) lost: usize,
    /// Streams the load generator dropped mid-way (`--disconnect`).
    pub(crate) disconnected: usize,
    pub(crate) errors: BTreeMap<String, usize>,
    /// Completed predictions per second.
    pub(crate) throughput_rps: f64,
    /// Predictions per second that finished within `latency_target_ms`.
    pub(crate) goodput_rps: f64,
    pub(crate) latency_target_ms: f64,
    pub(crate) first_step_ms: Percentiles,
    pub(crate) inter_step_ms: Percentiles,
    pub(crate) latency_ms: Percentiles,
    /// Time to a refusal (a failure before the server accepted the request): how fast a
    /// full server says no.
    pub(crate) refused_ms: Percentiles,
}

/// The settings a report is made under.
#[derive(Clone, Debug)]
pub(crate) struct Shape {
    pub(crate) mode: &'static str,
    pub(crate) rate: Option<f64>,
    pub(crate) concurrency: Option<usize>,
    pub(crate) tick_hz: Option<f64>,
    pub(crate) latency_target: Duration,
}

impl Shape {
    /// Poisson arrivals at `rate` requests per second.
    pub(crate) fn open(rate: f64, latency_target: Duration) -> Self {
        Self {
            mode: "open",
            rate: Some(rate),
            concurrency: None,
            tick_hz: None,
            latency_target,
        }
    }

    /// `callers` callers, each waiting for its answer.
    pub(crate) fn closed(callers: usize, latency_target: Duration) -> Self {
        Self {
            mode: "closed",
            rate: None,
            concurrency: Some(callers),
            tick_hz: None,
            latency_target,
        }
    }

    /// The same callers, each ticking at `hz` at most.
    pub(crate) fn ticking(self, hz: Option<f64>) -> Self {
        Self {
            tick_hz: hz,
            ..self
        }
    }
}

impl Report {
    /// Summarises `outcomes` of a run that took `elapsed`.
    pub(crate) fn new(shape: &Shape, outcomes: &[Outcome], elapsed: Duration) -> Self {
        let mut errors = BTreeMap::new();
        let (mut first, mut inter, mut latency) = (Vec::new(), Vec::new(), Vec::new());
        let (mut refused, mut lost, mut disconnected) = (Vec::new(), 0, 0);
        for outcome in outcomes {
            match outcome {
                Outcome::Ok {
                    first_step,
                    inter_step,
                    latency: l,
                } => {
                    first.push(*first_step);
                    inter.extend_from_slice(inter_step);
                    latency.push(*l);
                }
                Outcome::Failed {
                    code,
                    accepted,
                    after,
                } => {
                    *errors.entry(code.clone()).or_insert(0) += 1;
                    if *accepted {
                        lost += 1;
                    } else {
                        refused.push(*after);
                    }
                }
                Outcome::Disconnected => disconnected += 1,
            }
        }
        let seconds = elapsed.as_secs_f64().max(1e-9);
        let good = latency
            .iter()
            .filter(|l| **l <= shape.latency_target)
            .count();
        Self {
            mode: shape.mode.to_owned(),
            rate: shape.rate,
            concurrency: shape.concurrency,
            tick_hz: shape.tick_hz,
            elapsed_s: elapsed.as_secs_f64(),
            sent: outcomes.len(),
            accepted: outcomes.len() - refused.len(),
            ok: latency.len(),
            failed: outcomes.len() - latency.len() - disconnected,
            lost,
            disconnected,
            errors,
            throughput_rps: latency.len() as f64 / seconds,
            goodput_rps: good as f64 / seconds,
            latency_target_ms: shape.latency_target.as_secs_f64() * 1e3,
            first_step_ms: Percentiles::of(&first),
            inter_step_ms: Percentiles::of(&inter),
            latency_ms: Percentiles::of(&latency),
            refused_ms: Percentiles::of(&refused),
        }
    }

    /// The report for people.
    pub(crate) fn text(&self) -> String {
        let load = match (self.rate, self.concurrency, self.tick_hz) {
            (Some(rate), ..) => format!("open loop at {rate:.2} req/s"),
            (_, Some(n), Some(hz)) => format!("closed loop, {n} callers ticking at {hz} Hz"),
            (_, Some(n), None) => format!("closed loop, {n} callers"),
            _ => self.mode.clone(),
        };
        let row = |name: &str, p: &Percentiles| {
            format!(
                "  {name:<12} p50 {:>9.1}  p90 {:>9.1}  p99 {:>9.1}  mean {:>9.1} ms ({} samples)\n",
                p.p50, p.p90, p.p99, p.mean, p.count
            )
        };
        let mut out = format!(
            "{load}: {} sent, {} accepted, {} ok, {} failed, {} lost, {} disconnected in {:.1} s\n  throughput {:.2} req/s, goodput {:.2} req/s (within {:.0} ms)\n",
            self.sent,
            self.accepted,
            self.ok,
            self.failed,
            self.lost,
            self.disconnected,
            self.elapsed_s,
            self.throughput_rps,
            self.goodput_rps,
            self.latency_target_ms
        );
        out += &row("first step", &self.first_step_ms);
        out += &row("inter-step", &self.inter_step_ms);
        out += &row("end to end", &self.latency_ms);
        if self.refused_ms.count > 0 {
            out += &row("refusal", &self.refused_ms);
        }
        for (code, count) in &self.errors {
            out += &format!("  error {code}: {count}\n");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn refused(after: u64) -> Outcome {
        Outcome::Failed {
            code: "ResourceExhausted".into(),
            accepted: false,
            after: ms(after),
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let samples: Vec<Duration> = (1..=100).map(ms).collect();
        let p = Percentiles::of(&samples);
        assert_eq!((p.p50, p.p90, p.p99, p.count), (50.0, 90.0, 99.0, 100));
        assert!((p.mean - 50.5).abs() < 1e-9);
        assert_eq!(Percentiles::of(&[]).count, 0);
    }

    #[test]
    fn counts_add_up_and_goodput_respects_the_target() {
        let ok = |l| Outcome::Ok {
            first_step: ms(10),
            inter_step: vec![ms(5), ms(7)],
            latency: ms(l),
        };
        let outcomes = vec![
            ok(100),
            ok(300),
            refused(2),
            ok(900),
            refused(4),
            Outcome::Disconnected,
            Outcome::Failed {
                code: "Unavailable".into(),
                accepted: true,
                after: ms(50),
            },
        ];
        let shape = Shape::open(2.0, ms(500));
        let report = Report::new(&shape, &outcomes, Duration::from_secs(2));
        assert_eq!((report.sent, report.ok, report.failed), (7, 3, 3));
        assert_eq!(
            (report.accepted, report.lost, report.disconnected),
            (5, 1, 1)
        );
        assert_eq!((report.refused_ms.count, report.refused_ms.p99), (2, 4.0));
        assert_eq!(report.errors["ResourceExhausted"], 2);
        assert!((report.throughput_rps - 1.5).abs() < 1e-9);
        assert!((report.goodput_rps - 1.0).abs() < 1e-9);
        assert_eq!(report.inter_step_ms.count, 6);
        assert!(report.text().contains("error ResourceExhausted: 2"));
    }
}
