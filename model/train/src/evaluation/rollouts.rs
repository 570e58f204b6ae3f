//! Closed-loop rollouts of whole scenarios by the model, as a Sim Agents Challenge submission:
//! every agent valid at the current step is a focal agent, decoded jointly with the others of
//! its rollout for the full 8 s.

use burn::prelude::*;

use super::{EvalError, reencode::reencoded_rollouts};
use amp_network::{
    AmpNetwork,
    engine::{DecodePlan, DecodeRequest, Engine, SceneState, Trajectory},
};
use amp_scene::{Scene, config::AmpConfig, tokens::SceneTokens};
use amp_womd::{
    pb, scenario_to_scene,
    sim_agents::{CURRENT_STEP, FUTURE_STEPS, simulated_tracks},
};

/// How scenarios are rolled out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutSettings {
    /// Rollouts per scenario.
    pub rollouts: usize,
    /// Seed of the goal-mode draws.
    pub seed: u64,
    /// Temperature of the goal-mode draws.
    pub temperature: f64,
    /// Future tokens each rollout decodes (clamped to 1 ..= the model's; a submission needs
    /// all of them: shorter rollouts hold their last pose to 8 s).
    pub horizon: usize,
    /// Scenes per engine call.
    pub batch: usize,
    /// How the rollouts are decoded.
    pub mode: RolloutMode,
    /// In [`RolloutMode::Reencoded`], the tokens each rebuilt window decodes before the next
    /// rebuild: 1 as served traffic models do, 16 (the model's whole horizon) as a session
    /// between re-anchors. The other modes ignore it.
    pub window_tokens: usize,
}

/// How closed-loop rollouts are decoded: the engine's way and its two measured ablations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum RolloutMode {
    /// KV-cached: the observed prefix and the map encoded once, each simulated token once.
    #[default]
    Cached,
    /// Agents blind to each other's simulated tokens (they still see the observed history).
    Independent,
    /// The history window rebuilt and the network re-run every token, as served traffic
    /// models do, or every [`RolloutSettings::window_tokens`] ([`super::reencode`]).
    Reencoded,
}

impl RolloutSettings {
    /// `plan` decoding `count` of these rollouts (independent ones in that mode).
    pub fn plan(&self, plan: DecodePlan, count: usize) -> DecodePlan {
        let plan = plan.with_rollouts(count, self.seed, self.temperature);
        if self.mode == RolloutMode::Independent {
            plan.independent()
        } else {
            plan
        }
    }
}

/// The rollouts of every scenario; `progress` is told how many scenarios are done. Agents the
/// model cannot move (valid now, but not a vehicle, pedestrian or cyclist) hold their pose.
pub fn rollout_scenarios(
    network: &AmpNetwork,
    device: &Device,
    scenarios: &[pb::Scenario],
    settings: RolloutSettings,
    progress: &mut dyn FnMut(usize),
) -> Result<Vec<pb::ScenarioRollouts>, EvalError> {
    let config = network.config();
    let chunking = super::chunking(config);
    let engine = Engine::new(network, device.clone());
    let mut out = Vec::with_capacity(scenarios.len());
    for group in scenarios.chunks(settings.batch.max(1)) {
        let mut scenes = Vec::with_capacity(group.len());
        for scenario in group {
            let mut scene = scenario_to_scene(scenario, &chunking)?;
            scene.focal = (0..scene.agents.len())
                .filter(|&a| scene.agents[a].is_drivable())
                .collect();
            scenes.push(scene);
        }
        let decoded = match settings.mode {
            RolloutMode::Reencoded => reencoded_rollouts(&engine, config, &scenes, settings)?,
            RolloutMode::Cached | RolloutMode::Independent => {
                cached_rollouts(&engine, config, &scenes, settings)?
            }
        };
        for ((scenario, scene), decoded) in group.iter().zip(&scenes).zip(&decoded) {
            let ids: Vec<i32> = scene.focal_agents().map(|a| a.id).collect();
            out.push(scenario_rollouts(
                scenario,
                &ids,
                decoded,
                settings.rollouts,
            ));
        }
        progress(out.len());
    }
    Ok(out)
}

/// The engine's rollouts of `scenes` in one batch, in [`reencoded_rollouts`]' shape.
pub fn cached_rollouts(
    engine: &Engine<'_>,
    config: &AmpConfig,
    scenes: &[Scene],
    settings: RolloutSettings,
) -> Result<Vec<Vec<Vec<Trajectory>>>, EvalError> {
    let tokens: Vec<SceneTokens> = scenes
        .iter()
        .map(|scene| SceneTokens::new(scene, &scene.map, config))
        .collect();
    let moving: Vec<usize> = (0..scenes.len())
        .filter(|&s| !scenes[s].focal.is_empty())
        .collect();
    let requests: Vec<DecodeRequest<'_>> = moving
        .iter()
        .map(|&s| {
            let request = DecodeRequest::new(config, &tokens[s], settings.horizon);
            DecodeRequest {
                plan: settings.plan(request.plan, settings.rollouts),
                ..request
            }
        })
        .collect();
    let mut states: Vec<SceneState> = engine
        .prefill(&requests)?
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    engine.decode_to_end(&mut states)?;
    let mut out = vec![Vec::new(); scenes.len()];
    for (&s, state) in moving.iter().zip(&states) {
        out[s] = state.finish_rollouts();
    }
    Ok(out)
}

/// One scenario's rollouts: the decoded agents' states, every other agent held in place.
fn scenario_rollouts(
    scenario: &pb::Scenario,
    decoded_ids: &[i32],
    decoded: &[Vec<Trajectory>],
    rollouts: usize,
) -> pb::ScenarioRollouts {
    // Each simulated track once: its current pose, and where it sits among the decoded agents.
    let tracks: Vec<(&pb::Track, Option<usize>)> = simulated_tracks(scenario)
        .into_iter()
        .map(|track| (track, decoded_ids.iter().position(|&id| id == track.id())))
        .collect();
    let joint_scenes = (0..rollouts)
        .map(|r| pb::JointScene {
            simulated_trajectories: tracks
                .iter()
                .map(|&(track, agent)| {
                    let current = &track.states[CURRENT_STEP];
                    let held = [
                        current.center_x() as f32,
                        current.center_y() as f32,
                        current.heading(),
                    ];
                    let poses: Vec<[f32; 3]> = agent
                        .and_then(|a| decoded.get(r).map(|agents| &agents[a].states))
                        .map(|states| {
                            states
                                .iter()
                                .map(|p| [p.x as f32, p.y as f32, p.heading as f32])
                                .collect()
                        })
                        .unwrap_or_default();
                    let pose = |k: usize| poses.get(k).or(poses.last()).copied().unwrap_or(held);
                    pb::SimulatedTrajectory {
                        center_x: (0..FUTURE_STEPS).map(|k| pose(k)[0]).collect(),
                        center_y: (0..FUTURE_STEPS).map(|k| pose(k)[1]).collect(),
                        center_z: vec![current.center_z() as f32; FUTURE_STEPS],
                        heading: (0..FUTURE_STEPS).map(|k| pose(k)[2]).collect(),
                        object_id: track.id,
                        ..Default::default()
                    }
                })
                .collect(),
        })
        .collect();
    pb::ScenarioRollouts {
        scenario_id: scenario.scenario_id.clone(),
        joint_scenes,
    }
}
