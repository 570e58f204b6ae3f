//! Interaction features of an evaluated agent at one step: the signed distance to the nearest
//! other agent, and the time to collision with the agent it follows.
//!
//! Boxes are rectangles with rounded corners: shrunk by 70% of half their smaller side, the
//! distance between the shrunk rectangles (through their Minkowski difference) less both
//! rounding radii.

use super::trajectories::{AgentTrack, BoxState};

/// What a masked pair reads as: far enough never to be the nearest.
pub(crate) const FAR: f64 = 1e10;
/// Rounding of box corners: 0 none, 1 a capsule.
const CORNER_ROUNDING: f64 = 0.7;
/// Largest heading difference at which one agent can follow another.
const MAX_HEADING_DIFF: f64 = 75.0 * std::f64::consts::PI / 180.0;
/// Largest heading difference when the lateral overlap is small.
const MAX_HEADING_DIFF_SMALL_OVERLAP: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// A lateral overlap below this (metres) is small.
const SMALL_OVERLAP: f64 = 0.5;
/// Time to collision reported when nothing is being followed or closing in, seconds.
pub(super) const MAX_TIME_TO_COLLISION: f64 = 5.0;

type Point = [f64; 2];

fn cross(a: Point, b: Point) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

/// The four ground corners of a box of the given size, counter-clockwise from front-left.
pub(super) fn corners(state: &BoxState, length: f64, width: f64) -> [Point; 4] {
    let (l2, w2) = (length / 2.0, width / 2.0);
    let (sin, cos) = state.heading.sin_cos();
    [[l2, w2], [-l2, w2], [-l2, -w2], [l2, -w2]]
        .map(|[dx, dy]| [cos * dx - sin * dy + state.x, sin * dx + cos * dy + state.y])
}

/// The index of the lowest corner (the first on ties) and the unit direction of the edge
/// leaving it.
fn lowest_edge(corners: &[Point; 4]) -> (usize, Point) {
    let mut start = 0;
    for (i, c) in corners.iter().enumerate() {
        if c[1] < corners[start][1] {
            start = i;
        }
    }
    let edge = sub(corners[(start + 1) % 4], corners[start]);
    let length = edge[0].hypot(edge[1]);
    (start, [edge[0] / length, edge[1] / length])
}

/// The Minkowski sum of two counter-clockwise rectangles, counter-clockwise: their edges
/// alternate, starting from both lowest corners.
fn minkowski_sum(a: &[Point; 4], b: &[Point; 4]) -> [Point; 8] {
    const ONCE_EACH: [usize; 8] = [0, 0, 1, 1, 2, 2, 3, 3];
    const LEADING: [usize; 8] = [0, 1, 1, 2, 2, 3, 3, 0];
    let (a_start, a_edge) = lowest_edge(a);
    let (b_start, b_edge) = lowest_edge(b);
    let (a_order, b_order) = if cross(a_edge, b_edge) >= 0.0 {
        (LEADING, ONCE_EACH)
    } else {
        (ONCE_EACH, LEADING)
    };
    std::array::from_fn(|k| {
        let p = a[(a_order[k] + a_start) % 4];
        let q = b[(b_order[k] + b_start) % 4];
        [p[0] + q[0], p[1] + q[1]]
    })
}

/// Signed distance from the origin to a counter-clockwise convex polygon: negative inside.
fn signed_distance_to_origin(polygon: &[Point; 8]) -> f64 {
    let mut inside = true;
    let mut nearest = f64::INFINITY;
    for (k, &v) in polygon.iter().enumerate() {
        let edge = sub(polygon[(k + 1) % 8], v);
        let length = edge[0].hypot(edge[1]);
        let tangent = [edge[0] / length, edge[1] / length];
        let to_origin = [-v[0], -v[1]];
        // Outward distance along the edge's normal (-t.y, t.x) flipped: positive outside.
        let perpendicular = tangent[1] * to_origin[0] - tangent[0] * to_origin[1];
        inside &= perpendicular <= 0.0;
        let along = (tangent[0] * to_origin[0] + tangent[1] * to_origin[1]) / length;
        if (0.0..=1.0).contains(&along) {
            nearest = nearest.min(perpendicular.abs());
        }
        nearest = nearest.min(to_origin[0].hypot(to_origin[1]));
    }
    if inside { -nearest } else { nearest }
}

/// A rounded box: the shrunk rectangle and the rounding radius.
fn rounded_box(state: &BoxState) -> ([Point; 4], f64) {
    let radius = state.length.min(state.width) * CORNER_ROUNDING / 2.0;
    let shrunk = corners(
        state,
        state.length - 2.0 * radius,
        state.width - 2.0 * radius,
    );
    (shrunk, radius)
}

/// Signed distance (metres, negative when overlapping) from evaluated agent `agent` to the
/// nearest other valid agent of `agents` at `step`; [`FAR`] when there is none.
pub(crate) fn distance_to_nearest_object(agents: &[AgentTrack], agent: usize, step: usize) -> f64 {
    let own = &agents[agent].states[step];
    if !own.valid {
        return FAR;
    }
    let (own_box, own_radius) = rounded_box(own);
    let mut nearest = FAR;
    for (other, track) in agents.iter().enumerate() {
        let state = &track.states[step];
        if other == agent || !state.valid {
            continue;
        }
        let (other_box, other_radius) = rounded_box(state);
        let reflected = other_box.map(|[x, y]| [-x, -y]);
        let distance = signed_distance_to_origin(&minkowski_sum(&own_box, &reflected))
            - own_radius
            - other_radius;
        nearest = nearest.min(distance);
    }
    nearest
}

/// Seconds until evaluated agent `agent` reaches the valid agent it follows at `step` at
/// today's speeds (`speeds[agent][step]`, ground plane), capped at
/// [`MAX_TIME_TO_COLLISION`]. It follows the nearest agent ahead whose heading is within 75°
/// and that overlaps its lane of travel (within 10° when the overlap is under 0.5 m).
pub(super) fn time_to_collision(
    agents: &[AgentTrack],
    speeds: &[Vec<f64>],
    agent: usize,
    step: usize,
) -> f64 {
    let ego = &agents[agent].states[step];
    let mut ahead: Option<(f64, usize)> = None;
    for (other, track) in agents.iter().enumerate() {
        let state = &track.states[step];
        if !state.valid {
            continue;
        }
        let yaw_diff = (state.heading - ego.heading).abs();
        let (sin, cos) = yaw_diff.sin_cos();
        let long_offset = state.length / 2.0 * cos.abs() + state.width / 2.0 * sin.abs();
        let lat_offset = state.length / 2.0 * sin.abs() + state.width / 2.0 * cos.abs();
        let (dx, dy) = (state.x - ego.x, state.y - ego.y);
        let (sin_e, cos_e) = (-ego.heading).sin_cos();
        let along = cos_e * dx - sin_e * dy;
        let across = sin_e * dx + cos_e * dy;
        let long_distance = along - ego.length / 2.0 - long_offset;
        let lat_overlap = across.abs() - ego.width / 2.0 - lat_offset;
        let following = long_distance > 0.0
            && yaw_diff <= MAX_HEADING_DIFF
            && lat_overlap < 0.0
            && (lat_overlap < -SMALL_OVERLAP || yaw_diff <= MAX_HEADING_DIFF_SMALL_OVERLAP);
        if following && ahead.is_none_or(|(best, _)| long_distance < best) {
            ahead = Some((long_distance, other));
        }
    }
    let Some((distance, other)) = ahead else {
        return MAX_TIME_TO_COLLISION;
    };
    let closing = speeds[agent][step] - speeds[other][step];
    if closing > 0.0 {
        (distance / closing).min(MAX_TIME_TO_COLLISION)
    } else {
        MAX_TIME_TO_COLLISION
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f64, y: f64, heading: f64) -> BoxState {
        BoxState {
            x,
            y,
            z: 0.0,
            heading,
            length: 4.0,
            width: 2.0,
            height: 1.5,
            valid: true,
        }
    }

    fn track(state: BoxState) -> AgentTrack {
        AgentTrack {
            object_type: 1,
            states: vec![state],
        }
    }

    #[test]
    fn distance_between_rounded_boxes() {
        // Side by side, 3 m apart centre to centre: 1 m of free space between the sides.
        let agents = [track(car(0.0, 0.0, 0.0)), track(car(0.0, 3.0, 0.0))];
        assert!((distance_to_nearest_object(&agents, 0, 0) - 1.0).abs() < 1e-9);
        // Nose to tail, overlapping by 1 m.
        let agents = [
            track(car(0.0, 0.0, 0.3)),
            track(car(3.0 * 0.3_f64.cos(), 3.0 * 0.3_f64.sin(), 0.3)),
        ];
        assert!((distance_to_nearest_object(&agents, 0, 0) + 1.0).abs() < 1e-9);
        // Alone.
        assert_eq!(distance_to_nearest_object(&agents[..1], 0, 0), FAR);
    }

    #[test]
    fn time_to_collision_with_the_car_ahead() {
        let agents = [track(car(0.0, 0.0, 0.0)), track(car(14.0, 0.5, 0.05))];
        // 10 m between bumpers, closing at 4 m/s.
        let speeds = vec![vec![10.0], vec![6.0]];
        let ttc = time_to_collision(&agents, &speeds, 0, 0);
        assert!((ttc - 9.95 / 4.0).abs() < 0.01, "{ttc}");
        // The follower is not followed by the leader, and a slower follower never reaches it.
        assert_eq!(
            time_to_collision(&agents, &speeds, 1, 0),
            MAX_TIME_TO_COLLISION
        );
        let slow = vec![vec![5.0], vec![6.0]];
        assert_eq!(
            time_to_collision(&agents, &slow, 0, 0),
            MAX_TIME_TO_COLLISION
        );
    }
}
