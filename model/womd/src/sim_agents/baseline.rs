//! Simple sim agents a learned traffic model must beat, scored by the same metrics: every agent
//! valid at the current step rolled forward on its own, seeded.
//!
//! - [`SimBaseline::ConstantVelocity`]: the current speed and heading, with a constant random
//!   acceleration and yaw rate drawn per rollout and agent;
//! - [`SimBaseline::ConstantTurnRate`]: the same around the yaw rate of the last second;
//! - [`SimBaseline::LoggedWithNoise`]: the logged future (held at the last valid pose where the
//!   log has holes) plus a small random walk, the upper reference no model should expect to
//!   reach.

use amp_support::seeded::{Uniform, hash_text, mix};

use super::kinematics::wrap_angle;
use super::submission::sim_agents_submission;
use super::trajectories::{CURRENT_STEP, FUTURE_STEPS, STEP_SECONDS, simulated_tracks};
use crate::pb;

/// One simple generator and its noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimBaseline {
    /// Constant velocity along the current heading.
    ConstantVelocity {
        /// Standard deviation of the per-rollout acceleration, m/s².
        acceleration_sigma: f64,
        /// Standard deviation of the per-rollout yaw rate, rad/s.
        yaw_rate_sigma: f64,
    },
    /// Constant turn rate: the last second's yaw rate kept.
    ConstantTurnRate {
        /// Standard deviation of the per-rollout acceleration, m/s².
        acceleration_sigma: f64,
        /// Standard deviation of the per-rollout yaw-rate offset, rad/s.
        yaw_rate_sigma: f64,
    },
    /// The logged future with a random walk.
    LoggedWithNoise {
        /// Standard deviation of each step's position increment, metres.
        position_sigma: f64,
    },
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut Uniform) -> f64 {
    let u = 1.0 - rng.next_f64();
    let v = rng.next_f64();
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// The logged pose of a state, in the submission's float32.
fn pose(state: &pb::ObjectState) -> [f64; 4] {
    [
        state.center_x(),
        state.center_y(),
        state.center_z(),
        f64::from(state.heading()),
    ]
}

impl SimBaseline {
    /// Its name in reports and as the submission's method name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::ConstantVelocity { .. } => "cv_noise",
            Self::ConstantTurnRate { .. } => "ctrv_noise",
            Self::LoggedWithNoise { .. } => "log_noise",
        }
    }

    /// `rollouts` rollouts of every agent of `scenario` valid at the current step; the same
    /// seed gives the same rollouts.
    pub fn rollouts(
        &self,
        scenario: &pb::Scenario,
        rollouts: usize,
        seed: u64,
    ) -> pb::ScenarioRollouts {
        let agents = simulated_tracks(scenario);
        let scene_key = mix(seed ^ hash_text(scenario.scenario_id()));
        let joint_scenes = (0..rollouts)
            .map(|r| pb::JointScene {
                simulated_trajectories: agents
                    .iter()
                    .map(|track| {
                        let key =
                            mix(scene_key ^ mix(r as u64) ^ hash_text(&track.id().to_string()));
                        self.trajectory(track, &mut Uniform::new(key))
                    })
                    .collect(),
            })
            .collect();
        pb::ScenarioRollouts {
            scenario_id: scenario.scenario_id.clone(),
            joint_scenes,
        }
    }

    /// A whole submission of `rollouts` rollouts per scenario.
    pub fn submission(
        &self,
        scenarios: &[pb::Scenario],
        rollouts: usize,
        seed: u64,
    ) -> pb::SimAgentsChallengeSubmission {
        let rollouts = scenarios
            .iter()
            .map(|s| self.rollouts(s, rollouts, seed))
            .collect();
        sim_agents_submission(self.name(), rollouts)
    }

    fn trajectory(&self, track: &pb::Track, rng: &mut Uniform) -> pb::SimulatedTrajectory {
        let current = &track.states[CURRENT_STEP];
        let poses: Vec<[f64; 4]> = match *self {
            Self::ConstantVelocity {
                acceleration_sigma,
                yaw_rate_sigma,
            } => {
                let yaw_rate = yaw_rate_sigma * normal(rng);
                kinematic(current, acceleration_sigma * normal(rng), yaw_rate)
            }
            Self::ConstantTurnRate {
                acceleration_sigma,
                yaw_rate_sigma,
            } => {
                let yaw_rate = recent_yaw_rate(track) + yaw_rate_sigma * normal(rng);
                kinematic(current, acceleration_sigma * normal(rng), yaw_rate)
            }
            Self::LoggedWithNoise { position_sigma } => {
                let mut last = pose(current);
                let mut offset = [0.0; 2];
                (0..FUTURE_STEPS)
                    .map(|k| {
                        if let Some(state) = track.states.get(CURRENT_STEP + 1 + k)
                            && state.valid()
                        {
                            last = pose(state);
                        }
                        offset[0] += position_sigma * normal(rng);
                        offset[1] += position_sigma * normal(rng);
                        [last[0] + offset[0], last[1] + offset[1], last[2], last[3]]
                    })
                    .collect()
            }
        };
        let column = |k: usize| poses.iter().map(|p| p[k] as f32).collect();
        pb::SimulatedTrajectory {
            center_x: column(0),
            center_y: column(1),
            center_z: column(2),
            heading: column(3),
            object_id: track.id,
            ..Default::default()
        }
    }
}

/// The yaw rate over the last valid second of history, rad/s; 0 without two valid states.
fn recent_yaw_rate(track: &pb::Track) -> f64 {
    let history = &track.states[..=CURRENT_STEP];
    let valid: Vec<(usize, &pb::ObjectState)> = history
        .iter()
        .enumerate()
        .filter(|(_, s)| s.valid())
        .collect();
    match (valid.first(), valid.last()) {
        (Some((i, first)), Some((j, last))) if j > i => {
            let turn = wrap_angle(f64::from(last.heading() - first.heading()));
            turn / ((j - i) as f64 * STEP_SECONDS)
        }
        _ => 0.0,
    }
}

/// 80 poses from the current state at a constant acceleration (never reversing) and yaw rate.
fn kinematic(current: &pb::ObjectState, acceleration: f64, yaw_rate: f64) -> Vec<[f64; 4]> {
    let [mut x, mut y, z, mut heading] = pose(current);
    let mut speed = f64::from(current.velocity_x()).hypot(f64::from(current.velocity_y()));
    (0..FUTURE_STEPS)
        .map(|_| {
            speed = (speed + acceleration * STEP_SECONDS).max(0.0);
            heading += yaw_rate * STEP_SECONDS;
            x += speed * STEP_SECONDS * heading.cos();
            y += speed * STEP_SECONDS * heading.sin();
            [x, y, z, heading]
        })
        .collect()
}
