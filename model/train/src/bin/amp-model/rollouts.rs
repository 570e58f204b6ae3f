//! `amp-model rollouts --model M --scenarios F... --out P [--rollouts 32] [--seed S]
//! [--temperature T] [--mode cached|independent|reencoded [--window-tokens K]] [--shard I/N]`:
//! closed-loop rollouts of every agent by the model, as a Sim Agents Challenge submission.

use std::{path::PathBuf, time::Instant};

use amp_network::{devices::DeviceChoice, weights};
use amp_train::evaluation::rollouts::{RolloutMode, RolloutSettings, rollout_scenarios};
use amp_womd::{
    decode_scenario,
    sim_agents::submission::{sim_agents_submission, write_sim_agents_submission},
    tfrecord::TfRecordReader,
};

/// Which of N equal parts of the scenarios to roll out: `I/N`, `0 <= I < N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Shard {
    index: usize,
    count: usize,
}

fn shard(value: &str) -> Result<Shard, String> {
    let parsed = value.split_once('/').and_then(|(i, n)| {
        let (index, count) = (i.trim().parse().ok()?, n.trim().parse().ok()?);
        (count > 0 && index < count).then_some(Shard { index, count })
    });
    parsed.ok_or_else(|| format!("expected I/N with 0 <= I < N, got {value:?}"))
}

/// How many rollouts, and how their goal modes are drawn (shared with `eval --sim-agents`).
#[derive(Debug, Clone, Copy, clap::Args)]
pub(crate) struct Draws {
    /// Rollouts per scenario (the challenge asks for 32).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub rollouts: u16,
    /// Seed of the goal-mode draws: the same seed gives the same rollouts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Temperature of the goal-mode draws (1: the model's probabilities).
    #[arg(long, default_value_t = 1.0, value_parser = crate::positive)]
    pub temperature: f64,
}

impl Draws {
    /// Rollouts per scenario.
    pub(crate) fn count(&self) -> usize {
        usize::from(self.rollouts)
    }

    /// These draws as the settings of rollouts of `horizon` tokens, `batch` scenes per engine
    /// call, decoded in `mode` (a re-encoded one rebuilt every token).
    pub(crate) fn settings(
        &self,
        horizon: usize,
        batch: usize,
        mode: RolloutMode,
    ) -> RolloutSettings {
        RolloutSettings {
            rollouts: self.count(),
            seed: self.seed,
            temperature: self.temperature,
            horizon,
            batch,
            mode,
            window_tokens: 1,
        }
    }
}

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Weights file.
    #[arg(long)]
    model: PathBuf,
    /// WOMD `Scenario` TFRecords (shards) to roll out, in order.
    #[arg(long, num_args = 1.., required = true)]
    scenarios: Vec<PathBuf>,
    /// Where to write the `SimAgentsChallengeSubmission`.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    draws: Draws,
    /// Roll out only every scenario whose position `p` (over all files, in order) has
    /// `p % N == I`: the part of one worker of N.
    #[arg(long, value_parser = shard)]
    shard: Option<Shard>,
    /// How the rollouts are decoded: cached (the engine's KV-cached rollouts), independent
    /// (each agent blind to the others' simulated tokens; they still see each other's observed
    /// history) or reencoded (the history window rebuilt and the network re-run every 0.5 s,
    /// as served traffic models do).
    #[arg(long, value_enum, default_value_t = RolloutMode::Cached)]
    mode: RolloutMode,
    /// With --mode reencoded: the tokens each rebuilt window decodes before the next rebuild
    /// (1: every 0.5 s, as served traffic models do; 16: a session between re-anchors).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    window_tokens: u16,
    /// Scenes per engine call.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    batch: u16,
    /// Device to run on: flex or ndarray (CPU), wgpu or cuda in a build with those features.
    #[arg(long, value_parser = DeviceChoice::parse, default_value = "flex")]
    device: DeviceChoice,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let device = args.device.device();
    let network = weights::load(&args.model, &device)?;
    let shard = args.shard.unwrap_or(Shard { index: 0, count: 1 });
    let mut scenarios = Vec::new();
    let mut position = 0;
    // Only this shard's records are decoded: each worker of N reads every record's frame but
    // parses one in N.
    for file in &args.scenarios {
        let name = file.display().to_string();
        for record in TfRecordReader::open(file)? {
            let record = record?;
            if position % shard.count == shard.index {
                scenarios.push(decode_scenario(&record.data, &name, record.offset)?);
            }
            position += 1;
        }
    }
    if args.window_tokens != 1 && args.mode != RolloutMode::Reencoded {
        anyhow::bail!("--window-tokens applies to --mode reencoded only");
    }
    let settings = RolloutSettings {
        window_tokens: usize::from(args.window_tokens),
        ..args.draws.settings(
            network.config().future_tokens,
            usize::from(args.batch),
            args.mode,
        )
    };
    let started = Instant::now();
    let total = scenarios.len();
    let rollouts = rollout_scenarios(&network, &device, &scenarios, settings, &mut |done| {
        eprint!("\r{done}/{total} scenarios rolled out");
    })?;
    let seconds = started.elapsed().as_secs_f64();
    eprintln!(
        "\r{total} scenarios x {} rollouts ({:?}) in {seconds:.1} s ({:.2} scenarios/min), peak RSS {:.0} MiB",
        args.draws.rollouts,
        args.mode,
        total as f64 / seconds * 60.0,
        crate::bench::peak_rss_mib()
    );
    write_sim_agents_submission(&args.out, &sim_agents_submission("amp", rollouts))?;
    eprintln!("written to {}", args.out.display());
    Ok(())
}
