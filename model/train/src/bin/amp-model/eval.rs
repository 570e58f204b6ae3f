//! `amp-model eval --model M --scenarios F --out DIR`: the model's metrics next to the
//! baselines', the one-shot comparison, sweeps of the settings that need no retraining (fuse
//! exponent, NMS distance, score temperature), and pictures of chosen scenes; with
//! `--joint`, all of it scored jointly on interacting pairs. Every mean at 8 s comes with its 95%
//! bootstrap interval over scenes, and the served output's paired differences with the others.
//! With `--sim-agents`, closed-loop rollouts scored by the sim-agents metrics instead
//! ([`sim_agents`]).

mod sim_agents;

use std::{collections::BTreeMap, io::Write as _, path::PathBuf, time::Instant};

use amp_network::{
    devices::{DeviceChoice, Precision},
    engine::JOINT_MODES_PER_RETURNED,
    weights,
};
use amp_train::evaluation::{
    Decoding, Predicted, ScenarioPrediction, Scored,
    bootstrap::{Interval, Statistic, difference_of, interval_of, resampled, resamples},
    predict::TRAJECTORIES,
    predict_scenarios,
    render::render_svg,
    to_joint_submission, to_submission,
};
use amp_womd::{
    baseline::Baseline,
    joint::{JointRule, joint_of_marginal},
    metrics::{MetricsConfig, MetricsReport, ScenarioScores, comparison_table, score_scenarios},
    pb, read_scenarios,
    submission::write_submission,
};
use anyhow::Context;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Weights file to evaluate.
    #[arg(long)]
    model: PathBuf,
    /// Scenarios (WOMD TFRecord) to predict and score.
    #[arg(long)]
    scenarios: PathBuf,
    /// Output directory: submissions, `metrics.json`, pictures.
    #[arg(long)]
    out: PathBuf,
    /// Score every Nth scenario only (a subset spread over the whole file).
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Score at most N scenarios (after `--every`).
    #[arg(long)]
    limit: Option<usize>,
    /// Scenes per engine batch.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Goal modes decoded per focal agent, the best at the first token [default: all].
    #[arg(long)]
    decode_modes: Option<usize>,
    /// Further fuse exponents to score (the model's own is always scored).
    #[arg(long, value_delimiter = ',')]
    fuse_taus: Vec<f64>,
    /// Further NMS distances (metres between kept end points) to score, each with the
    /// model's own fuse exponent.
    #[arg(long, value_delimiter = ',', value_parser = crate::metres)]
    nms_distances: Vec<f64>,
    /// Temperatures to score the served trajectories' probabilities at, each agent's raised
    /// to 1/T and renormalised (the model's own is 1): an agent's ranking of its own
    /// trajectories is unchanged, only how agents rank against each other in mAP moves.
    #[arg(long, value_delimiter = ',', value_parser = crate::positive)]
    score_temperatures: Vec<f64>,
    /// Render these scenario ids (default: the first two).
    #[arg(long, value_delimiter = ',')]
    render: Vec<String>,
    /// Score as the interaction challenge: each scenario's tracks to predict are its
    /// interacting pair, and every submission (the model's and the baselines') becomes joint,
    /// the most likely products of the pair's own modes; the model's joint rollout (the pair's
    /// tokens attending to each other) is scored too, as `amp_joint_rollout`.
    #[arg(long)]
    joint: bool,
    /// Device to run on: flex or ndarray (CPU), wgpu or cuda in a build with `--features wgpu`
    /// or `--features cuda`.
    #[arg(long, value_parser = DeviceChoice::parse, default_value = "flex")]
    device: DeviceChoice,
    /// Float type the device computes in: f32, f16 or bf16 (half precision: its accuracy
    /// cost is this command's difference from f32).
    #[arg(long, value_parser = Precision::parse, default_value = "f32")]
    float: Precision,
    /// Bootstrap resamples of the scenes for the 95% intervals (0: none).
    #[arg(long, default_value_t = 1000)]
    bootstrap: usize,
    /// Evaluate as sim agents instead: closed-loop rollouts of every agent valid now, scored
    /// by the official sim-agents metrics next to simple sim agents' (constant velocity and
    /// turn rate with noise, the logged future with noise).
    #[arg(long, conflicts_with = "joint")]
    sim_agents: bool,
    /// With --sim-agents: the rollouts (the seed draws the baselines' too).
    #[command(flatten)]
    draws: crate::rollouts::Draws,
    /// With --sim-agents: also the independent ablation (agents blind to each other's
    /// simulated tokens), as `amp_independent`.
    #[arg(long)]
    independent: bool,
    /// With --sim-agents: also the model re-encoded every K tokens (its window rebuilt from
    /// what it simulated and its goal modes drawn again, as a session's re-anchor does), as
    /// `amp_reencoded_K`; one method per K.
    #[arg(long, num_args = 1.., value_parser = clap::value_parser!(u16).range(1..=64))]
    reencoded_every: Vec<u16>,
    /// With --sim-agents: fit the kinematic baselines' noise on these scenarios (a tuning
    /// split) instead of taking 1 m/s² and 0.05 rad/s.
    #[arg(long)]
    tune_noise: Option<PathBuf>,
}

/// Seed of the bootstrap's resamples (fixed: the same scenes give the same intervals).
const BOOTSTRAP_SEED: u64 = 2026;

/// The summarised statistics, with their intervals: mAP and minFDE, mean over types at 8 s.
const STATISTICS: [Statistic; 2] = [MAP_8S, MIN_FDE_8S];
const MAP_8S: Statistic = |r| r.mean_over_types(15, |b| b.map);
const MIN_FDE_8S: Statistic = |r| r.mean_over_types(15, |b| b.min_fde);

impl Args {
    /// `submission` as it is scored: itself, or with `--joint` its joint combination by
    /// `rule`.
    fn scored(
        &self,
        submission: &pb::MotionChallengeSubmission,
        scenarios: &[pb::Scenario],
        rule: JointRule,
    ) -> pb::MotionChallengeSubmission {
        if self.joint {
            let method = format!("joint_{}_{}", rule.name(), submission.unique_method_name());
            joint_of_marginal(submission, scenarios, rule, &method)
        } else {
            submission.clone()
        }
    }
}

#[derive(Serialize)]
struct Summary {
    /// Mean over types at 8 s.
    map_8s: Option<f64>,
    min_fde_8s: Option<f64>,
    min_ade_8s: Option<f64>,
    miss_rate_8s: Option<f64>,
    /// 95% bootstrap intervals of `map_8s` and `min_fde_8s`.
    map_8s_95: Option<Interval>,
    min_fde_8s_95: Option<Interval>,
}

fn summary(report: &MetricsReport, resampled: &[Vec<f64>]) -> Summary {
    Summary {
        map_8s: MAP_8S(report),
        min_fde_8s: MIN_FDE_8S(report),
        min_ade_8s: report.mean_over_types(15, |b| b.min_ade),
        miss_rate_8s: report.mean_over_types(15, |b| b.miss_rate),
        map_8s_95: interval_of(resampled, 0),
        min_fde_8s_95: interval_of(resampled, 1),
    }
}

/// The served output minus another submission, on the same resamples.
#[derive(Serialize)]
struct Difference {
    map_8s_95: Option<Interval>,
    min_fde_8s_95: Option<Interval>,
}

/// The served trajectories with each agent's probabilities raised to 1/`temperature` and
/// renormalised.
fn tempered(predictions: &[ScenarioPrediction], temperature: f64) -> Vec<ScenarioPrediction> {
    let mut tempered = predictions.to_vec();
    for object in tempered.iter_mut().flat_map(|p| &mut p.objects) {
        temper(&mut object.fused, temperature);
    }
    tempered
}

/// One agent's probabilities raised to 1/`temperature` and renormalised.
fn temper(scored: &mut Scored, temperature: f64) {
    let powered: Vec<f64> = (scored.iter())
        .map(|(p, _)| f64::from(p.max(0.0)).powf(1.0 / temperature))
        .collect();
    let total: f64 = powered.iter().sum();
    if total > 0.0 {
        for ((p, _), powered) in scored.iter_mut().zip(&powered) {
            *p = (powered / total) as f32;
        }
    }
}

/// `[low, high]`, or `[-]` without resamples.
fn bounds(interval: Option<Interval>, digits: usize) -> String {
    interval.map_or_else(
        || "[-]".to_owned(),
        |i| format!("[{:.digits$}, {:.digits$}]", i.low, i.high),
    )
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let device = args.float.device(args.device).map_err(anyhow::Error::msg)?;
    let network = weights::load(&args.model, &device)?;
    let mut scenarios: Vec<_> = read_scenarios(&args.scenarios)?
        .into_iter()
        .step_by(args.every.max(1))
        .collect();
    if let Some(limit) = args.limit {
        scenarios.truncate(limit);
    }
    if args.sim_agents {
        return sim_agents::run(args, &network, &device, &scenarios);
    }
    let config = MetricsConfig::challenge();
    let mut scores: BTreeMap<String, ScenarioScores> = BTreeMap::new();
    let mut seconds = BTreeMap::new();
    let own_tau = network.config().fuse_tau;
    let own_nms = network.config().nms_distance;
    let own = format!("amp_tau{own_tau}");
    // The model's own settings first: its pass is the one the other submissions come from.
    let mut variants = vec![(own.clone(), own_tau, own_nms)];
    variants.extend(
        (args.fuse_taus.iter().filter(|t| **t != own_tau))
            .map(|&t| (format!("amp_tau{t}"), t, own_nms)),
    );
    variants.extend(
        (args.nms_distances.iter().filter(|d| **d != own_nms))
            .map(|&d| (format!("{own}_nms{d}"), own_tau, d)),
    );
    let mut first_predictions = None;
    for (name, tau, nms) in variants {
        let network = network.clone().with_fuse_tau(tau).with_nms_distance(nms);
        let started = Instant::now();
        let total = scenarios.len();
        let predictions = predict_scenarios(
            &network,
            &device,
            &scenarios,
            Decoding {
                batch: args.batch,
                decode_modes: args.decode_modes.unwrap_or(usize::MAX),
                // Scored on the model's own tau only, so decoded on that pass only (whose
                // seconds then include it).
                joint_rollout: (args.joint && first_predictions.is_none())
                    .then_some(JOINT_MODES_PER_RETURNED * TRAJECTORIES),
            },
            &mut |done| {
                let _ = write!(std::io::stderr(), "\r{name}: {done}/{total} scenarios ");
                let _ = std::io::stderr().flush();
            },
        )?;
        eprintln!();
        let elapsed = started.elapsed().as_secs_f64();
        seconds.insert(name.clone(), elapsed);
        let marginal = to_submission(&predictions, &name, Predicted::Served);
        let fused = args.scored(&marginal, &scenarios, JointRule::Product);
        write_submission(&args.out.join(format!("{name}.binproto")), &fused)?;
        scores.insert(name.clone(), score_scenarios(&config, &scenarios, &fused)?);
        if args.joint {
            let rule = JointRule::AvoidCollisions;
            let avoiding = args.scored(&marginal, &scenarios, rule);
            let name = format!("{name}_{}", rule.name());
            write_submission(&args.out.join(format!("{name}.binproto")), &avoiding)?;
            scores.insert(name, score_scenarios(&config, &scenarios, &avoiding)?);
        }
        if first_predictions.is_none() {
            let independent = args.scored(
                &to_submission(&predictions, "amp_independent", Predicted::OneShot),
                &scenarios,
                JointRule::Product,
            );
            write_submission(&args.out.join("amp_independent.binproto"), &independent)?;
            scores.insert(
                "amp_independent".into(),
                score_scenarios(&config, &scenarios, &independent)?,
            );
            if network.config().confidence.is_some() {
                let name = "amp_first_token";
                let unranked = args.scored(
                    &to_submission(&predictions, name, Predicted::FirstToken),
                    &scenarios,
                    JointRule::Product,
                );
                write_submission(&args.out.join(format!("{name}.binproto")), &unranked)?;
                scores.insert(
                    name.into(),
                    score_scenarios(&config, &scenarios, &unranked)?,
                );
            }
            for &temperature in &args.score_temperatures {
                let name = format!("{name}_temperature{temperature}");
                let tempered = args.scored(
                    &to_submission(
                        &tempered(&predictions, temperature),
                        &name,
                        Predicted::Served,
                    ),
                    &scenarios,
                    JointRule::Product,
                );
                write_submission(&args.out.join(format!("{name}.binproto")), &tempered)?;
                scores.insert(name, score_scenarios(&config, &scenarios, &tempered)?);
            }
            if args.joint {
                let rollout = to_joint_submission(&predictions, "amp_joint_rollout");
                write_submission(&args.out.join("amp_joint_rollout.binproto"), &rollout)?;
                scores.insert(
                    "amp_joint_rollout".into(),
                    score_scenarios(&config, &scenarios, &rollout)?,
                );
            }
            first_predictions = Some(predictions);
        }
    }
    for baseline in Baseline::all() {
        let submission = args.scored(
            &baseline.submission(&scenarios),
            &scenarios,
            JointRule::Product,
        );
        write_submission(
            &args.out.join(format!("{}.binproto", baseline.name)),
            &submission,
        )?;
        scores.insert(
            baseline.name.into(),
            score_scenarios(&config, &scenarios, &submission)?,
        );
    }
    let reports: BTreeMap<String, MetricsReport> = scores
        .iter()
        .map(|(name, s)| {
            let all: Vec<usize> = (0..s.len()).collect();
            (name.clone(), s.report(&config, &all))
        })
        .collect();
    let draws = resamples(scenarios.len(), args.bootstrap, BOOTSTRAP_SEED);
    let values: BTreeMap<&String, Vec<Vec<f64>>> = scores
        .iter()
        .map(|(name, s)| {
            let usable = if s.len() == scenarios.len() {
                &draws[..]
            } else {
                &[]
            };
            (name, resampled(s, &config, usable, &STATISTICS))
        })
        .collect();
    let columns: Vec<(&str, &MetricsReport)> = [
        own.as_str(),
        "amp_joint_rollout",
        "amp_independent",
        "ctr6",
        "cv_x6",
    ]
    .iter()
    .filter_map(|name| reports.get(*name).map(|r| (*name, r)))
    .collect();
    println!("{} scenarios scored\n", scenarios.len());
    print!("{}", comparison_table(&columns));
    println!(
        "\nmean over types at 8 s, [95% interval over {} bootstrap resamples of the scenes]:",
        args.bootstrap
    );
    let summaries: BTreeMap<&String, Summary> = reports
        .iter()
        .map(|(k, r)| (k, summary(r, values.get(k).map_or(&[][..], |v| v))))
        .collect();
    for (name, s) in &summaries {
        println!(
            "  {name:<18} mAP {:.4} {}  minFDE {:.3} {}  minADE {:.3}  MR {:.3}",
            s.map_8s.unwrap_or(f64::NAN),
            bounds(s.map_8s_95, 4),
            s.min_fde_8s.unwrap_or(f64::NAN),
            bounds(s.min_fde_8s_95, 3),
            s.min_ade_8s.unwrap_or(f64::NAN),
            s.miss_rate_8s.unwrap_or(f64::NAN)
        );
    }
    let mut differences = BTreeMap::new();
    if let Some(served) = values.get(&own) {
        println!("\n{own} minus each, paired on the same resamples (95%):");
        for (name, other) in values.iter().filter(|(n, _)| ***n != own) {
            let difference = Difference {
                map_8s_95: difference_of(served, other, 0),
                min_fde_8s_95: difference_of(served, other, 1),
            };
            println!(
                "  {name:<18} mAP {}  minFDE {}",
                bounds(difference.map_8s_95, 4),
                bounds(difference.min_fde_8s_95, 3)
            );
            differences.insert(name.to_string(), difference);
        }
    }
    let wanted: Vec<String> = if args.render.is_empty() {
        scenarios
            .iter()
            .take(2)
            .map(|s| s.scenario_id().to_owned())
            .collect()
    } else {
        args.render.clone()
    };
    if let Some(predictions) = &first_predictions {
        for id in &wanted {
            let found = scenarios
                .iter()
                .zip(predictions)
                .find(|(s, _)| s.scenario_id() == id);
            let Some((scenario, prediction)) = found else {
                eprintln!("no scenario {id} to render");
                continue;
            };
            let path = args.out.join(format!("scene-{id}.svg"));
            std::fs::write(&path, render_svg(scenario, prediction))?;
            eprintln!("rendered {}", path.display());
        }
    }
    #[derive(Serialize)]
    struct Output<'a> {
        model: String,
        scenarios: String,
        num_scenarios: usize,
        predict_seconds: &'a BTreeMap<String, f64>,
        bootstrap_resamples: usize,
        summaries: &'a BTreeMap<&'a String, Summary>,
        served_minus: &'a BTreeMap<String, Difference>,
        reports: &'a BTreeMap<String, MetricsReport>,
    }
    let output = Output {
        model: args.model.display().to_string(),
        scenarios: args.scenarios.display().to_string(),
        num_scenarios: scenarios.len(),
        predict_seconds: &seconds,
        bootstrap_resamples: args.bootstrap,
        summaries: &summaries,
        served_minus: &differences,
        reports: &reports,
    };
    std::fs::write(
        args.out.join("metrics.json"),
        serde_json::to_string_pretty(&output)?,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temperature_keeps_each_agents_order_and_total_and_moves_the_spread() {
        let scored = |ps: &[f32]| -> Scored { ps.iter().map(|&p| (p, vec![[0.0, 0.0]])).collect() };
        let probabilities = |s: &Scored| s.iter().map(|(p, _)| *p).collect::<Vec<f32>>();
        let original = scored(&[0.6, 0.3, 0.1]);
        for (temperature, sharper) in [(0.5, true), (2.0, false)] {
            let mut tempered = original.clone();
            temper(&mut tempered, temperature);
            let p = probabilities(&tempered);
            assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6, "{p:?}");
            assert!(p[0] > p[1] && p[1] > p[2], "order kept: {p:?}");
            assert_eq!(p[0] > 0.6, sharper, "T = {temperature}: {p:?}");
            assert_eq!(tempered[0].1, original[0].1, "trajectories untouched");
        }
        let mut same = original.clone();
        temper(&mut same, 1.0);
        for (a, b) in probabilities(&same).iter().zip(probabilities(&original)) {
            assert!((a - b).abs() < 1e-6);
        }
    }
}
