//! `amp-model baseline --scenarios F --kind cv_x6|ctr6 --out P`.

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
    write_submission(&args.out, &baseline.submission(&scenarios))?;
    eprintln!(
        "{}: {} scenarios predicted, written to {}",
        baseline.name,
        scenarios.len(),
        args.out.display()
    );
    Ok(())
}
