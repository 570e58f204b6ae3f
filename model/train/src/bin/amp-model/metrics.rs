//! `amp-model metrics --scenarios F --submission P [--sim-agents] [--json]`.

use std::path::PathBuf;

use amp_womd::{
    metrics::{MetricsConfig, comparison_table, compute_metrics},
    read_scenarios,
    sim_agents::{
        SimAgentsConfig, compute_sim_agents_metrics, submission::read_sim_agents_submission,
    },
    submission::read_submission,
};

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecord with the ground truth.
    #[arg(long)]
    scenarios: PathBuf,
    /// Submission file to score: a `MotionChallengeSubmission`, or with `--sim-agents` a
    /// `SimAgentsChallengeSubmission`.
    #[arg(long)]
    submission: PathBuf,
    /// Score a Sim Agents Challenge submission (closed-loop rollouts) with the official
    /// sim-agents metrics of the 2025 configuration.
    #[arg(long)]
    sim_agents: bool,
    /// Print the report as JSON (the shape of the official outputs) instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let scenarios = read_scenarios(&args.scenarios)?;
    if args.sim_agents {
        let submission = read_sim_agents_submission(&args.submission)?;
        let report = compute_sim_agents_metrics(
            &SimAgentsConfig::challenge_2025(),
            &scenarios,
            &submission,
        )?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("{}", report.table());
        }
        return Ok(());
    }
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
