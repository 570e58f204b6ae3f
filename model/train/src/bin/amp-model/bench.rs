//! `amp-model bench [--json]`: the inference benchmark the team optimises against.
//!
//! Random weights (speed does not depend on their values) on generated WOMD-like scenes. Every
//! figure is the median of `--runs` timed repetitions after `--warmup` untimed ones, with the
//! spread (min and max) beside it.

use std::time::Instant;

use amp_network::{
    AmpNetwork, Anchors,
    engine::{Engine, SceneState},
    flops::{SceneShape, scene_flops},
};
use amp_scene::{
    SceneMap,
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
    tokens::SceneTokens,
};
use anyhow::{Context, bail};
use burn::{module::Module, prelude::Device};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Model configs to measure.
    #[arg(long, value_delimiter = ',', default_value = "small,paper")]
    configs: Vec<String>,
    /// Devices to measure on.
    #[arg(long, value_delimiter = ',', default_value = "flex,ndarray")]
    devices: Vec<String>,
    /// Polylines per generated scene (each run of the benchmark per value).
    #[arg(long, value_delimiter = ',', default_value = "256,768")]
    polylines: Vec<usize>,
    /// Scenes per batch for the decode-step and throughput figures.
    #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
    batches: Vec<usize>,
    /// Timed repetitions per figure.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Untimed repetitions before them.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Print one JSON document instead of text.
    #[arg(long)]
    json: bool,
}

/// Median and spread of repeated timings, milliseconds.
#[derive(Clone, Copy, Debug, Serialize)]
struct Timing {
    median_ms: f64,
    min_ms: f64,
    max_ms: f64,
}

fn time(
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

#[derive(Debug, Serialize)]
struct StepTiming {
    scenes: usize,
    step: Timing,
}

#[derive(Debug, Serialize)]
struct Report {
    config: String,
    device: String,
    polylines: usize,
    parameters: usize,
    map_tokens: usize,
    context_agent_tokens: usize,
    focal_agents: usize,
    prefill: Timing,
    decode_step: Vec<StepTiming>,
    whole_scene: Timing,
    scenes_per_second: Vec<(usize, f64)>,
    gflop_per_scene: f64,
    gflop_per_scene_prefill: f64,
    achieved_gflops: f64,
    peak_rss_mib: f64,
}

fn device(name: &str) -> anyhow::Result<Device> {
    match name {
        "flex" => Ok(Device::flex()),
        #[allow(deprecated)]
        "ndarray" => Ok(Device::ndarray()),
        other => bail!("unknown device {other:?}: expected flex or ndarray"),
    }
}

/// Peak resident memory of this process so far (VmHWM), MiB.
fn peak_rss_mib() -> f64 {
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

/// Runs `scenes` from admission to the full horizon, all in one batch.
fn run_scenes(engine: &Engine<'_>, scenes: &[&SceneTokens], horizon: usize) -> anyhow::Result<()> {
    let admitted: Vec<(&SceneTokens, usize)> = scenes.iter().map(|s| (*s, horizon)).collect();
    let mut states: Vec<SceneState> = engine
        .prefill(&admitted)?
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    while states.iter().any(|s| !s.is_finished()) {
        let mut refs: Vec<&mut SceneState> = states.iter_mut().collect();
        engine.step(&mut refs)?;
    }
    Ok(())
}

fn measure(
    args: &Args,
    config: &AmpConfig,
    device_name: &str,
    polylines: usize,
) -> anyhow::Result<Report> {
    let device = device(device_name)?;
    device.seed(7);
    let network = AmpNetwork::new(config, &Anchors::spread(config), &device);
    let engine = Engine::new(&network, device.clone());
    let size = SceneSize {
        focal: 8,
        others: 64,
        polylines,
    };
    let most = args.batches.iter().copied().max().unwrap_or(1).max(1);
    let tokens: Vec<SceneTokens> = (0..most as u64)
        .map(|seed| {
            let scene = womd_like_scene(seed, size);
            let SceneMap::Inline(map) = &scene.map else {
                unreachable!("generated scenes carry their map")
            };
            SceneTokens::new(&scene, map, config)
        })
        .collect();
    let horizon = config.future_tokens;
    let (w, r) = (args.warmup, args.runs);

    let prefill = time(w, r, || {
        engine
            .prefill(&[(&tokens[0], horizon)])
            .map(|_| ())
            .map_err(Into::into)
    })?;
    let mut decode_step = Vec::new();
    for &b in &args.batches {
        let batch: Vec<(&SceneTokens, usize)> = tokens[..b].iter().map(|t| (t, horizon)).collect();
        let mut states: Vec<SceneState> = engine
            .prefill(&batch)?
            .into_iter()
            .map(|(s, _)| s)
            .collect();
        let step = time(w, r, || {
            // Keep measuring mid-sequence: restart a scene that would finish.
            if states.iter().any(|s| s.produced() + 1 >= s.horizon()) {
                states = engine
                    .prefill(&batch)?
                    .into_iter()
                    .map(|(s, _)| s)
                    .collect();
            }
            let mut refs: Vec<&mut SceneState> = states.iter_mut().collect();
            engine.step(&mut refs)?;
            Ok(())
        })?;
        decode_step.push(StepTiming { scenes: b, step });
    }
    let whole_scene = time(w, r, || run_scenes(&engine, &[&tokens[0]], horizon))?;
    let mut scenes_per_second = vec![(1, 1e3 / whole_scene.median_ms)];
    if most > 1 {
        let all: Vec<&SceneTokens> = tokens.iter().collect();
        let batch = time(w, r, || run_scenes(&engine, &all, horizon))?;
        scenes_per_second.push((most, most as f64 * 1e3 / batch.median_ms));
    }
    let shape = SceneShape {
        map_tokens: tokens[0].map.len(),
        agent_tokens: tokens[0].context_agents.len(),
        focal: tokens[0].focal.len(),
    };
    let flops = scene_flops(config, shape, horizon);
    Ok(Report {
        config: config.name.clone(),
        device: device_name.to_owned(),
        polylines,
        parameters: network.num_params(),
        map_tokens: shape.map_tokens,
        context_agent_tokens: shape.agent_tokens,
        focal_agents: shape.focal,
        prefill,
        decode_step,
        whole_scene,
        scenes_per_second,
        gflop_per_scene: flops.total() / 1e9,
        gflop_per_scene_prefill: flops.prefill / 1e9,
        achieved_gflops: flops.total() / 1e9 / (whole_scene.median_ms / 1e3),
        peak_rss_mib: peak_rss_mib(),
    })
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let mut reports = Vec::new();
    for name in &args.configs {
        let config = AmpConfig::preset(name)
            .with_context(|| format!("unknown config {name:?}: expected tiny, small or paper"))?;
        for device in &args.devices {
            for &polylines in &args.polylines {
                let report = measure(args, &config, device, polylines)?;
                if !args.json {
                    print_text(&report);
                }
                reports.push(report);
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
        "{} on {} ({} polylines -> {} map tokens, {} agent tokens, {} focal): {} parameters",
        r.config,
        r.device,
        r.polylines,
        r.map_tokens,
        r.context_agent_tokens,
        r.focal_agents,
        r.parameters
    );
    let t = |t: &Timing| format!("{:.1} ms [{:.1}-{:.1}]", t.median_ms, t.min_ms, t.max_ms);
    println!("  prefill {}", t(&r.prefill));
    for s in &r.decode_step {
        println!("  decode step, {} scenes: {}", s.scenes, t(&s.step));
    }
    println!("  whole scene {}", t(&r.whole_scene));
    for (n, rate) in &r.scenes_per_second {
        println!("  {rate:.2} scenes/s with {n} concurrent");
    }
    println!(
        "  {:.1} GFLOP per scene ({:.1} prefill), {:.1} GFLOP/s achieved, peak RSS {:.0} MiB",
        r.gflop_per_scene, r.gflop_per_scene_prefill, r.achieved_gflops, r.peak_rss_mib
    );
}
