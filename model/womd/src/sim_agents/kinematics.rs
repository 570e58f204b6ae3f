//! Speeds and accelerations as central differences over a whole trajectory, and the validity
//! that goes with them: a difference is valid only where both of its ends are.

use std::f64::consts::PI;

use super::trajectories::{BoxState, STEP_SECONDS};

/// `(v[i+1] - v[i-1]) / 2`, NaN at both ends.
fn central_difference(values: &[f64]) -> Vec<f64> {
    let n = values.len();
    (0..n)
        .map(|i| {
            if i == 0 || i + 1 >= n {
                f64::NAN
            } else {
                (values[i + 1] - values[i - 1]) / 2.0
            }
        })
        .collect()
}

/// Wraps an angle into `[-pi, pi)` (a floor modulo, as the official op does).
pub(crate) fn wrap_angle(angle: f64) -> f64 {
    (angle + PI).rem_euclid(2.0 * PI) - PI
}

/// Speed of every step, m/s: in 3D, or in the ground plane without `z`.
pub(super) fn linear_speed(states: &[BoxState], with_z: bool) -> Vec<f64> {
    let component =
        |f: fn(&BoxState) -> f64| central_difference(&states.iter().map(f).collect::<Vec<_>>());
    let (dx, dy) = (component(|s| s.x), component(|s| s.y));
    let dz = if with_z {
        component(|s| s.z)
    } else {
        vec![0.0; states.len()]
    };
    (0..states.len())
        .map(|i| (dx[i] * dx[i] + dy[i] * dy[i] + dz[i] * dz[i]).sqrt() / STEP_SECONDS)
        .collect()
}

/// Linear speed, linear acceleration, angular speed and angular acceleration of every step.
pub(crate) fn kinematics(states: &[BoxState]) -> [Vec<f64>; 4] {
    let speed = linear_speed(states, true);
    let acceleration: Vec<f64> = central_difference(&speed)
        .into_iter()
        .map(|d| d / STEP_SECONDS)
        .collect();
    let headings: Vec<f64> = states.iter().map(|s| s.heading).collect();
    let heading_step: Vec<f64> = central_difference(&headings)
        .into_iter()
        .map(|d| wrap_angle(d * 2.0) / 2.0)
        .collect();
    let turn_step: Vec<f64> = central_difference(&heading_step)
        .into_iter()
        .map(|d| wrap_angle(d * 2.0) / 2.0)
        .collect();
    let angular_speed = heading_step.iter().map(|d| d / STEP_SECONDS).collect();
    let angular_acceleration = turn_step
        .iter()
        .map(|d| d / (STEP_SECONDS * STEP_SECONDS))
        .collect();
    [speed, acceleration, angular_speed, angular_acceleration]
}

/// Where a central difference of `valid` data is valid: both neighbours valid, never at the
/// ends.
pub(crate) fn central_validity(valid: &[bool]) -> Vec<bool> {
    let n = valid.len();
    (0..n)
        .map(|i| i > 0 && i + 1 < n && valid[i - 1] && valid[i + 1])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(x: f64, heading: f64) -> BoxState {
        BoxState {
            x,
            y: 0.0,
            z: 0.0,
            heading,
            length: 4.0,
            width: 2.0,
            height: 1.5,
            valid: true,
        }
    }

    #[test]
    fn constant_acceleration_and_turn() {
        // x = t^2 (acceleration 2 m/s²), heading turning at 0.5 rad/s across the +-pi seam.
        let states: Vec<BoxState> = (0..8)
            .map(|i| {
                let t = i as f64 * STEP_SECONDS;
                state(t * t, wrap_angle(3.0 + 0.5 * t))
            })
            .collect();
        let [speed, accel, turn, turn_accel] = kinematics(&states);
        assert!(speed[0].is_nan() && speed[7].is_nan());
        assert!((speed[3] - 0.6).abs() < 1e-9, "{}", speed[3]);
        assert!((accel[3] - 2.0).abs() < 1e-9, "{}", accel[3]);
        assert!(accel[1].is_nan() && accel[6].is_nan());
        for (i, rate) in turn.iter().enumerate().take(7).skip(1) {
            assert!((rate - 0.5).abs() < 1e-9, "step {i}: {rate}");
        }
        assert!(turn_accel[3].abs() < 1e-6);
    }

    #[test]
    fn validity_needs_both_neighbours() {
        let valid = [true, true, true, false, true, true];
        assert_eq!(
            central_validity(&valid),
            [false, true, false, true, false, false]
        );
    }
}
