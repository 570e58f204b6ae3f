//! `amp-model`: the model's command line. Each subcommand is one tool of the model's life
//! (inspecting data now; simulating, training, evaluating and benchmarking as they land).

mod inspect;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "amp-model",
    version,
    about = "AMP motion-prediction model tools"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print what WOMD scenario files hold: ids, track and map feature counts, tracks to predict.
    Inspect(inspect::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("amp-model: {error:#}");
            ExitCode::FAILURE
        }
    }
}
