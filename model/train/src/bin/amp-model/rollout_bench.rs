//! `amp-model bench --rollouts R`: closed-loop rollouts of generated scenes, the engine's
//! KV-cached rollouts against the re-encoding mode (the window rebuilt and the network re-run
//! every token, as served traffic models do), back to back in one process on one network.

use amp_network::{AmpNetwork, Anchors, engine::Engine};
use amp_scene::{
    Scene,
    config::AmpConfig,
    synthetic::{SceneSize, womd_like_scene},
};
use amp_train::evaluation::{
    reencode::reencoded_rollouts,
    rollouts::{RolloutMode, RolloutSettings, cached_rollouts},
};
use serde::Serialize;

use crate::bench::{Args, Timing, device, peak_rss_mib, time};

/// The figures of one rollout shape.
#[derive(Debug, Serialize)]
pub(crate) struct RolloutReport {
    config: String,
    device: String,
    float: &'static str,
    polylines: usize,
    /// Simulated agents per scene (every other of the 64 context agents is held).
    agents: usize,
    rollouts: usize,
    /// Future tokens each rollout decodes (5 states of 0.1 s each).
    horizon_tokens: usize,
    /// One scene's rollouts, start to horizon.
    cached: Timing,
    reencoded: Timing,
    /// Re-encoded time over cached time (medians).
    speedup: f64,
    cached_scenes_per_minute: f64,
    reencoded_scenes_per_minute: f64,
    /// Peak resident memory of the process once both ran.
    peak_rss_mib: f64,
}

/// What one rollout report measures.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RolloutShape<'a> {
    pub config: &'a AmpConfig,
    pub device: &'a str,
    pub polylines: usize,
    pub agents: usize,
    pub rollouts: usize,
}

pub(crate) fn measure(args: &Args, shape: RolloutShape<'_>) -> anyhow::Result<RolloutReport> {
    let config = shape.config;
    let device = device(shape.device, args.float)?;
    device.seed(7);
    let network = AmpNetwork::new(config, &Anchors::spread(config), &device);
    let engine = Engine::new(&network, device.clone());
    let mut scene: Scene = womd_like_scene(
        11,
        SceneSize {
            focal: shape.agents,
            others: 64,
            polylines: shape.polylines,
        },
    );
    scene.focal = (0..shape.agents).collect();
    let scenes = [scene];
    let horizon = args
        .horizon
        .unwrap_or(config.future_tokens)
        .clamp(1, config.future_tokens);
    let settings = RolloutSettings {
        rollouts: shape.rollouts,
        seed: 0,
        temperature: 1.0,
        horizon,
        batch: 1,
        mode: RolloutMode::Cached,
        window_tokens: 1,
    };
    let (w, r) = (args.warmup, args.runs);
    let cached = time(w, r, || {
        cached_rollouts(&engine, config, &scenes, settings)
            .map(|_| ())
            .map_err(Into::into)
    })?;
    let reencoded = time(w, r, || {
        reencoded_rollouts(&engine, config, &scenes, settings)
            .map(|_| ())
            .map_err(Into::into)
    })?;
    Ok(RolloutReport {
        config: config.name.clone(),
        device: shape.device.to_owned(),
        float: args.float.name(),
        polylines: shape.polylines,
        agents: shape.agents,
        rollouts: shape.rollouts,
        horizon_tokens: horizon,
        speedup: reencoded.median_ms / cached.median_ms,
        cached_scenes_per_minute: 60e3 / cached.median_ms,
        reencoded_scenes_per_minute: 60e3 / reencoded.median_ms,
        cached,
        reencoded,
        peak_rss_mib: peak_rss_mib(),
    })
}

pub(crate) fn print_text(r: &RolloutReport) {
    println!(
        "{} on {} in {} ({} polylines; {} agents x {} rollouts x {} tokens):",
        r.config, r.device, r.float, r.polylines, r.agents, r.rollouts, r.horizon_tokens
    );
    let t = |t: &Timing| format!("{:.1} ms [{:.1}-{:.1}]", t.median_ms, t.min_ms, t.max_ms);
    println!(
        "  KV-cached {} ({:.2} scenes/min), re-encoded {} ({:.2} scenes/min): {:.2}x, peak RSS {:.0} MiB",
        t(&r.cached),
        r.cached_scenes_per_minute,
        t(&r.reencoded),
        r.reencoded_scenes_per_minute,
        r.speedup,
        r.peak_rss_mib
    );
}
