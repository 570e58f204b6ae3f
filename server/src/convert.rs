//! Engine outputs as `amp.v1` messages.

use amp_network::engine::{AgentTrajectories, ModeStep, StepOutput, Trajectory};
use amp_proto::amp::v1 as pb;

use crate::scheduler::Timing;
use amp_scene::{PredictOptions, StepModes, tokens::Pose, trajectory::best_products};

fn pose(p: &Pose) -> pb::Pose {
    pb::Pose {
        x: p.x,
        y: p.y,
        heading: p.heading as f32,
    }
}

/// One decoded step: every agent's modes (all, or the `num_trajectories` most likely; always
/// all for the agents of a joint pair, whose joint futures may combine any of them).
pub fn step_event(
    step: &StepOutput,
    agent_ids: &[i32],
    options: &PredictOptions,
    seconds_per_token: f32,
) -> pb::StepEvent {
    let agents = step
        .agents
        .iter()
        .zip(agent_ids)
        .enumerate()
        .map(|(position, (modes, &agent_id))| {
            let mut modes: Vec<&ModeStep> = modes.iter().collect();
            let in_pair = options.joint.is_some_and(|pair| pair.contains(&position));
            if options.step_modes == StepModes::Top && !in_pair {
                modes.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.mode.cmp(&b.mode)));
                modes.truncate(options.num_trajectories);
            }
            pb::AgentStep {
                agent_id,
                modes: modes
                    .into_iter()
                    .map(|m| pb::ModeStep {
                        mode: m.mode as u32,
                        score: m.score,
                        states: m.states.iter().map(pose).collect(),
                    })
                    .collect(),
            }
        })
        .collect();
    pb::StepEvent {
        token_index: step.chunk as u32,
        t_start: step.chunk as f32 * seconds_per_token,
        t_end: (step.chunk + 1) as f32 * seconds_per_token,
        agents,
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
pub fn prediction(
    scene_id: &str,
    agents: &[AgentTrajectories],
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
            .map(|pair| joint(pair, agents, agent_ids, options.num_trajectories))
            .into_iter()
            .collect(),
        timing: Some(pb::Timing {
            queue_ms: timing.queue_ms,
            context_ms: timing.context_ms,
            decode_ms: timing.decode_ms,
            total_ms: timing.total_ms,
        }),
    }
}

/// The `count` most likely joint futures of the focal agents at `pair`: pairs of their returned
/// trajectories scored by the product of the trajectories' probabilities, renormalised.
fn joint(
    pair: [usize; 2],
    agents: &[AgentTrajectories],
    agent_ids: &[i32],
    count: usize,
) -> pb::JointPrediction {
    let scores: Vec<Vec<f32>> = pair
        .iter()
        .map(|&a| {
            agents[a]
                .trajectories
                .iter()
                .map(|t| t.probability)
                .collect()
        })
        .collect();
    let scores: Vec<&[f32]> = scores.iter().map(Vec::as_slice).collect();
    let products = best_products(&scores, count);
    let total: f32 = products.iter().map(|p| p.score).sum();
    pb::JointPrediction {
        pair: Some(pb::AgentPair {
            first_agent_id: agent_ids[pair[0]],
            second_agent_id: agent_ids[pair[1]],
        }),
        trajectories: products
            .iter()
            .map(|p| pb::JointTrajectory {
                probability: if total > 0.0 { p.score / total } else { 0.0 },
                agents: pair
                    .iter()
                    .zip(&p.picks)
                    .map(|(&a, &pick)| trajectory(&agents[a].trajectories[pick]))
                    .collect(),
            })
            .collect(),
    }
}
