//! `amp load`: load tests against a running server over scenes from a TFRecord file.
//!
//! - [`drive`]: open-loop Poisson arrivals or closed-loop callers, with a progress line.
//! - [`report`]: per-request outcomes summarised (percentiles, throughput, goodput, errors).
//! - [`sweep`]: saturation, then open-loop rates as fractions of it: a table and a plot.

mod drive;
pub(crate) mod report;
mod sweep;

use std::{path::PathBuf, time::Duration};

use amp_client::{Client, request_from_scenario, rollout_from_scenario};
use amp_proto::amp::v1 as api;
use amp_womd::{pb, read_scenarios};
use anyhow::{Context, bail};

use crate::out::{out, outln};
use drive::{Call, Faults, Load, Stop};
use report::{Report, Shape};

#[derive(Debug, clap::Args)]
pub(crate) struct LoadArgs {
    /// Scenes to send (WOMD Scenario TFRecord), taken in turn.
    #[arg(long)]
    scenarios: PathBuf,
    /// Use every N-th scenario of the file only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// Open loop: Poisson arrivals at this many requests per second.
    #[arg(long, conflicts_with = "concurrency")]
    rate: Option<f64>,
    /// Closed loop: this many callers, each waiting for its answer (the default: 1).
    #[arg(long)]
    concurrency: Option<usize>,
    /// Simulators: each of the --concurrency callers sends at most this many requests per
    /// second, as a simulator ticking at this rate does: after an answer it waits out the rest
    /// of its period (a late answer starts the next tick at once). The callers' first ticks
    /// are spread evenly over one period, as independent simulators' are.
    #[arg(long, conflicts_with_all = ["rate", "sweep"])]
    tick_hz: Option<f64>,
    /// How long to send, seconds (the default: 10, unless --requests is given).
    #[arg(long, conflicts_with = "requests")]
    duration: Option<f64>,
    /// How many requests to send.
    #[arg(long)]
    requests: Option<usize>,
    /// Goodput counts predictions finished within this many milliseconds.
    #[arg(long, default_value_t = 2_000.0)]
    latency_target_ms: f64,
    /// Seed of the Poisson arrivals and of --disconnect's choices.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Sweep instead: find saturation with --concurrency callers (default 32), then run open
    /// loop at these fractions of it; writes sweep.csv, sweep.md and sweep.svg to --out.
    #[arg(long, value_delimiter = ',', requires = "out")]
    sweep: Option<Vec<f64>>,
    /// Where the sweep writes its table and plot.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Future tokens each request decodes (0.5 s each), 1 to 16; the server's default when
    /// absent. A simulator's tick asks for a few (4: 2 s).
    #[arg(long)]
    horizon_tokens: Option<u32>,
    /// Focal agents per request: the first N of each scenario's tracks to predict (all of them
    /// when absent, and when a scenario has fewer). A simulator's tick has 1 to 4.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    focal: Option<u32>,
    /// Goal modes decoded per focal agent; the server's default when absent.
    #[arg(long)]
    decode_modes: Option<u32>,
    /// Send closed-loop rollout calls (`RolloutStream`) instead, this many rollouts each, of
    /// every agent of the scene the model drives; the step times are then the rollouts'.
    #[arg(long, conflicts_with_all = ["focal", "decode_modes"])]
    rollouts: Option<u32>,
    /// Fraction of requests (0 to 1) whose stream is dropped after a random number of its
    /// steps, chosen by --seed: a reliability run's client disconnects.
    #[arg(long, default_value_t = 0.0)]
    disconnect: f64,
}

impl LoadArgs {
    fn stop(&self) -> anyhow::Result<Stop> {
        match (self.duration, self.requests) {
            (_, Some(0)) => bail!("--requests must be at least 1"),
            (_, Some(n)) => Ok(Stop::Requests(n)),
            (Some(s), _) if !(s.is_finite() && s > 0.0) => {
                bail!("--duration must be a positive number of seconds, got {s}")
            }
            (Some(s), _) => Ok(Stop::After(Duration::from_secs_f64(s))),
            (None, None) => Ok(Stop::After(Duration::from_secs(10))),
        }
    }

    /// The options every request carries; `None` (the server's defaults) when none is set.
    fn options(&self) -> Option<api::PredictOptions> {
        (self.horizon_tokens.is_some() || self.decode_modes.is_some()).then(|| {
            api::PredictOptions {
                horizon_tokens: self.horizon_tokens,
                decode_modes: self.decode_modes,
                ..Default::default()
            }
        })
    }

    /// The call for one scenario: a prediction, its focal agents cut to `--focal`, or with
    /// `--rollouts` a rollout of every agent the model drives (seed 0).
    fn request(&self, scenario: &pb::Scenario) -> anyhow::Result<(Call, usize)> {
        if let Some(rollouts) = self.rollouts {
            let options = api::RolloutOptions {
                rollouts: Some(rollouts),
                horizon_tokens: self.horizon_tokens,
                ..Default::default()
            };
            return Ok(Call::rollout(&rollout_from_scenario(
                scenario,
                Some(options),
            )?));
        }
        let mut request = request_from_scenario(scenario, self.options())?;
        if let (Some(focal), Some(scene)) = (self.focal, request.scene.as_mut()) {
            scene
                .focal_agent_ids
                .truncate(usize::try_from(focal).unwrap_or(usize::MAX));
        }
        Ok(Call::predict(&request))
    }

    fn latency_target(&self) -> anyhow::Result<Duration> {
        let ms = self.latency_target_ms;
        if !(ms.is_finite() && ms > 0.0) {
            bail!("--latency-target-ms must be positive, got {ms}");
        }
        Ok(Duration::from_secs_f64(ms / 1e3))
    }
}

/// Runs the load; a stream that breaks in transit is sent again up to `retries` times.
pub(crate) async fn run(client: &Client, args: &LoadArgs, retries: u32) -> anyhow::Result<()> {
    let stop = args.stop()?;
    if !(0.0..=1.0).contains(&args.disconnect) {
        bail!(
            "--disconnect must be a fraction from 0 to 1, got {}",
            args.disconnect
        );
    }
    let latency_target = args.latency_target()?;
    if let Some(rate) = args.rate
        && !(rate.is_finite() && rate > 0.0)
    {
        bail!("--rate must be a positive number of requests per second, got {rate}");
    }
    if args.concurrency == Some(0) {
        bail!("--concurrency must be at least 1");
    }
    let period = match args.tick_hz {
        Some(hz) if !(1e-3..=1e3).contains(&hz) => {
            bail!("--tick-hz must be from 0.001 to 1000 ticks per second, got {hz}")
        }
        hz => hz.map(|hz| Duration::from_secs_f64(1.0 / hz)),
    };
    let scenarios = read_scenarios(&args.scenarios)
        .with_context(|| format!("reading scenes from {}", args.scenarios.display()))?;
    // Only the scenarios that are sent are converted.
    let requests = scenarios
        .iter()
        .step_by(usize::try_from(args.every).unwrap_or(usize::MAX))
        .map(|scenario| args.request(scenario))
        .collect::<Result<Vec<_>, _>>()?;
    if requests.is_empty() {
        bail!("{} holds no scenarios", args.scenarios.display());
    }
    let faults = Faults {
        disconnect: args.disconnect,
        seed: args.seed,
        resends: retries,
    };
    let load = Load::new(client.clone(), requests, faults);
    if let (Some(fractions), Some(out)) = (&args.sweep, &args.out) {
        let callers = args.concurrency.unwrap_or(32);
        let reports =
            sweep::run(&load, callers, fractions, stop, latency_target, args.seed).await?;
        sweep::write(out, &reports)?;
        if args.json {
            outln!("{}", serde_json::to_string_pretty(&reports)?);
        } else {
            out!("{}", sweep::table(&reports));
        }
        return Ok(());
    }
    let report = match args.rate {
        Some(rate) => {
            let (outcomes, elapsed) = load.open(rate, stop, args.seed).await;
            Report::new(&Shape::open(rate, latency_target), &outcomes, elapsed)
        }
        None => {
            let callers = args.concurrency.unwrap_or(1);
            let (outcomes, elapsed) = load.closed(callers, period, stop).await;
            let shape = Shape::closed(callers, latency_target).ticking(args.tick_hz);
            Report::new(&shape, &outcomes, elapsed)
        }
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", report.text());
    }
    Ok(())
}
