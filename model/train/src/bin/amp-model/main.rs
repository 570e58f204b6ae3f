//! `amp-model`: the model's command line. Each subcommand is one tool of the model's life
//! (inspecting data, benchmarking the engine; simulating, training and evaluating as they
//! land).

mod baseline;
mod bench;
mod calibrate;
mod eval;
mod inspect;
mod interpolate;
mod merge;
mod metrics;
mod rollout_bench;
mod rollouts;
mod sumo;
mod traffic;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The engine allocates and frees large tensors every step; the system allocator hands them
/// back to the kernel each time, and the page faults and TLB shootdowns that follow cost more
/// than the matrix products (seen in a profile of `amp-model bench`). mimalloc keeps them.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    /// Time the inference engine on generated WOMD-like scenes (random weights).
    Bench(bench::Args),
    /// Simulate city traffic with Eclipse SUMO and cut it into train/validation WOMD scenarios.
    Sumo(sumo::Args),
    /// Write one SUMO city (network, routed traffic, its map as amp.v1 JSON) for a simulator in the loop.
    SumoCity(sumo::CityArgs),
    /// Train a model on WOMD scenarios (checkpoints, resume, loss curve).
    Train(train::Args),
    /// Predict scenarios with a model and score it next to the baselines; render scenes.
    Eval(eval::Args),
    /// Fit the learned confidence of a model's rollouts on scenes it did not train on.
    Calibrate(calibrate::Args),
    /// Mix a fine-tuned model's weights with those of the model it started from (WiSE-FT).
    Interpolate(interpolate::Args),
    /// Score a challenge submission with the official WOMD motion metrics.
    Metrics(metrics::Args),
    /// Write a kinematic baseline's predictions (or simple sim agents' rollouts) as a challenge submission.
    Baseline(baseline::Args),
    /// Roll every agent of scenarios forward in closed loop with a model (a Sim Agents Challenge submission).
    Rollouts(rollouts::Args),
    /// Merge the shards of `rollouts --shard I/N` into one sim-agents submission.
    Merge(merge::Args),
    /// Compare the traffic of two sets of scenarios feature by feature (training data against real scenes).
    Traffic(traffic::Args),
}

/// A distance option: a finite, non-negative number of metres.
fn metres(value: &str) -> Result<f64, String> {
    finite(value, |m| m >= 0.0, "a non-negative number of metres")
}

/// A spread option: a finite number, 0 or more.
fn non_negative(value: &str) -> Result<f64, String> {
    finite(value, |x| x >= 0.0, "a finite number, 0 or more")
}

/// A scale option: a finite number above 0.
fn positive(value: &str) -> Result<f64, String> {
    finite(value, |x| x > 0.0, "a finite number above 0")
}

/// `value` as a finite number that `holds`, or an error saying it is not `what`.
fn finite(value: &str, holds: fn(f64) -> bool, what: &str) -> Result<f64, String> {
    match value.parse::<f64>() {
        Ok(x) if x.is_finite() && holds(x) => Ok(x),
        _ => Err(format!("expected {what}, got {value:?}")),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Metrics(args) => metrics::run(&args),
        Command::Sumo(args) => sumo::run(&args),
        Command::SumoCity(args) => sumo::run_city(&args),
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Interpolate(args) => interpolate::run(&args),
        Command::Baseline(args) => baseline::run(&args),
        Command::Traffic(args) => traffic::run(&args),
        Command::Rollouts(args) => rollouts::run(&args),
        Command::Merge(args) => merge::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("amp-model: {error:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrating_refuses_scenarios_without_the_confidence_they_are_for() {
        let parse = |extra: &[&str]| {
            let args = ["amp-model", "calibrate", "--model", "m", "--out", "o"];
            Cli::try_parse_from(args.iter().chain(extra))
        };
        let refused = parse(&["--scenarios", "s"]).unwrap_err().to_string();
        assert!(refused.contains("--confidence"), "{refused}");
        assert!(
            parse(&["--confidence"]).is_err(),
            "--confidence needs --scenarios"
        );
        assert!(parse(&["--confidence", "--scenarios", "s"]).is_ok());
        assert!(parse(&["--fuse-tau", "-1"]).is_ok());
    }

    #[test]
    fn nms_distances_are_non_negative_metres() {
        let calibrate = |d: &str| {
            let args = ["amp-model", "calibrate", "--model", "m", "--out", "o"];
            Cli::try_parse_from(args.iter().chain(&["--nms-distance", d]))
        };
        assert!(calibrate("1.5").is_ok());
        assert!(calibrate("0").is_ok());
        for bad in ["-1", "NaN", "inf", "two"] {
            let refused = calibrate(bad).unwrap_err().to_string();
            assert!(
                refused.contains("non-negative number of metres"),
                "{refused}"
            );
        }
        let eval = |d: &str| {
            let args = [
                "amp-model",
                "eval",
                "--model",
                "m",
                "--scenarios",
                "s",
                "--out",
                "o",
            ];
            Cli::try_parse_from(args.iter().chain(&["--nms-distances", d]))
        };
        assert!(eval("1,2.5,4").is_ok());
        let refused = eval("1,-2").unwrap_err().to_string();
        assert!(refused.contains("\"-2\""), "{refused}");
    }

    #[test]
    fn a_fine_tune_takes_its_config_from_the_weights_and_is_not_a_resume() {
        let train = |extra: &[&str]| {
            let args = [
                "amp-model",
                "train",
                "--train",
                "t",
                "--val",
                "v",
                "--out",
                "o",
            ];
            Cli::try_parse_from(args.iter().chain(extra))
        };
        assert!(train(&["--init", "w", "--freeze-batch-norm-from", "0"]).is_ok());
        for clash in [
            &["--init", "w", "--resume"][..],
            &["--init", "w", "--config", "tiny"],
            &["--init", "w", "--without", "tpe"],
        ] {
            let refused = train(clash).unwrap_err().to_string();
            assert!(refused.contains("--init"), "{clash:?}: {refused}");
        }
    }
}
