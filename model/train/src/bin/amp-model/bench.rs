//! `amp-model bench [--json]`: the inference benchmark the team optimises against.
//!
//! Random weights (speed does not depend on their values) on generated WOMD-like scenes. Every
//! figure is the median of `--runs` timed repetitions after `--warmup` untimed ones, with the
//! spread (min and max) beside it. Two shapes matter: the full WOMD task (8 focal agents, 16
//! tokens) and the simulator tick (`--focal 1,4 --horizon 4`), where only batching across
//! requests fills the machine. `--rollouts R` measures closed-loop rollouts instead
//! ([`crate::rollout_bench`]): `--focal` agents, R rollouts, `--horizon` tokens.

use std::time::Instant;

use amp_network::{
    AmpNetwork, Anchors,
    devices::{DeviceChoice, Precision},
    engine::{DecodeRequest, Engine, SceneState},
    flops::{SceneShape, scene_flops},
};
use amp_scene::{
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
    tokens::SceneTokens,
};
use anyhow::{Context, bail};
use burn::{module::Module, prelude::Device};
use serde::Serialize;

use crate::rollout_bench;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Model configs to measure.
    #[arg(long, value_delimiter = ',', default_value = "small,paper")]
    configs: Vec<String>,
    /// Devices to measure on.
    #[arg(long, value_delimiter = ',', default_value = "flex,ndarray")]
    devices: Vec<String>,
    /// Float type the devices compute in: f32, f16 or bf16 (one per process: a device's type
    /// is set before its first tensor).
    #[arg(long, value_parser = Precision::parse, default_value = "f32")]
    pub(crate) float: Precision,
    /// Polylines per generated scene (each run of the benchmark per value).
    #[arg(long, value_delimiter = ',', default_value = "256,768")]
    polylines: Vec<usize>,
    /// Focal agents per scene (each run of the benchmark per value; a simulator tick has 1-4;
    /// with `--rollouts`, the simulated agents).
    #[arg(long, value_delimiter = ',', default_value = "8")]
    focal: Vec<usize>,
    /// Future tokens decoded per scene [default: the model's whole horizon; a tick: 4].
    #[arg(long)]
    pub(crate) horizon: Option<usize>,
    /// Measure closed-loop rollouts of every focal agent instead, this many per scene: the
    /// KV-cached engine against the re-encoding mode, back to back (`--batches` and
    /// `--decode-modes` do not apply).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
    rollouts: Option<u16>,
    /// Goal modes decoded per focal agent (each run of the benchmark per value) [default: all].
    #[arg(long, value_delimiter = ',')]
    decode_modes: Vec<usize>,
    /// Scenes in flight together for the decode-step and throughput figures.
    #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
    batches: Vec<usize>,
    /// Map token encodings the engine keeps across prefills, as the server does (its
    /// `--map-token-cache`); every repetition resends the same scenes, as a simulator resends
    /// its roads each tick, so after the first all are found (GFLOP/s still count the
    /// encoding it saves) [default: 0, none kept: every prefill encodes its map].
    #[arg(long, default_value_t = 0)]
    map_token_cache: usize,
    /// Timed repetitions per figure.
    #[arg(long, default_value_t = 5)]
    pub(crate) runs: usize,
    /// Untimed repetitions before them.
    #[arg(long, default_value_t = 1)]
    pub(crate) warmup: usize,
    /// Print one JSON document instead of text.
    #[arg(long)]
    json: bool,
}

/// Median and spread of repeated timings, milliseconds.
#[derive(Clone, Copy, Debug, Serialize)]
pub(crate) struct Timing {
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

pub(crate) fn time(
    warmup: usize,
    runs: usize,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Timing> {
    for _ in 0..warmup {
        f()?;
    }
    let mut samples = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        f()?;
        samples.push(start.elapsed().as_secs_f64() * 1e3);
    }
    samples.sort_by(f64::total_cmp);
    Ok(Timing {
        median_ms: samples[samples.len() / 2],
        min_ms: samples[0],
        max_ms: samples[samples.len() - 1],
    })
}

/// The figures of one batch size: `scenes` in flight from admission to the horizon.
#[derive(Debug, Serialize)]
struct BatchTiming {
    scenes: usize,
    /// One decode step of all of them, mid-sequence.
    step: Timing,
    /// All of them from admission to the horizon.
    whole: Timing,
    /// Scenes (requests: ticks, for the tick shape) completed per second.
    scenes_per_second: f64,
    /// Against one scene alone.
    batching_gain: f64,
    achieved_gflops: f64,
    /// Peak resident memory of the process once this batch size ran.
    peak_rss_mib: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    config: String,
    device: String,
    float: &'static str,
    polylines: usize,
    parameters: usize,
    map_tokens: usize,
    context_agent_tokens: usize,
    focal_agents: usize,
    horizon_tokens: usize,
    decode_modes: usize,
    prefill: Timing,
    batches: Vec<BatchTiming>,
    gflop_per_scene: f64,
    gflop_per_scene_prefill: f64,
    /// Map tokens found in and encoded for the map token cache over the whole run.
    map_cache_hits: u64,
    map_cache_misses: u64,
}

pub(crate) fn device(name: &str, float: Precision) -> anyhow::Result<Device> {
    let choice = DeviceChoice::parse(name).map_err(anyhow::Error::msg)?;
    float.device(choice).map_err(anyhow::Error::msg)
}

/// Peak resident memory of this process so far (VmHWM), MiB.
pub(crate) fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(str::to_owned)
        })
        .and_then(|l| {
            l.split_whitespace()
                .nth(1)
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Runs `scenes` from admission to their horizon, all in one batch.
fn run_scenes(engine: &Engine<'_>, scenes: &[DecodeRequest<'_>]) -> anyhow::Result<()> {
    let mut states: Vec<SceneState> = engine
        .prefill(scenes)?
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    engine.decode_to_end(&mut states)?;
    Ok(())
}

/// What one report measures.
#[derive(Clone, Copy, Debug)]
struct Shape<'a> {
    config: &'a AmpConfig,
    device: &'a str,
    polylines: usize,
    focal: usize,
    decode_modes: usize,
}

fn measure(args: &Args, shape: Shape<'_>) -> anyhow::Result<Report> {
    let config = shape.config;
    let device = device(shape.device, args.float)?;
    device.seed(7);
    let network = AmpNetwork::new(config, &Anchors::spread(config), &device);
    let engine = Engine::new(&network, device.clone()).with_map_cache(args.map_token_cache);
    let size = SceneSize {
        focal: shape.focal,
        others: 64,
        polylines: shape.polylines,
    };
    let most = args.batches.iter().copied().max().unwrap_or(1).max(1);
    let tokens: Vec<SceneTokens> = (0..most as u64)
        .map(|seed| {
            let scene = womd_like_scene(seed, size);
            SceneTokens::new(&scene, &scene.map, config)
        })
        .collect();
    let horizon = args
        .horizon
        .unwrap_or(config.future_tokens)
        .clamp(1, config.future_tokens);
    let requests: Vec<DecodeRequest<'_>> = tokens
        .iter()
        .map(|t| DecodeRequest::new(config, t, horizon).with_decode_modes(shape.decode_modes))
        .collect();
    let (w, r) = (args.warmup, args.runs);
    let scene_shape = SceneShape {
        map_tokens: tokens[0].map.len(),
        agent_tokens: tokens[0].context_agents.len(),
        focal: tokens[0].focal.len(),
        decode_modes: shape.decode_modes,
    };
    let flops = scene_flops(config, scene_shape, horizon);

    let prefill = time(w, r, || {
        engine
            .prefill(&requests[..1])
            .map(|_| ())
            .map_err(Into::into)
    })?;
    let mut batches: Vec<BatchTiming> = Vec::new();
    for &b in &args.batches {
        let batch = &requests[..b.clamp(1, most)];
        let mut states: Vec<SceneState> =
            engine.prefill(batch)?.into_iter().map(|(s, _)| s).collect();
        let step = time(w, r, || {
            // Keep measuring mid-sequence: restart a scene that would finish.
            if states.iter().any(|s| s.produced() + 1 >= s.horizon()) {
                states = engine.prefill(batch)?.into_iter().map(|(s, _)| s).collect();
            }
            let mut refs: Vec<&mut SceneState> = states.iter_mut().collect();
            engine.step(&mut refs)?;
            Ok(())
        })?;
        let whole = time(w, r, || run_scenes(&engine, batch))?;
        let seconds = whole.median_ms / 1e3;
        let scenes_per_second = batch.len() as f64 / seconds;
        let alone = batches
            .first()
            .map_or(scenes_per_second, |a| a.scenes_per_second);
        batches.push(BatchTiming {
            scenes: batch.len(),
            step,
            whole,
            scenes_per_second,
            batching_gain: scenes_per_second / alone,
            achieved_gflops: flops.total() * batch.len() as f64 / 1e9 / seconds,
            peak_rss_mib: peak_rss_mib(),
        });
    }
    let cache = engine.map_cache_stats().unwrap_or_default();
    Ok(Report {
        config: config.name.clone(),
        device: shape.device.to_owned(),
        float: args.float.name(),
        polylines: shape.polylines,
        parameters: network.num_params(),
        map_tokens: scene_shape.map_tokens,
        context_agent_tokens: scene_shape.agent_tokens,
        focal_agents: scene_shape.focal,
        horizon_tokens: horizon,
        decode_modes: shape.decode_modes.clamp(1, config.modes),
        prefill,
        batches,
        gflop_per_scene: flops.total() / 1e9,
        gflop_per_scene_prefill: flops.prefill / 1e9,
        map_cache_hits: cache.hits,
        map_cache_misses: cache.misses,
    })
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    if let Some(rollouts) = args.rollouts {
        return run_rollouts(args, usize::from(rollouts));
    }
    let mut reports = Vec::new();
    for name in &args.configs {
        let config = AmpConfig::preset(name)
            .with_context(|| format!("unknown config {name:?}: expected tiny, small or paper"))?;
        let decode_modes = if args.decode_modes.is_empty() {
            vec![config.modes]
        } else {
            args.decode_modes.clone()
        };
        for device in &args.devices {
            for &polylines in &args.polylines {
                for &focal in &args.focal {
                    if !(1..=amp_scene::MAX_FOCAL_AGENTS).contains(&focal) {
                        bail!(
                            "--focal must be in 1..={}, got {focal}",
                            amp_scene::MAX_FOCAL_AGENTS
                        );
                    }
                    for &modes in &decode_modes {
                        let shape = Shape {
                            config: &config,
                            device,
                            polylines,
                            focal,
                            decode_modes: modes,
                        };
                        let report = measure(args, shape)?;
                        if !args.json {
                            print_text(&report);
                        }
                        reports.push(report);
                    }
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    }
    Ok(())
}

/// Every rollout shape of `args`, `rollouts` per scene.
fn run_rollouts(args: &Args, rollouts: usize) -> anyhow::Result<()> {
    let mut reports = Vec::new();
    for name in &args.configs {
        let config = AmpConfig::preset(name)
            .with_context(|| format!("unknown config {name:?}: expected tiny, small or paper"))?;
        for device in &args.devices {
            for &polylines in &args.polylines {
                for &agents in &args.focal {
                    if !(1..=amp_scene::MAX_SIMULATED_AGENTS).contains(&agents) {
                        bail!(
                            "--focal with --rollouts must be in 1..={}, got {agents}",
                            amp_scene::MAX_SIMULATED_AGENTS
                        );
                    }
                    let shape = rollout_bench::RolloutShape {
                        config: &config,
                        device,
                        polylines,
                        agents,
                        rollouts,
                    };
                    let report = rollout_bench::measure(args, shape)?;
                    if !args.json {
                        rollout_bench::print_text(&report);
                    }
                    reports.push(report);
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    }
    Ok(())
}

fn print_text(r: &Report) {
    println!(
        "{} on {} in {} ({} polylines -> {} map tokens, {} agent tokens; {} focal x {} modes x {} tokens): {} parameters",
        r.config,
        r.device,
        r.float,
        r.polylines,
        r.map_tokens,
        r.context_agent_tokens,
        r.focal_agents,
        r.decode_modes,
        r.horizon_tokens,
        r.parameters
    );
    let t = |t: &Timing| format!("{:.1} ms [{:.1}-{:.1}]", t.median_ms, t.min_ms, t.max_ms);
    println!("  prefill {}", t(&r.prefill));
    for b in &r.batches {
        println!(
            "  {:>2} in flight: decode step {}, whole {}, {:.2} scenes/s ({:.2}x alone), {:.1} GFLOP/s, peak RSS {:.0} MiB",
            b.scenes,
            t(&b.step),
            t(&b.whole),
            b.scenes_per_second,
            b.batching_gain,
            b.achieved_gflops,
            b.peak_rss_mib
        );
    }
    println!(
        "  {:.2} GFLOP per scene ({:.2} prefill)",
        r.gflop_per_scene, r.gflop_per_scene_prefill
    );
    if r.map_cache_hits + r.map_cache_misses > 0 {
        println!(
            "  map token cache: {} found, {} encoded",
            r.map_cache_hits, r.map_cache_misses
        );
    }
}
