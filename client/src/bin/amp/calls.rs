//! `amp predict`, `amp rollout`, `amp put-map` and `amp info`: one call each, printed for
//! people or as JSON.

use std::path::PathBuf;

use amp_client::{
    Client, RolloutEvent, StreamEvent, ask_joint, request_from_scenario, rollout_from_scenario,
};
use amp_proto::amp::v1 as api;
use amp_womd::{pb, read_scenarios};
use anyhow::{Context, bail};
use futures::StreamExt;

use crate::out::outln;

/// Which scenario of which file.
#[derive(Debug, clap::Args)]
pub(crate) struct ScenarioArgs {
    /// A WOMD Scenario TFRecord file.
    #[arg(long)]
    scenario: PathBuf,
    /// Which record of the file (0-based).
    #[arg(long, default_value_t = 0)]
    index: usize,
}

impl ScenarioArgs {
    pub(crate) fn read(&self) -> anyhow::Result<pb::Scenario> {
        let mut scenarios = read_scenarios(&self.scenario)?;
        if self.index >= scenarios.len() {
            bail!(
                "--index {} is out of range: {} holds {} scenarios",
                self.index,
                self.scenario.display(),
                scenarios.len()
            );
        }
        Ok(scenarios.swap_remove(self.index))
    }
}

#[derive(Debug, clap::Args)]
pub(crate) struct PredictArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Stream: print every decoded step as it arrives, then the prediction.
    #[arg(long)]
    stream: bool,
    /// Print proto3 JSON (one document per line when streaming) instead of a summary.
    #[arg(long)]
    json: bool,
    /// Send the scene with `mapId` instead of its map (put it first with `amp put-map`).
    #[arg(long)]
    map_id: Option<String>,
    /// Future tokens to decode (0.5 s each), 1 to 16; the server's default when absent.
    #[arg(long)]
    horizon_tokens: Option<u32>,
    /// Trajectories per focal agent, 1 to 6.
    #[arg(long)]
    trajectories: Option<u32>,
    /// Goal modes to decode per focal agent (the best at the first token), from the
    /// trajectories asked for to 64; the server's default when absent.
    #[arg(long)]
    decode_modes: Option<u32>,
    /// Also predict these two agents jointly (`A,B`: agent ids, made focal if they are not):
    /// the answer adds their joint futures.
    #[arg(long, value_parser = agent_pair)]
    joint: Option<(i32, i32)>,
}

/// `A,B` as two agent ids.
fn agent_pair(text: &str) -> Result<(i32, i32), String> {
    let (a, b) = text
        .split_once(',')
        .ok_or_else(|| format!("expected two agent ids as A,B, got {text:?}"))?;
    let id = |s: &str| {
        s.trim()
            .parse::<i32>()
            .map_err(|e| format!("{s:?} is not an agent id: {e}"))
    };
    Ok((id(a)?, id(b)?))
}

pub(crate) async fn predict(client: &Client, args: &PredictArgs) -> anyhow::Result<()> {
    let options = api::PredictOptions {
        num_trajectories: args.trajectories,
        horizon_tokens: args.horizon_tokens,
        step_modes: api::StepModes::Top.into(),
        decode_modes: args.decode_modes,
        joint: Vec::new(),
    };
    let mut request = request_from_scenario(&args.scenario.read()?, Some(options))?;
    if let Some((first, second)) = args.joint {
        ask_joint(&mut request, first, second);
    }
    if let (Some(id), Some(scene)) = (&args.map_id, request.scene.as_mut()) {
        scene.map_source = Some(api::scene::MapSource::MapId(id.clone()));
    }
    if !args.stream {
        let prediction = client.predict(request).await?;
        return print_prediction(&prediction, args.json);
    }
    let mut stream = client.predict_stream(request).await?;
    while let Some(event) = stream.next().await {
        match event? {
            StreamEvent::Step(step) if args.json => outln!("{}", serde_json::to_string(&step)?),
            StreamEvent::Step(step) => outln!(
                "step {:2} ({:.1}-{:.1} s): {} agents",
                step.token_index,
                step.t_start,
                step.t_end,
                step.agents.len()
            ),
            StreamEvent::Prediction(prediction) => print_prediction(&prediction, args.json)?,
        }
    }
    Ok(())
}

fn print_prediction(prediction: &api::Prediction, json: bool) -> anyhow::Result<()> {
    if json {
        outln!("{}", serde_json::to_string(prediction)?);
        return Ok(());
    }
    outln!("scene {}", prediction.scene_id);
    for agent in &prediction.agents {
        outln!("  agent {}", agent.agent_id);
        for t in &agent.trajectories {
            let end = t.states.last().map_or((0.0, 0.0), |p| (p.x, p.y));
            outln!(
                "    p={:.3} mode {:2}: {} states, ends at ({:.1}, {:.1})",
                t.probability,
                t.mode,
                t.states.len(),
                end.0,
                end.1
            );
        }
    }
    for joint in &prediction.joint {
        let pair = joint.pair.unwrap_or_default();
        outln!("  joint {} + {}", pair.first_agent_id, pair.second_agent_id);
        for t in &joint.trajectories {
            let modes: Vec<String> = t.agents.iter().map(|a| a.mode.to_string()).collect();
            outln!("    p={:.3} modes {}", t.probability, modes.join(" + "));
        }
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub(crate) struct RolloutArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Stream: print every decoded step of every rollout as it arrives, then the rollouts.
    #[arg(long)]
    stream: bool,
    /// Print proto3 JSON (one document per line when streaming) instead of a summary.
    #[arg(long)]
    json: bool,
    /// Send the scene with `mapId` instead of its map (put it first with `amp put-map`).
    #[arg(long)]
    map_id: Option<String>,
    /// Rollouts, 1 to 64; the server's default (32) when absent.
    #[arg(long)]
    rollouts: Option<u32>,
    /// Future tokens to decode (0.5 s each), 1 to 16; 16 when absent.
    #[arg(long)]
    horizon_tokens: Option<u32>,
    /// Seed of the goal-mode draws: the same seed gives the same rollouts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Temperature of the draws (1: the model's probabilities).
    #[arg(long)]
    temperature: Option<f64>,
    /// The agents the model drives (ids, comma-separated); every agent valid now of a
    /// vehicle, pedestrian or cyclist type when absent.
    #[arg(long, value_delimiter = ',')]
    agents: Vec<i32>,
}

pub(crate) async fn rollout(client: &Client, args: &RolloutArgs) -> anyhow::Result<()> {
    let options = api::RolloutOptions {
        rollouts: args.rollouts,
        horizon_tokens: args.horizon_tokens,
        seed: args.seed,
        temperature: args.temperature,
    };
    let mut request = rollout_from_scenario(&args.scenario.read()?, Some(options))?;
    if let Some(scene) = request.scene.as_mut() {
        scene.focal_agent_ids = args.agents.clone();
        if let Some(id) = &args.map_id {
            scene.map_source = Some(api::scene::MapSource::MapId(id.clone()));
        }
    }
    if !args.stream {
        let result = client.rollout(request).await?;
        return print_rollouts(&result, args.json);
    }
    let mut stream = client.rollout_stream(request).await?;
    while let Some(event) = stream.next().await {
        match event? {
            RolloutEvent::Step(step) if args.json => outln!("{}", serde_json::to_string(&step)?),
            RolloutEvent::Step(step) => outln!(
                "step {:2} ({:.1}-{:.1} s): {} rollouts of {} agents",
                step.token_index,
                step.t_start,
                step.t_end,
                step.rollouts.len(),
                step.rollouts.first().map_or(0, |r| r.agents.len())
            ),
            RolloutEvent::Result(result) => print_rollouts(&result, args.json)?,
        }
    }
    Ok(())
}

fn print_rollouts(result: &api::RolloutResult, json: bool) -> anyhow::Result<()> {
    if json {
        outln!("{}", serde_json::to_string(result)?);
        return Ok(());
    }
    let timing = result.timing.unwrap_or_default();
    outln!(
        "scene {}: {} rollouts in {:.0} ms",
        result.scene_id,
        result.rollouts.len(),
        timing.total_ms
    );
    for rollout in &result.rollouts {
        let states = rollout.agents.first().map_or(0, |a| a.states.len());
        let modes: Vec<String> = rollout.agents.iter().map(|a| a.mode.to_string()).collect();
        outln!(
            "  rollout {:2}: {} agents x {states} states, modes {}",
            rollout.rollout,
            rollout.agents.len(),
            modes.join(" ")
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub(crate) struct PutMapArgs {
    /// The id later scenes name it by: 1 to 128 characters of [A-Za-z0-9._-].
    #[arg(long)]
    id: String,
    /// The scenario whose map to upload.
    #[command(flatten)]
    scenario: ScenarioArgs,
}

pub(crate) async fn put_map(client: &Client, args: &PutMapArgs) -> anyhow::Result<()> {
    let request = request_from_scenario(&args.scenario.read()?, None)?;
    let Some(api::scene::MapSource::Map(map)) = request.scene.and_then(|s| s.map_source) else {
        bail!("the scenario has no map");
    };
    let reply = client.put_map(&args.id, map).await?;
    outln!("map {} stored: {} tokens", reply.map_id, reply.tokens);
    Ok(())
}

#[derive(Debug, clap::Args)]
pub(crate) struct InfoArgs {
    /// Print proto3 JSON.
    #[arg(long)]
    json: bool,
}

pub(crate) async fn info(client: &Client, args: &InfoArgs) -> anyhow::Result<()> {
    let info = client.model_info().await?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(());
    }
    let preset = info.config.as_ref().map_or("unknown", |c| c.name.as_str());
    outln!(
        "model {} ({preset} config, {} parameters): {} history steps, up to {} tokens of {} steps, {} modes, {} trajectories",
        info.name,
        info.parameters,
        info.history_steps,
        info.max_horizon_tokens,
        info.steps_per_token,
        info.modes,
        info.max_trajectories
    );
    let limits = info.limits.context("the server sent no limits")?;
    outln!("limits: {}", serde_json::to_string(&limits)?);
    Ok(())
}
