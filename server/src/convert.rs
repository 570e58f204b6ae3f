//! Engine outputs as `amp.v1` messages.

use amp_network::engine::{AgentTrajectories, JointTrajectory, ModeStep, StepOutput, Trajectory};
use amp_proto::amp::v1 as pb;

use crate::scheduler::Timing;
use amp_scene::{PredictOptions, StepModes, tokens::Pose};

fn pose(p: &Pose) -> pb::Pose {
    pb::Pose {
        x: p.x,
        y: p.y,
        heading: p.heading as f32,
    }
}

/// One decoded step: every agent's modes (all, or the `num_trajectories` most likely) and every
/// joint mode of the pair.
pub(crate) fn step_event(
    step: &StepOutput,
    agent_ids: &[i32],
    options: &PredictOptions,
    seconds_per_token: f32,
) -> pb::StepEvent {
    let agents = step
        .agents
        .iter()
        .zip(agent_ids)
        .map(|(modes, &agent_id)| {
            let mut modes: Vec<&ModeStep> = modes.iter().collect();
            if options.step_modes == StepModes::Top {
                modes.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.mode.cmp(&b.mode)));
                modes.truncate(options.num_trajectories);
            }
            pb::AgentStep {
                agent_id,
                modes: modes.into_iter().map(mode_step).collect(),
            }
        })
        .collect();
    let joint = step
        .joint
        .iter()
        .map(|j| pb::JointModeStep {
            joint_mode: j.joint_mode as u32,
            score: j.score,
            agents: j.agents.iter().map(mode_step).collect(),
        })
        .collect();
    pb::StepEvent {
        token_index: step.chunk as u32,
        t_start: step.chunk as f32 * seconds_per_token,
        t_end: (step.chunk + 1) as f32 * seconds_per_token,
        agents,
        joint,
    }
}

fn mode_step(m: &ModeStep) -> pb::ModeStep {
    pb::ModeStep {
        mode: m.mode as u32,
        score: m.score,
        states: m.states.iter().map(pose).collect(),
    }
}

fn trajectory(t: &Trajectory) -> pb::Trajectory {
    pb::Trajectory {
        probability: t.probability,
        mode: t.mode as u32,
        states: t.states.iter().map(pose).collect(),
    }
}

/// The final prediction, with the joint futures of `options.joint`'s pair.
pub(crate) fn prediction(
    scene_id: &str,
    agents: &[AgentTrajectories],
    joint: &[JointTrajectory],
    agent_ids: &[i32],
    options: &PredictOptions,
    timing: Timing,
) -> pb::Prediction {
    pb::Prediction {
        scene_id: scene_id.to_owned(),
        agents: agents
            .iter()
            .zip(agent_ids)
            .map(|(a, &agent_id)| pb::AgentPrediction {
                agent_id,
                trajectories: a.trajectories.iter().map(trajectory).collect(),
            })
            .collect(),
        joint: options
            .joint
            .map(|pair| pb::JointPrediction {
                pair: Some(pb::AgentPair {
                    first_agent_id: agent_ids[pair[0]],
                    second_agent_id: agent_ids[pair[1]],
                }),
                trajectories: joint
                    .iter()
                    .map(|j| pb::JointTrajectory {
                        probability: j.probability,
                        agents: j.agents.iter().map(trajectory).collect(),
                        joint_mode: j.joint_mode as u32,
                    })
                    .collect(),
            })
            .into_iter()
            .collect(),
        timing: Some(timing_message(timing)),
    }
}

/// One decoded token of every rollout.
pub(crate) fn rollout_step(
    step: &StepOutput,
    agent_ids: &[i32],
    seconds_per_token: f32,
) -> pb::RolloutStep {
    let rollouts = simulated_scenes(&step.rollouts, agent_ids, |m| (m.mode, m.score, &m.states));
    pb::RolloutStep {
        token_index: step.chunk as u32,
        t_start: step.chunk as f32 * seconds_per_token,
        t_end: (step.chunk + 1) as f32 * seconds_per_token,
        rollouts,
    }
}

/// Every rollout whole.
pub(crate) fn rollout_result(
    scene_id: &str,
    rollouts: &[Vec<Trajectory>],
    agent_ids: &[i32],
    timing: Timing,
) -> pb::RolloutResult {
    pb::RolloutResult {
        scene_id: scene_id.to_owned(),
        rollouts: simulated_scenes(rollouts, agent_ids, |t| (t.mode, t.probability, &t.states)),
        timing: Some(timing_message(timing)),
    }
}

/// Per rollout, each simulated agent (in `agent_ids` order) as `agent` reads its mode, score
/// and states.
fn simulated_scenes<T>(
    rollouts: &[Vec<T>],
    agent_ids: &[i32],
    agent: fn(&T) -> (usize, f32, &[Pose]),
) -> Vec<pb::SimulatedScene> {
    rollouts
        .iter()
        .enumerate()
        .map(|(r, agents)| pb::SimulatedScene {
            rollout: r as u32,
            agents: agents
                .iter()
                .zip(agent_ids)
                .map(|(a, &agent_id)| {
                    let (mode, score, states) = agent(a);
                    pb::AgentRollout {
                        agent_id,
                        mode: mode as u32,
                        score,
                        states: states.iter().map(pose).collect(),
                    }
                })
                .collect(),
        })
        .collect()
}

fn timing_message(timing: Timing) -> pb::Timing {
    pb::Timing {
        queue_ms: timing.queue_ms,
        context_ms: timing.context_ms,
        decode_ms: timing.decode_ms,
        total_ms: timing.total_ms,
    }
}
