//! `amp-model baseline --scenarios F --kind cv-x6|ctr6 [--joint] --out P`.

use std::path::PathBuf;

use amp_womd::{baseline::Baseline, read_scenarios, submission::write_submission};

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Kind {
    /// Six copies of constant velocity.
    CvX6,
    /// Constant velocity with speed and turn-rate variants.
    Ctr6,
}

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecord whose tracks to predict are predicted.
    #[arg(long)]
    scenarios: PathBuf,
    /// Which baseline.
    #[arg(long, value_enum)]
    kind: Kind,
    /// An interaction submission instead: one joint prediction of each scenario's tracks to
    /// predict (its interacting pair), the top products of their modes.
    #[arg(long)]
    joint: bool,
    /// Where to write the `MotionChallengeSubmission`.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let baseline = match args.kind {
        Kind::CvX6 => Baseline::constant_velocity_x6(),
        Kind::Ctr6 => Baseline::constant_turn_rate_6(),
    };
    let scenarios = read_scenarios(&args.scenarios)?;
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
