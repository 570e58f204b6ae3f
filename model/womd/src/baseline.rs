//! Kinematic baselines a learned model must beat, exported as challenge submissions.
//!
//! Each mode rolls the current state forward at a scaled speed and a constant yaw rate, along
//! the direction of the current velocity (the heading of a slow object is noise; its velocity
//! says where it goes). [`Baseline::constant_velocity_x6`] is six identical constant-velocity
//! copies (a single guess scored six times: mAP near 0); [`Baseline::constant_turn_rate_6`]
//! spreads speed and turn rate, the stronger of the two. Both are defined exactly as the
//! baselines whose official metrics `../shared/data/womd/real6/baselines_official.json` holds.

use crate::{
    joint::{JointRule, joint_of_marginal},
    pb,
    submission::{SUBMISSION_POINTS, SUBMISSION_STRIDE, motion_submission, sample_trajectory},
    tracks_to_predict,
};

/// One kinematic hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineMode {
    /// Factor on the current speed.
    pub speed_scale: f64,
    /// Constant yaw rate, rad/s (positive turns left).
    pub yaw_rate: f64,
    /// The confidence submitted with it.
    pub score: f32,
}

/// A set of kinematic hypotheses per object.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// Its name in reports and as the submission's method name.
    pub name: &'static str,
    /// The modes, in submission order.
    pub modes: Vec<BaselineMode>,
}

/// Seconds between two scenario steps.
const STEP_SECONDS: f64 = 0.1;

impl Baseline {
    /// Six copies of constant velocity with equal scores.
    pub fn constant_velocity_x6() -> Self {
        let mode = BaselineMode {
            speed_scale: 1.0,
            yaw_rate: 0.0,
            score: 1.0 / 6.0,
        };
        Self {
            name: "cv_x6",
            modes: vec![mode; 6],
        }
    }

    /// Constant velocity, slower and faster, gentle left and right turns, and standing still.
    pub fn constant_turn_rate_6() -> Self {
        let mode = |speed_scale, yaw_rate, score| BaselineMode {
            speed_scale,
            yaw_rate,
            score,
        };
        Self {
            name: "ctr6",
            modes: vec![
                mode(1.0, 0.0, 0.4),
                mode(0.6, 0.0, 0.15),
                mode(1.25, 0.0, 0.15),
                mode(0.9, 0.25, 0.1),
                mode(0.9, -0.25, 0.1),
                mode(0.0, 0.0, 0.1),
            ],
        }
    }

    /// Both baselines, weaker first.
    pub fn all() -> [Self; 2] {
        [Self::constant_velocity_x6(), Self::constant_turn_rate_6()]
    }

    /// Predicts every track to predict of every scenario from its state at the current time
    /// index. Tracks whose current state is invalid get the trajectories of a standing object
    /// at their last valid position (the challenge requires a prediction for each).
    pub fn submission(&self, scenarios: &[pb::Scenario]) -> pb::MotionChallengeSubmission {
        let entries = scenarios
            .iter()
            .map(|scenario| {
                let current = usize::try_from(scenario.current_time_index()).unwrap_or(0);
                let predictions = tracks_to_predict(scenario)
                    .map(|track| self.predict(track, current))
                    .collect();
                (scenario.scenario_id().to_owned(), predictions)
            })
            .collect();
        motion_submission(self.name, entries)
    }

    /// The interaction challenge's joint baseline: the joint modes of every scenario's tracks
    /// to predict (the interacting pair) are the most likely products of their own modes (see
    /// [`joint_of_marginal`]), the "joint ctr6" of the paper's Waymo Interaction comparison.
    pub fn joint_submission(&self, scenarios: &[pb::Scenario]) -> pb::MotionChallengeSubmission {
        let method = format!("joint_{}", self.name);
        joint_of_marginal(
            &self.submission(scenarios),
            scenarios,
            JointRule::Product,
            &method,
        )
    }

    fn predict(&self, track: &pb::Track, current: usize) -> pb::SingleObjectPrediction {
        let state = track.states[..=current.min(track.states.len().saturating_sub(1))]
            .iter()
            .rev()
            .find(|s| s.valid())
            .cloned()
            .unwrap_or_default();
        let moving = state.valid();
        let (vx, vy) = (f64::from(state.velocity_x()), f64::from(state.velocity_y()));
        let speed = if moving { vx.hypot(vy) } else { 0.0 };
        let direction = vy.atan2(vx);
        let start = [state.center_x(), state.center_y()];
        let trajectories = self
            .modes
            .iter()
            .map(|mode| {
                let states = roll_out(start, speed * mode.speed_scale, direction, mode.yaw_rate);
                pb::ScoredTrajectory {
                    trajectory: sample_trajectory(&states),
                    confidence: Some(mode.score),
                }
            })
            .collect();
        pb::SingleObjectPrediction {
            object_id: track.id,
            trajectories,
        }
    }
}

/// The 80 future positions (10 Hz) of an object moving at speed `v` that starts along `heading`
/// and turns at `yaw_rate`, integrated step by step (forward Euler: each step moves along the
/// heading it starts with), as the official baselines were.
fn roll_out(start: [f64; 2], v: f64, heading: f64, yaw_rate: f64) -> Vec<[f32; 2]> {
    let (mut x, mut y, mut h) = (start[0], start[1], heading);
    (0..SUBMISSION_POINTS * SUBMISSION_STRIDE)
        .map(|_| {
            x += v * STEP_SECONDS * h.cos();
            y += v * STEP_SECONDS * h.sin();
            h += yaw_rate * STEP_SECONDS;
            [x as f32, y as f32]
        })
        .collect()
}
