//! Ground-truth tracks as the official metrics op sees them, and what is measured against one.
//!
//! The op receives ground truth as float32 tensors, so positions are rounded to `f32` here
//! before anything is compared: a metric computed on the doubles of the `Scenario` differs from
//! the official one in the fifth decimal on large map coordinates.

use crate::pb;

use super::config::{MetricsConfig, StepConfig};

/// One ground-truth state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct GtState {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) length: f64,
    pub(super) width: f64,
    pub(super) heading: f64,
    pub(super) velocity: [f64; 2],
    pub(super) valid: bool,
}

/// One ground-truth track.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct GtTrack {
    pub(super) id: i32,
    pub(super) object_type: i32,
    pub(super) states: Vec<GtState>,
}

/// Rounds through `f32` the way the official tensors do.
fn f32_value(v: f64) -> f64 {
    f64::from(v as f32)
}

impl GtTrack {
    pub(super) fn of(track: &pb::Track) -> Self {
        let states = track
            .states
            .iter()
            .map(|s| GtState {
                x: f32_value(s.center_x()),
                y: f32_value(s.center_y()),
                length: f64::from(s.length()),
                width: f64::from(s.width()),
                heading: f64::from(s.heading()),
                velocity: [f64::from(s.velocity_x()), f64::from(s.velocity_y())],
                valid: s.valid(),
            })
            .collect();
        Self {
            id: track.id(),
            object_type: track.object_type.unwrap_or(0),
            states,
        }
    }

    /// The state a submitted position is compared with, if it is valid.
    pub(super) fn state_at(
        &self,
        config: &MetricsConfig,
        prediction_step: usize,
    ) -> Option<&GtState> {
        self.states
            .get(config.track_step(prediction_step))
            .filter(|s| s.valid)
    }

    /// The factor on the miss thresholds: 0.5 for slow objects, 1 for fast ones, linear between,
    /// from the speed at the current step.
    pub(super) fn speed_scale(&self, config: &MetricsConfig) -> f64 {
        let v = self.states[config.track_history_samples].velocity;
        let speed = v[0].hypot(v[1]);
        if speed < config.speed_lower_bound {
            config.speed_scale_lower
        } else if speed > config.speed_upper_bound {
            config.speed_scale_upper
        } else {
            let fraction = (speed - config.speed_lower_bound)
                / (config.speed_upper_bound - config.speed_lower_bound);
            config.speed_scale_lower
                + (config.speed_scale_upper - config.speed_scale_lower) * fraction
        }
    }
}

/// One submitted trajectory of one object.
pub(super) type Positions = [Vec<f32>; 2];

pub(super) fn position(trajectory: &Positions, step: usize) -> [f64; 2] {
    [
        f64::from(trajectory[0][step]),
        f64::from(trajectory[1][step]),
    ]
}

/// Distance to the ground truth at `step`, if it is valid there.
pub(super) fn displacement(
    config: &MetricsConfig,
    trajectory: &Positions,
    track: &GtTrack,
    step: usize,
) -> Option<f64> {
    let gt = track.state_at(config, step)?;
    let p = position(trajectory, step);
    Some((p[0] - gt.x).hypot(p[1] - gt.y))
}

/// Mean distance over the valid ground-truth steps up to and including `last_step`.
pub(super) fn average_displacement(
    config: &MetricsConfig,
    trajectory: &Positions,
    track: &GtTrack,
    last_step: usize,
) -> Option<f64> {
    let (total, count) = (0..=last_step)
        .filter_map(|step| displacement(config, trajectory, track, step))
        .fold((0.0, 0usize), |(t, c), d| (t + d, c + 1));
    (count > 0).then(|| total / count as f64)
}

/// Whether the trajectory is within the (speed-scaled) miss thresholds at the step's
/// measurement step; `None` when the ground truth is invalid there.
pub(super) fn is_true_positive(
    config: &MetricsConfig,
    step: &StepConfig,
    trajectory: &Positions,
    track: &GtTrack,
) -> Option<bool> {
    let gt = track.state_at(config, step.measurement_step)?;
    let p = position(trajectory, step.measurement_step);
    let (dx, dy) = (p[0] - gt.x, p[1] - gt.y);
    let (sin, cos) = (-gt.heading).sin_cos();
    let scale = track.speed_scale(config);
    let longitudinal = (cos * dx - sin * dy) / scale;
    let lateral = (sin * dx + cos * dy) / scale;
    Some(
        lateral.abs() <= step.lateral_miss_threshold
            && longitudinal.abs() <= step.longitudinal_miss_threshold,
    )
}

/// The shape of a ground-truth future, which buckets the mAP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum TrajectoryType {
    Stationary,
    Straight,
    StraightLeft,
    StraightRight,
    LeftUTurn,
    LeftTurn,
    RightUTurn,
    RightTurn,
}

impl TrajectoryType {
    /// Buckets in the official order.
    pub(super) const COUNT: usize = 8;

    /// Its name in reports.
    pub(super) fn label(self) -> &'static str {
        match self {
            Self::Stationary => "stationary",
            Self::Straight => "straight",
            Self::StraightLeft => "straight_left",
            Self::StraightRight => "straight_right",
            Self::LeftUTurn => "left_u_turn",
            Self::LeftTurn => "left_turn",
            Self::RightUTurn => "right_u_turn",
            Self::RightTurn => "right_turn",
        }
    }

    /// Which type a joint prediction's bucket takes when its agents' differ: the official
    /// priority, not the bucket order.
    pub(super) fn significance(self) -> u8 {
        match self {
            Self::Stationary => 0,
            Self::Straight => 1,
            Self::StraightRight => 2,
            Self::StraightLeft => 3,
            Self::RightTurn => 4,
            Self::LeftTurn => 5,
            Self::LeftUTurn => 6,
            Self::RightUTurn => 7,
        }
    }

    /// The bucket index; right U-turns are scored with right turns.
    pub(super) fn bucket(self) -> usize {
        match self {
            Self::Stationary => 0,
            Self::Straight => 1,
            Self::StraightLeft => 2,
            Self::StraightRight => 3,
            Self::LeftUTurn => 4,
            Self::LeftTurn => 5,
            Self::RightUTurn | Self::RightTurn => 7,
        }
    }
}

/// Wraps an angle to [-pi, pi).
fn normalize_angle(angle: f64) -> f64 {
    let wrapped = (angle + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    wrapped - std::f64::consts::PI
}

/// Classifies the track's motion from the current state to its last valid state, with the
/// official thresholds (and its float32 intermediate values).
pub(super) fn classify(config: &MetricsConfig, track: &GtTrack) -> Option<TrajectoryType> {
    const MAX_SPEED_FOR_STATIONARY: f32 = 2.0;
    const MAX_DISPLACEMENT_FOR_STATIONARY: f64 = 3.0;
    const MAX_LATERAL_DISPLACEMENT_FOR_STRAIGHT: f64 = 2.5;
    const MIN_LONGITUDINAL_DISPLACEMENT_FOR_U_TURN: f32 = 0.0;
    const MAX_ABS_HEADING_DIFF_FOR_STRAIGHT: f32 = (std::f64::consts::PI / 6.0) as f32;

    let current = config.track_history_samples;
    let end = track
        .states
        .iter()
        .enumerate()
        .skip(current + 1)
        .rev()
        .find(|(_, s)| s.valid)
        .map(|(_, s)| *s)?;
    let start = track.states.get(current).filter(|s| s.valid)?;
    let (x_delta, y_delta) = (end.x - start.x, end.y - start.y);
    let final_displacement = x_delta.hypot(y_delta);
    let heading_diff = normalize_angle(end.heading - start.heading) as f32;
    let (sin, cos) = (-start.heading).sin_cos();
    let normalized = [cos * x_delta - sin * y_delta, sin * x_delta + cos * y_delta];
    let speed = |s: &GtState| s.velocity[0].hypot(s.velocity[1]) as f32;
    let max_speed = speed(start).max(speed(&end));
    let (dx, dy) = (normalized[0] as f32, normalized[1] as f32);

    if max_speed < MAX_SPEED_FOR_STATIONARY && final_displacement < MAX_DISPLACEMENT_FOR_STATIONARY
    {
        return Some(TrajectoryType::Stationary);
    }
    if heading_diff.abs() < MAX_ABS_HEADING_DIFF_FOR_STRAIGHT {
        if normalized[1].abs() < MAX_LATERAL_DISPLACEMENT_FOR_STRAIGHT {
            return Some(TrajectoryType::Straight);
        }
        return Some(if dy < 0.0 {
            TrajectoryType::StraightRight
        } else {
            TrajectoryType::StraightLeft
        });
    }
    Some(if dy < 0.0 {
        if dx < MIN_LONGITUDINAL_DISPLACEMENT_FOR_U_TURN {
            TrajectoryType::RightUTurn
        } else {
            TrajectoryType::RightTurn
        }
    } else if dx < MIN_LONGITUDINAL_DISPLACEMENT_FOR_U_TURN {
        TrajectoryType::LeftUTurn
    } else {
        TrajectoryType::LeftTurn
    })
}
