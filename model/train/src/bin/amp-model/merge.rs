//! `amp-model merge --inputs P... --out P`: the shards of `amp-model rollouts --shard I/N` as
//! one Sim Agents Challenge submission.

use std::path::PathBuf;

use amp_womd::sim_agents::submission::{
    merge_sim_agents_submissions, read_sim_agents_submission, write_sim_agents_submission,
};

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The shards' `SimAgentsChallengeSubmission` files.
    #[arg(long, num_args = 1.., required = true)]
    inputs: Vec<PathBuf>,
    /// Where to write the merged submission.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let parts = args
        .inputs
        .iter()
        .map(|p| read_sim_agents_submission(p))
        .collect::<Result<Vec<_>, _>>()?;
    let names: Vec<String> = args
        .inputs
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let merged = merge_sim_agents_submissions(parts, &names)?;
    write_sim_agents_submission(&args.out, &merged)?;
    eprintln!(
        "{} scenarios from {} files, written to {}",
        merged.scenario_rollouts.len(),
        args.inputs.len(),
        args.out.display()
    );
    Ok(())
}
