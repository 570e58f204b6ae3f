//! The model's predictions for whole scenarios, decoded to the full 8 s horizon.

use burn::prelude::*;

use super::EvalError;
use amp_network::{
    AmpNetwork,
    engine::{AgentTrajectories, DecodeRequest, Engine, SceneState, Selection},
};
use amp_scene::{
    AgentType,
    tokens::{Pose, SceneTokens},
    trajectory::{Candidate, nms},
};
use amp_womd::{
    pb, scenario_to_scene,
    submission::{interaction_submission, motion_submission, sample_trajectory},
};

/// Trajectories returned per object, as the challenge scores.
pub const TRAJECTORIES: usize = 6;

/// Trajectories with their probabilities, best first: (probability, 10 Hz positions).
pub type Scored = Vec<(f32, Vec<[f32; 2]>)>;

/// One object's predictions.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectPrediction {
    /// The track id.
    pub object_id: i32,
    /// Its type.
    pub kind: AgentType,
    /// The fused autoregressive trajectories, picked and scored as the model's configuration
    /// says (what the server returns).
    pub fused: Scored,
    /// The same rollouts picked and scored by the first token's scores alone (equal to
    /// `fused` for a model without a learned confidence): the confidence's control.
    pub first_token: Scored,
    /// The first token's long-term trajectories with the first token's scores: the one-shot
    /// ("independent") prediction the paper compares against.
    pub independent: Scored,
    /// Every decoded rollout, in mode order, as the learned confidence sees it.
    pub candidates: Vec<Candidate>,
}

/// Which of an object's predictions a submission holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Predicted {
    /// The served trajectories ([`ObjectPrediction::fused`]).
    Served,
    /// The rollouts ranked by the first token's scores ([`ObjectPrediction::first_token`]).
    FirstToken,
    /// The one-shot trajectories ([`ObjectPrediction::independent`]).
    OneShot,
}

/// One joint future of a scenario's pair: (probability, each agent's 10 Hz positions).
pub type JointFuture = (f32, [Vec<[f32; 2]>; 2]);

/// One scenario's predictions.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioPrediction {
    /// The scenario id.
    pub scenario_id: String,
    /// Per track to predict, in `tracks_to_predict` order.
    pub objects: Vec<ObjectPrediction>,
    /// With [`Decoding::joint_rollout`] and two or more tracks to predict: the joint rollout's
    /// futures of the first two, best first (their ids are `objects[0]` and `objects[1]`).
    pub joint: Vec<JointFuture>,
}

/// How scenarios are decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoding {
    /// Scenes per engine call.
    pub batch: usize,
    /// Goal modes decoded per focal agent (`usize::MAX`: all).
    pub decode_modes: usize,
    /// Joint modes of the first two tracks to predict decoded as a joint rollout (their tokens
    /// attending to each other), of which [`TRAJECTORIES`] are kept; `None`: no joint rollout.
    pub joint_rollout: Option<usize>,
}

/// Predicts every track to predict of `scenarios`; `progress` is told how many scenarios are
/// done.
pub fn predict_scenarios(
    network: &AmpNetwork,
    device: &Device,
    scenarios: &[pb::Scenario],
    decoding: Decoding,
    progress: &mut dyn FnMut(usize),
) -> Result<Vec<ScenarioPrediction>, EvalError> {
    let config = network.config();
    let chunking = super::chunking(config);
    let engine = Engine::new(network, device.clone());
    let mut out = Vec::with_capacity(scenarios.len());
    for group in scenarios.chunks(decoding.batch.max(1)) {
        let mut scenes = Vec::with_capacity(group.len());
        for scenario in group {
            let scene = scenario_to_scene(scenario, &chunking)?;
            let tokens = SceneTokens::new(&scene, &scene.map, config);
            let ids: Vec<(i32, AgentType)> = scene
                .focal
                .iter()
                .map(|&a| (scene.agents[a].id, scene.agents[a].kind))
                .collect();
            scenes.push((scenario.scenario_id().to_owned(), tokens, ids));
        }
        let requests: Vec<DecodeRequest<'_>> = scenes
            .iter()
            .map(|s| {
                let request = DecodeRequest::new(config, &s.1, config.future_tokens)
                    .with_decode_modes(decoding.decode_modes);
                match decoding.joint_rollout {
                    Some(decode) => request.with_joint_rollout([0, 1], decode),
                    None => request,
                }
            })
            .collect();
        let admitted = engine.prefill(&requests)?;
        // Per scene, per agent: the decoded modes with the first token's scores.
        let first_scores: Vec<Vec<Vec<(usize, f32)>>> = admitted
            .iter()
            .map(|(_, first)| {
                first
                    .agents
                    .iter()
                    .map(|modes| modes.iter().map(|m| (m.mode, m.score)).collect())
                    .collect()
            })
            .collect();
        let mut states: Vec<SceneState> = admitted.into_iter().map(|(s, _)| s).collect();
        let selection = Selection::of(config);
        let nms_distance = selection.nms_distance;
        let unranked = Selection {
            confidence: None,
            ..selection.clone()
        };
        engine.decode_to_end(&mut states)?;
        for (((id, _, ids), state), scores) in scenes.iter().zip(&states).zip(&first_scores) {
            let fused = state.finish(TRAJECTORIES, &selection);
            let first_token = match selection.confidence {
                Some(_) => state.finish(TRAJECTORIES, &unranked),
                None => fused.clone(),
            };
            let objects = ids
                .iter()
                .enumerate()
                .map(|(a, &(object_id, kind))| ObjectPrediction {
                    object_id,
                    kind,
                    fused: scored(&fused[a]),
                    first_token: scored(&first_token[a]),
                    independent: independent(state, a, &scores[a], nms_distance),
                    candidates: state.candidates(a),
                })
                .collect();
            let joint = state
                .finish_joint(TRAJECTORIES, nms_distance)
                .into_iter()
                .map(|f| {
                    let [a, b] = &f.agents;
                    (f.probability, [positions(&a.states), positions(&b.states)])
                })
                .collect();
            out.push(ScenarioPrediction {
                scenario_id: id.clone(),
                objects,
                joint,
            });
        }
        progress(out.len());
    }
    Ok(out)
}

fn scored(agent: &AgentTrajectories) -> Scored {
    agent
        .trajectories
        .iter()
        .map(|t| (t.probability, positions(&t.states)))
        .collect()
}

fn positions(states: &[Pose]) -> Vec<[f32; 2]> {
    states.iter().map(|p| [p.x as f32, p.y as f32]).collect()
}

/// NMS over the first token's long-term predictions of every decoded mode, with its scores.
fn independent(state: &SceneState, agent: usize, modes: &[(usize, f32)], distance: f32) -> Scored {
    let longs: Vec<Vec<[f32; 2]>> = modes
        .iter()
        .map(|&(mode, _)| {
            state
                .long_prediction(agent, mode, 0)
                .map(positions)
                .unwrap_or_default()
        })
        .collect();
    let scores: Vec<f32> = modes.iter().map(|&(_, score)| score).collect();
    let ends: Vec<[f32; 2]> = longs
        .iter()
        .map(|l| l.last().copied().unwrap_or([0.0, 0.0]))
        .collect();
    nms(&ends, &scores, distance, TRAJECTORIES)
        .into_iter()
        .map(|kept| (kept.probability, longs[kept.mode].clone()))
        .collect()
}

/// The predictions as a challenge submission, holding `output`.
pub fn to_submission(
    predictions: &[ScenarioPrediction],
    method: &str,
    output: Predicted,
) -> pb::MotionChallengeSubmission {
    let entries = predictions
        .iter()
        .map(|scenario| {
            let objects = scenario
                .objects
                .iter()
                .map(|o| pb::SingleObjectPrediction {
                    object_id: Some(o.object_id),
                    trajectories: match output {
                        Predicted::Served => &o.fused,
                        Predicted::FirstToken => &o.first_token,
                        Predicted::OneShot => &o.independent,
                    }
                    .iter()
                    .filter_map(|(p, states)| {
                        Some(pb::ScoredTrajectory {
                            trajectory: Some(sample_trajectory(states)?),
                            confidence: Some(*p),
                        })
                    })
                    .collect(),
                })
                .collect();
            (scenario.scenario_id.clone(), objects)
        })
        .collect();
    motion_submission(method, entries)
}

/// The joint rollouts of `predictions` as an interaction submission (scenarios without one
/// have no joint prediction).
pub fn to_joint_submission(
    predictions: &[ScenarioPrediction],
    method: &str,
) -> pb::MotionChallengeSubmission {
    let entries = predictions
        .iter()
        .filter(|p| !p.joint.is_empty() && p.objects.len() >= 2)
        .map(|scenario| {
            let modes = scenario
                .joint
                .iter()
                .map(|(probability, paths)| pb::ScoredJointTrajectory {
                    trajectories: paths
                        .iter()
                        .zip(&scenario.objects)
                        .map(|(states, object)| pb::ObjectTrajectory {
                            object_id: Some(object.object_id),
                            trajectory: sample_trajectory(states),
                        })
                        .collect(),
                    confidence: Some(*probability),
                })
                .collect();
            (scenario.scenario_id.clone(), modes)
        })
        .collect();
    interaction_submission(method, entries)
}
