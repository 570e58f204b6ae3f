//! The per-point features of map tokens and agent tokens.
//!
//! A map token is a polyline chunk seen from its first point, x along its first segment; each
//! point carries its position, the vector to the next point and the element type. An agent
//! token is one interval of `steps_per_token` states seen from the interval's last valid state;
//! each state carries position, heading, velocity, validity, the box size and the agent type.

use super::geometry::Pose;
use crate::{AgentState, AgentType, PolylineType};

/// Features per map point: x, y, dx and dy to the next point, then a one-hot polyline type.
pub const MAP_FEATURES: usize = 4 + PolylineType::ALL.len();
/// Features per agent state: x, y, cos and sin of the relative heading, vx, vy, valid, length,
/// width, then a one-hot agent type.
pub const AGENT_FEATURES: usize = 9 + AgentType::ALL.len();

/// The pose and point features (`points x MAP_FEATURES`, zero-padded) of one polyline chunk, and
/// how many points are real. `None` for a chunk whose points all coincide (no direction).
pub fn map_token(
    points: &[[f64; 2]],
    kind: PolylineType,
    max_points: usize,
) -> Option<(Pose, Vec<f32>, usize)> {
    let first = *points.first()?;
    let next = points.iter().find(|p| **p != first)?;
    let pose = Pose::new(
        first[0],
        first[1],
        (next[1] - first[1]).atan2(next[0] - first[0]),
    );
    let used = points.len().min(max_points);
    let mut features = vec![0f32; max_points * MAP_FEATURES];
    let local: Vec<[f64; 2]> = points[..used]
        .iter()
        .map(|p| pose.to_local(p[0], p[1]))
        .collect();
    for (i, row) in features
        .chunks_exact_mut(MAP_FEATURES)
        .take(used)
        .enumerate()
    {
        let [x, y] = local[i];
        let [nx, ny] = local.get(i + 1).copied().unwrap_or([x, y]);
        row[0] = x as f32;
        row[1] = y as f32;
        row[2] = (nx - x) as f32;
        row[3] = (ny - y) as f32;
        row[4 + kind.index()] = 1.0;
    }
    Some((pose, features, used))
}

/// The pose, state features (`states.len() x AGENT_FEATURES`) and validity mask of one agent
/// interval. The frame is the last valid state's; `None` when no state is valid.
pub fn agent_token(
    states: &[AgentState],
    kind: AgentType,
    length: f32,
    width: f32,
) -> Option<(Pose, Vec<f32>, Vec<bool>)> {
    let last = states.iter().rev().find(|s| s.valid)?;
    let pose = Pose::new(last.x, last.y, f64::from(last.heading));
    let mut features = vec![0f32; states.len() * AGENT_FEATURES];
    for (state, row) in states.iter().zip(features.chunks_exact_mut(AGENT_FEATURES)) {
        if !state.valid {
            continue;
        }
        let [x, y] = pose.to_local(state.x, state.y);
        let [vx, vy] = pose.rotate_to_local(f64::from(state.vx), f64::from(state.vy));
        let (s, c) = (f64::from(state.heading) - pose.heading).sin_cos();
        row[..9].copy_from_slice(&[
            x as f32, y as f32, c as f32, s as f32, vx as f32, vy as f32, 1.0, length, width,
        ]);
        row[9 + kind.index()] = 1.0;
    }
    let mask = states.iter().map(|s| s.valid).collect();
    Some((pose, features, mask))
}

/// Turns predicted poses (10 Hz, following `previous`) into agent states, with velocities by
/// finite differences: the only velocities a predicted future has. Training builds future
/// tokens from ground truth the same way, so training and inference see the same features.
pub fn future_states(previous: Pose, poses: &[Pose], step_seconds: f64) -> Vec<AgentState> {
    let mut last = previous;
    poses
        .iter()
        .map(|p| {
            let state = AgentState {
                x: p.x,
                y: p.y,
                heading: p.heading as f32,
                vx: ((p.x - last.x) / step_seconds) as f32,
                vy: ((p.y - last.y) / step_seconds) as f32,
                valid: true,
            };
            last = *p;
            state
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_token_starts_at_the_origin_along_x() {
        let points = [[10.0, 10.0], [10.0, 12.0], [8.0, 12.0]];
        let (pose, f, used) = map_token(&points, PolylineType::Crosswalk, 4).unwrap();
        assert_eq!(used, 3);
        assert!((pose.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let row = |i: usize| &f[i * MAP_FEATURES..(i + 1) * MAP_FEATURES];
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(u, v)| (u - v).abs() < 1e-6);
        assert!(
            close(&row(0)[..4], &[0.0, 0.0, 2.0, 0.0]),
            "{:?}",
            &row(0)[..4]
        );
        assert!((row(2)[0] - 2.0).abs() < 1e-6 && (row(2)[1] - 2.0).abs() < 1e-6);
        assert_eq!(row(0)[4 + PolylineType::Crosswalk.index()], 1.0);
        assert!(row(3).iter().all(|&v| v == 0.0), "padding stays zero");
        assert!(map_token(&[[1.0, 1.0], [1.0, 1.0]], PolylineType::StopSign, 4).is_none());
    }

    #[test]
    fn an_agent_token_is_seen_from_its_last_valid_state() {
        let state = |x: f64, valid: bool| AgentState {
            x,
            y: 5.0,
            heading: 0.0,
            vx: 2.0,
            vy: 0.0,
            valid,
        };
        let states = [state(0.0, true), state(1.0, true), state(2.0, false)];
        let (pose, f, mask) = agent_token(&states, AgentType::Cyclist, 1.8, 0.6).unwrap();
        assert_eq!((pose.x, pose.y), (1.0, 5.0));
        assert_eq!(mask, vec![true, true, false]);
        assert_eq!(&f[..9], &[-1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 1.0, 1.8, 0.6]);
        assert_eq!(f[AGENT_FEATURES + 9 + AgentType::Cyclist.index()], 1.0);
        assert!(f[2 * AGENT_FEATURES..].iter().all(|&v| v == 0.0));
        assert!(agent_token(&[state(0.0, false)], AgentType::Vehicle, 1.0, 1.0).is_none());
    }

    #[test]
    fn future_velocities_are_finite_differences() {
        let poses = [Pose::new(1.0, 0.0, 0.0), Pose::new(3.0, 1.0, 0.1)];
        let states = future_states(Pose::new(0.0, 0.0, 0.0), &poses, 0.1);
        assert!((states[0].vx - 10.0).abs() < 1e-5 && states[0].vy.abs() < 1e-6);
        assert!((states[1].vx - 20.0).abs() < 1e-4 && (states[1].vy - 10.0).abs() < 1e-4);
        assert!(states.iter().all(|s| s.valid));
    }
}
