//! The metric configuration: which steps are scored and with what miss thresholds.
//!
//! [`MetricsConfig::challenge`] is the configuration of the WOMD motion challenge (and of the
//! official outputs under `../shared/data/womd/metrics/`); [`MetricsConfig::text`] writes it in
//! the protobuf text form the official tools print, so a report says exactly what it scored.

use std::fmt::Write as _;

/// One scored horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepConfig {
    /// Index into the 2 Hz submitted trajectory (5 = 3 s, 9 = 5 s, 15 = 8 s).
    pub measurement_step: usize,
    /// Largest lateral error (in the ground truth's heading frame) that is not a miss, metres.
    pub lateral_miss_threshold: f64,
    /// Largest longitudinal error that is not a miss, metres.
    pub longitudinal_miss_threshold: f64,
}

/// How a submission is scored against its scenarios.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsConfig {
    /// Track sampling rate, Hz.
    pub track_steps_per_second: usize,
    /// Submitted trajectory sampling rate, Hz.
    pub prediction_steps_per_second: usize,
    /// History states before the current one (the current state is at this index).
    pub track_history_samples: usize,
    /// Future states after the current one.
    pub track_future_samples: usize,
    /// Below this initial speed (m/s) the miss thresholds are scaled by `speed_scale_lower`.
    pub speed_lower_bound: f64,
    /// Above this initial speed (m/s) they are scaled by `speed_scale_upper`.
    pub speed_upper_bound: f64,
    /// Threshold scale for slow objects.
    pub speed_scale_lower: f64,
    /// Threshold scale for fast objects.
    pub speed_scale_upper: f64,
    /// The scored horizons.
    pub step_configurations: Vec<StepConfig>,
    /// Trajectories per object that count (the first `max_predictions` in submission order).
    pub max_predictions: usize,
}

impl MetricsConfig {
    /// The WOMD motion challenge configuration.
    pub fn challenge() -> Self {
        let step = |measurement_step, lateral, longitudinal| StepConfig {
            measurement_step,
            lateral_miss_threshold: lateral,
            longitudinal_miss_threshold: longitudinal,
        };
        Self {
            track_steps_per_second: 10,
            prediction_steps_per_second: 2,
            track_history_samples: 10,
            track_future_samples: 80,
            speed_lower_bound: 1.4,
            speed_upper_bound: 11.0,
            speed_scale_lower: 0.5,
            speed_scale_upper: 1.0,
            step_configurations: vec![step(5, 1.0, 2.0), step(9, 1.8, 3.6), step(15, 3.0, 6.0)],
            max_predictions: 6,
        }
    }

    /// Positions per submitted trajectory.
    pub fn trajectory_points(&self) -> usize {
        self.track_future_samples * self.prediction_steps_per_second / self.track_steps_per_second
    }

    /// States per ground-truth track.
    pub fn track_states(&self) -> usize {
        self.track_history_samples + self.track_future_samples + 1
    }

    /// The track state index a submitted position is compared with.
    pub fn track_step(&self, prediction_step: usize) -> usize {
        let ratio = self.track_steps_per_second / self.prediction_steps_per_second;
        (prediction_step + 1) * ratio + self.track_history_samples
    }

    /// The configuration in protobuf text form, one field per line as the official tools print.
    pub fn text(&self) -> String {
        let mut out = format!(
            "track_steps_per_second: {}\nprediction_steps_per_second: {}\n\
             track_history_samples: {}\ntrack_future_samples: {}\n\
             speed_lower_bound: {:?}\nspeed_upper_bound: {:?}\n\
             speed_scale_lower: {:?}\nspeed_scale_upper: {:?}\n",
            self.track_steps_per_second,
            self.prediction_steps_per_second,
            self.track_history_samples,
            self.track_future_samples,
            self.speed_lower_bound,
            self.speed_upper_bound,
            self.speed_scale_lower,
            self.speed_scale_upper,
        );
        for step in &self.step_configurations {
            let _ = writeln!(
                out,
                "step_configurations {{ measurement_step: {} lateral_miss_threshold: {:?} \
                 longitudinal_miss_threshold: {:?} }}",
                step.measurement_step,
                step.lateral_miss_threshold,
                step.longitudinal_miss_threshold
            );
        }
        let _ = write!(out, "max_predictions: {}", self.max_predictions);
        out
    }
}
