//! `amp-model baseline --scenarios F --kind cv-x6|ctr6 [--joint] --out P`, and
//! `amp-model baseline --scenarios F --sim-agents cv-noise|ctrv-noise|log-noise --out P`.

use std::path::PathBuf;

use amp_womd::{
    baseline::Baseline,
    read_scenarios,
    sim_agents::{baseline::SimBaseline, submission::write_sim_agents_submission},
    submission::write_submission,
};

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Kind {
    /// Six copies of constant velocity.
    CvX6,
    /// Constant velocity with speed and turn-rate variants.
    Ctr6,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SimKind {
    /// Constant velocity with a random acceleration and yaw rate per rollout.
    #[value(name = "cv-noise")]
    ConstantVelocity,
    /// Constant turn rate (the last second's) with the same noise.
    #[value(name = "ctrv-noise")]
    ConstantTurnRate,
    /// The logged future plus a small random walk: an upper reference.
    #[value(name = "log-noise")]
    Logged,
}

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecord whose tracks to predict are predicted.
    #[arg(long)]
    scenarios: PathBuf,
    /// Which motion-prediction baseline.
    #[arg(long, value_enum, required_unless_present = "sim_agents")]
    kind: Option<Kind>,
    /// An interaction submission instead: one joint prediction of each scenario's tracks to
    /// predict (its interacting pair), the top products of their modes.
    #[arg(long, conflicts_with = "sim_agents")]
    joint: bool,
    /// Write rollouts of every agent valid at the current step instead, as a
    /// `SimAgentsChallengeSubmission`, from this generator.
    #[arg(long, value_enum, conflicts_with = "kind")]
    sim_agents: Option<SimKind>,
    /// Rollouts per scenario (`--sim-agents`).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u16).range(1..=1024))]
    rollouts: u16,
    /// Seed of the rollouts' noise (`--sim-agents`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Standard deviation of the per-rollout acceleration, m/s² (`cv-noise`, `ctrv-noise`).
    #[arg(long, default_value_t = 1.0, value_parser = crate::non_negative)]
    acceleration_sigma: f64,
    /// Standard deviation of the per-rollout yaw rate, rad/s (`cv-noise`, `ctrv-noise`).
    #[arg(long, default_value_t = 0.05, value_parser = crate::non_negative)]
    yaw_rate_sigma: f64,
    /// Standard deviation of each step's position increment, metres (`log-noise`).
    #[arg(long, default_value_t = 0.02, value_parser = crate::non_negative)]
    position_sigma: f64,
    /// Where to write the submission.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let scenarios = read_scenarios(&args.scenarios)?;
    if let Some(kind) = args.sim_agents {
        let (acceleration_sigma, yaw_rate_sigma) = (args.acceleration_sigma, args.yaw_rate_sigma);
        let baseline = match kind {
            SimKind::ConstantVelocity => SimBaseline::ConstantVelocity {
                acceleration_sigma,
                yaw_rate_sigma,
            },
            SimKind::ConstantTurnRate => SimBaseline::ConstantTurnRate {
                acceleration_sigma,
                yaw_rate_sigma,
            },
            SimKind::Logged => SimBaseline::LoggedWithNoise {
                position_sigma: args.position_sigma,
            },
        };
        let submission = baseline.submission(&scenarios, usize::from(args.rollouts), args.seed);
        write_sim_agents_submission(&args.out, &submission)?;
        eprintln!(
            "{}: {} rollouts of {} scenarios, written to {}",
            baseline.name(),
            args.rollouts,
            scenarios.len(),
            args.out.display()
        );
        return Ok(());
    }
    let baseline = match args.kind {
        Some(Kind::Ctr6) => Baseline::constant_turn_rate_6(),
        _ => Baseline::constant_velocity_x6(),
    };
    let submission = if args.joint {
        baseline.joint_submission(&scenarios)
    } else {
        baseline.submission(&scenarios)
    };
    write_submission(&args.out, &submission)?;
    eprintln!(
        "{}{}: {} scenarios predicted, written to {}",
        if args.joint { "joint " } else { "" },
        baseline.name,
        scenarios.len(),
        args.out.display()
    );
    Ok(())
}
