//! `amp-model metrics --scenarios F --submission P [--json]`.

use std::path::PathBuf;

use amp_womd::{
    metrics::{MetricsConfig, comparison_table, compute_metrics},
    read_scenarios,
    submission::read_submission,
};

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecord with the ground truth.
    #[arg(long)]
    scenarios: PathBuf,
    /// `MotionChallengeSubmission` file to score.
    #[arg(long)]
    submission: PathBuf,
    /// Print the report as JSON (the shape of the official outputs) instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let scenarios = read_scenarios(&args.scenarios)?;
    let submission = read_submission(&args.submission)?;
    let report = compute_metrics(&MetricsConfig::challenge(), &scenarios, &submission)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{} scenarios scored\n", report.num_scenarios);
        print!("{}", comparison_table(&[("submission", &report)]));
    }
    Ok(())
}
