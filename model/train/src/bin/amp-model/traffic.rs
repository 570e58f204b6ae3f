//! `amp-model traffic --data F... --reference F... [--json]`: the gap between two sources of
//! traffic, feature by feature.

use std::path::PathBuf;

use amp_womd::{
    read_scenarios,
    traffic::{TrafficStats, compare::compare},
};

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecords to measure (e.g. generated training data).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// WOMD `Scenario` TFRecords to compare them with (e.g. real scenes).
    #[arg(long, num_args = 1.., required = true)]
    reference: Vec<PathBuf>,
    /// Print the comparison as JSON instead of tables.
    #[arg(long)]
    json: bool,
}

fn stats(files: &[PathBuf]) -> anyhow::Result<TrafficStats> {
    let mut scenarios = Vec::new();
    for file in files {
        scenarios.extend(read_scenarios(file)?);
    }
    Ok(TrafficStats::of(&scenarios))
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let comparison = compare(&stats(&args.data)?, &stats(&args.reference)?);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&comparison)?);
    } else {
        print!("{}", comparison.table());
    }
    Ok(())
}
