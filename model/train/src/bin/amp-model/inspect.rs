//! `amp-model inspect FILE... [--json]`.

use std::{io::Write, path::PathBuf};

use amp_womd::{read_scenarios, summary::ScenarioSummary};
use anyhow::Context;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WOMD `Scenario` TFRecord files.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Print one JSON array of per-scenario objects instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Entry<'a> {
    file: &'a str,
    #[serde(flatten)]
    summary: ScenarioSummary,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let mut entries = Vec::new();
    let names: Vec<String> = args.files.iter().map(|f| f.display().to_string()).collect();
    for (path, name) in args.files.iter().zip(&names) {
        for scenario in read_scenarios(path)? {
            entries.push(Entry {
                file: name,
                summary: ScenarioSummary::of(&scenario),
            });
        }
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &entries).context("writing JSON")?;
        writeln!(out)?;
        return Ok(());
    }
    for Entry { file, summary: s } in &entries {
        let kinds: Vec<String> = s.kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
        writeln!(
            out,
            "{file}: scenario {}: {} tracks, {} map features ({}), {} tracks to predict, current index {}",
            s.scenario_id,
            s.tracks,
            s.map_features,
            kinds.join(", "),
            s.tracks_to_predict,
            s.current_time_index
        )?;
    }
    Ok(())
}
