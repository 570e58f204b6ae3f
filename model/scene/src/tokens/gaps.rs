//! Bridging the states a track misses between two observed ones.
//!
//! A perception stack loses agents for a few frames (occlusion, a missed detection): of the
//! 206 tracks seen in the history of the six real WOMD scenes of `../shared/data/womd/real6`,
//! 9 have an invalid state between two valid ones; of the 18,328 of the SUMO validation split,
//! none. A network trained on simulated tracks has never read such a hole and reads it badly
//! (docs/results.md, "Real WOMD scenes", measures one), so the observed history is bridged before it
//! is tokenized: each missing state between two valid ones is interpolated linearly in time
//! between them, the heading along the shorter arc. States before the first valid one or after
//! the last stay missing: nothing bounds them on that side (an agent entering or leaving the
//! scene, which simulated tracks have too).

use crate::{AgentState, HISTORY_STEPS, wrap_angle};

/// `history` with every invalid state that lies between two valid ones interpolated from them
/// and marked valid; every other state as it was.
pub(super) fn bridge_gaps(history: &[AgentState; HISTORY_STEPS]) -> [AgentState; HISTORY_STEPS] {
    let mut bridged = *history;
    let mut previous: Option<usize> = None;
    for (t, state) in history.iter().enumerate() {
        if !state.valid {
            continue;
        }
        if let Some(p) = previous.filter(|&p| t > p + 1) {
            let (a, b) = (&history[p], state);
            for (k, out) in bridged.iter_mut().enumerate().take(t).skip(p + 1) {
                *out = between(a, b, (k - p) as f64 / (t - p) as f64);
            }
        }
        previous = Some(t);
    }
    bridged
}

/// The state a fraction `w` of the way from `a` to `b`.
fn between(a: &AgentState, b: &AgentState, w: f64) -> AgentState {
    let lerp = |u: f32, v: f32| u + (v - u) * w as f32;
    AgentState {
        x: a.x + (b.x - a.x) * w,
        y: a.y + (b.y - a.y) * w,
        heading: wrap_angle(a.heading + wrap_angle(b.heading - a.heading) * w as f32),
        vx: lerp(a.vx, b.vx),
        vy: lerp(a.vy, b.vy),
        valid: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(x: f64, heading: f32) -> AgentState {
        AgentState {
            x,
            y: -x,
            heading,
            vx: x as f32,
            vy: 1.0,
            valid: true,
        }
    }

    #[test]
    fn a_complete_history_is_left_as_it_is() {
        let history: [AgentState; HISTORY_STEPS] =
            std::array::from_fn(|t| state(t as f64 * 0.7, 0.1 * t as f32));
        assert_eq!(bridge_gaps(&history), history);
    }

    #[test]
    fn missing_states_between_two_seen_ones_are_interpolated() {
        let mut history: [AgentState; HISTORY_STEPS] =
            std::array::from_fn(|t| state(t as f64, 0.5));
        let expected = history;
        for missing in &mut history[3..7] {
            *missing = AgentState::default();
        }
        let bridged = bridge_gaps(&history);
        for (got, want) in bridged.iter().zip(&expected) {
            assert!(got.valid);
            assert!((got.x - want.x).abs() < 1e-12 && (got.y - want.y).abs() < 1e-12);
            assert!((got.heading - want.heading).abs() < 1e-6);
            assert!((got.vx - want.vx).abs() < 1e-5 && (got.vy - want.vy).abs() < 1e-6);
        }
    }

    #[test]
    fn the_heading_turns_the_short_way_across_pi() {
        let mut history = [AgentState::default(); HISTORY_STEPS];
        history[8] = state(0.0, 3.0);
        history[10] = state(2.0, -3.0);
        let middle = bridge_gaps(&history)[9];
        assert!(middle.valid);
        assert!(
            (middle.heading.abs() - std::f32::consts::PI).abs() < 1e-5,
            "{}",
            middle.heading
        );
        assert!((middle.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn states_before_the_first_seen_one_stay_missing() {
        let mut history = [AgentState::default(); HISTORY_STEPS];
        history[4] = state(4.0, 0.0);
        history[10] = state(10.0, 0.0);
        let bridged = bridge_gaps(&history);
        assert!(bridged[..4].iter().all(|s| *s == AgentState::default()));
        assert!(bridged[4..].iter().all(|s| s.valid));
        assert!((bridged[7].x - 7.0).abs() < 1e-12);
        let mut alone = [AgentState::default(); HISTORY_STEPS];
        alone[10] = state(1.0, 0.0);
        assert_eq!(bridge_gaps(&alone), alone);
    }
}
