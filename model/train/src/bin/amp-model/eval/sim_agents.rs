//! `amp-model eval --sim-agents`: the model's closed-loop rollouts of every agent next to simple
//! sim agents', all scored by the official sim-agents metrics (2025 configuration), each
//! bucket's mean over scenes with its 95% bootstrap interval and the paired difference from the
//! model's. Writes the model's official submission, and the figures as JSON.
//!
//! The kinematic baselines' noise (acceleration and yaw-rate sigmas) is fitted on `--tune-noise
//! FILE` when given: the pair of a small grid that scores the highest realism there.

use std::{path::Path, time::Instant};

use amp_network::AmpNetwork;
use amp_train::evaluation::{
    bootstrap::{Interval, difference_of, interval_of, resamples},
    rollouts::{RolloutMode, RolloutSettings, rollout_scenarios},
};
use amp_womd::{
    pb, read_scenarios,
    sim_agents::{
        Buckets, SimAgentsConfig,
        baseline::SimBaseline,
        compute_sim_agents_metrics,
        submission::{sim_agents_submission, write_sim_agents_submission},
    },
};
use anyhow::Context;
use burn::prelude::Device;
use serde::Serialize;

use super::{Args, BOOTSTRAP_SEED};

/// Acceleration sigmas (m/s²) and yaw-rate sigmas (rad/s) the noise fit tries.
const ACCELERATION_SIGMAS: [f64; 5] = [0.1, 0.25, 0.5, 1.0, 2.0];
const YAW_RATE_SIGMAS: [f64; 5] = [0.005, 0.01, 0.02, 0.05, 0.1];
/// The logged future's random walk, metres per step: the upper reference.
const POSITION_SIGMA: f64 = 0.02;

/// How a scenario's buckets give one statistic.
type Of = fn(&Buckets) -> f32;

/// The statistics reported per method: name, and how each scenario's buckets give it.
const STATISTICS: [(&str, Of); 6] = [
    ("realism", |b| b.realism_meta_metric),
    ("kinematic", |b| b.kinematic_metrics),
    ("interactive", |b| b.interactive_metrics),
    ("map_based", |b| b.map_based_metrics),
    ("collision_rate", |b| b.simulated_collision_rate),
    ("offroad_rate", |b| b.simulated_offroad_rate),
];

/// One statistic of one method: its mean over scenes, its interval, and the paired difference
/// from the model's (none for the model itself).
#[derive(Debug, Serialize)]
struct Figure {
    name: &'static str,
    mean: f64,
    interval: Option<Interval>,
    minus_model: Option<Interval>,
}

#[derive(Debug, Serialize)]
struct Method {
    name: String,
    figures: Vec<Figure>,
    seconds: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    scenarios: usize,
    rollouts: usize,
    seed: u64,
    /// The kinematic baselines' noise: (acceleration sigma, yaw-rate sigma).
    noise: (f64, f64),
    methods: Vec<Method>,
}

/// Per scene, the [`STATISTICS`] of `submission`.
fn per_scene(
    config: &SimAgentsConfig,
    scenarios: &[pb::Scenario],
    submission: &pb::SimAgentsChallengeSubmission,
) -> anyhow::Result<Vec<[f64; STATISTICS.len()]>> {
    let report = compute_sim_agents_metrics(config, scenarios, submission)?;
    Ok(report
        .scenarios
        .iter()
        .map(|s| {
            let buckets = Buckets::of(config, s);
            STATISTICS.map(|(_, of)| f64::from(of(&buckets)))
        })
        .collect())
}

/// The mean of the values that are numbers (a scene without a value for a statistic is left
/// out, as the intervals leave it out).
fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (sum, n) = values
        .into_iter()
        .filter(|v| !v.is_nan())
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n.max(1) as f64
}

/// The [`STATISTICS`] of `scenes` on every resample of `draws`: `[resample][statistic]`, the
/// table [`interval_of`] and [`difference_of`] read.
fn resampled(scenes: &[[f64; STATISTICS.len()]], draws: &[Vec<usize>]) -> Vec<Vec<f64>> {
    draws
        .iter()
        .map(|d| {
            (0..STATISTICS.len())
                .map(|k| mean(d.iter().map(|&i| scenes[i][k])))
                .collect()
        })
        .collect()
}

/// The figures of `scenes`, with `resampled` their [`resampled`] table, and the paired
/// differences from `model`'s table.
fn figures(
    scenes: &[[f64; STATISTICS.len()]],
    resampled: &[Vec<f64>],
    model: Option<&[Vec<f64>]>,
) -> Vec<Figure> {
    STATISTICS
        .iter()
        .enumerate()
        .map(|(k, (name, _))| Figure {
            name,
            mean: mean(scenes.iter().map(|s| s[k])),
            interval: interval_of(resampled, k),
            minus_model: model.and_then(|m| difference_of(resampled, m, k)),
        })
        .collect()
}

/// The noise of the grid whose constant-velocity sim agents score the highest realism on
/// `tuning`.
fn fit_noise(config: &SimAgentsConfig, tuning: &Path, args: &Args) -> anyhow::Result<(f64, f64)> {
    let scenarios = read_scenarios(tuning)?;
    let mut best = (f64::NEG_INFINITY, (1.0, 0.05));
    for acceleration_sigma in ACCELERATION_SIGMAS {
        for yaw_rate_sigma in YAW_RATE_SIGMAS {
            let baseline = SimBaseline::ConstantVelocity {
                acceleration_sigma,
                yaw_rate_sigma,
            };
            let submission = baseline.submission(&scenarios, args.draws.count(), args.draws.seed);
            let realism = mean(
                per_scene(config, &scenarios, &submission)?
                    .iter()
                    .map(|s| s[0]),
            );
            eprintln!(
                "noise fit: acceleration {acceleration_sigma}, yaw rate {yaw_rate_sigma}: realism {realism:.4}"
            );
            if realism > best.0 {
                best = (realism, (acceleration_sigma, yaw_rate_sigma));
            }
        }
    }
    Ok(best.1)
}

pub(super) fn run(
    args: &Args,
    network: &AmpNetwork,
    device: &Device,
    scenarios: &[pb::Scenario],
) -> anyhow::Result<()> {
    let config = SimAgentsConfig::challenge_2025();
    let noise = match &args.tune_noise {
        Some(tuning) => fit_noise(&config, tuning, args)?,
        None => (1.0, 0.05),
    };
    let (acceleration_sigma, yaw_rate_sigma) = noise;
    let draws = resamples(scenarios.len(), args.bootstrap, BOOTSTRAP_SEED);
    let rollouts = args.draws.count();
    let settings = |mode| {
        args.draws
            .settings(network.config().future_tokens, args.batch, mode)
    };
    let mut modes = vec![("amp".to_owned(), settings(RolloutMode::Cached))];
    if args.independent {
        modes.push((
            "amp_independent".to_owned(),
            settings(RolloutMode::Independent),
        ));
    }
    for &every in &args.reencoded_every {
        modes.push((
            format!("amp_reencoded_{every}"),
            RolloutSettings {
                window_tokens: usize::from(every),
                ..settings(RolloutMode::Reencoded)
            },
        ));
    }
    let mut submissions = Vec::new();
    for (name, settings) in modes {
        let started = Instant::now();
        let total = scenarios.len();
        let rolled = rollout_scenarios(network, device, scenarios, settings, &mut |done| {
            eprint!("\r{name}: {done}/{total} scenarios rolled out");
        })?;
        eprintln!();
        let submission = sim_agents_submission(&name, rolled);
        submissions.push((name, submission, started.elapsed()));
    }
    let path = args.out.join("amp.binproto");
    write_sim_agents_submission(&path, &submissions[0].1)?;
    for baseline in [
        SimBaseline::ConstantVelocity {
            acceleration_sigma,
            yaw_rate_sigma,
        },
        SimBaseline::ConstantTurnRate {
            acceleration_sigma,
            yaw_rate_sigma,
        },
        SimBaseline::LoggedWithNoise {
            position_sigma: POSITION_SIGMA,
        },
    ] {
        let started = Instant::now();
        let submission = baseline.submission(scenarios, rollouts, args.draws.seed);
        submissions.push((baseline.name().to_owned(), submission, started.elapsed()));
    }
    let mut scored = Vec::with_capacity(submissions.len());
    for (name, submission, elapsed) in &submissions {
        scored.push((name, per_scene(&config, scenarios, submission)?, elapsed));
    }
    let tables: Vec<Vec<Vec<f64>>> = scored
        .iter()
        .map(|(_, scenes, _)| resampled(scenes, &draws))
        .collect();
    let methods: Vec<Method> = scored
        .iter()
        .zip(&tables)
        .enumerate()
        .map(|(i, ((name, scenes, elapsed), table))| Method {
            name: (*name).clone(),
            figures: figures(scenes, table, (i > 0).then_some(&tables[0][..])),
            seconds: elapsed.as_secs_f64(),
        })
        .collect();
    let report = Report {
        scenarios: scenarios.len(),
        rollouts,
        seed: args.draws.seed,
        noise,
        methods,
    };
    let json = args.out.join("sim_agents.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", json.display()))?;
    print!("{}", table(&report));
    eprintln!(
        "the model's submission: {}; the figures: {}",
        path.display(),
        json.display()
    );
    Ok(())
}

/// Each method's means with their intervals, and below the paired differences from the model.
fn table(report: &Report) -> String {
    let mut out = format!(
        "{} scenarios x {} rollouts (seed {}), kinematic noise: acceleration {} m/s², yaw rate {} rad/s\n\n",
        report.scenarios, report.rollouts, report.seed, report.noise.0, report.noise.1
    );
    let header: Vec<&str> = STATISTICS.iter().map(|(n, _)| *n).collect();
    out.push_str(&format!(
        "| method | {} | rollout s |\n",
        header.join(" | ")
    ));
    out.push_str(&format!("|---|{}---|\n", "---|".repeat(header.len())));
    let interval = |i: &Option<Interval>| {
        i.map_or_else(String::new, |i| format!(" [{:.3}, {:.3}]", i.low, i.high))
    };
    for m in &report.methods {
        let cells: Vec<String> = m
            .figures
            .iter()
            .map(|f| format!("{:.4}{}", f.mean, interval(&f.interval)))
            .collect();
        out.push_str(&format!(
            "| {} | {} | {:.1} |\n",
            m.name,
            cells.join(" | "),
            m.seconds
        ));
    }
    out.push_str("\npaired differences from the model (method - amp), 95% intervals:\n\n");
    out.push_str(&format!("| method | {} |\n", header.join(" | ")));
    out.push_str(&format!("|---|{}\n", "---|".repeat(header.len())));
    for m in report.methods.iter().skip(1) {
        let cells: Vec<String> = m.figures.iter().map(|f| interval(&f.minus_model)).collect();
        out.push_str(&format!("| {} |{} |\n", m.name, cells.join(" |")));
    }
    out
}
