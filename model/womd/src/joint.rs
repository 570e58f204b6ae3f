//! Joint predictions of an interacting pair made from the pair's own (marginal) predictions:
//! the joint baselines, and the model's joint output until a joint decoder exists. Each joint
//! mode picks one mode of each agent and is scored by the product of their confidences (the
//! agents treated as independent); [`JointRule::AvoidCollisions`] also drops the products in
//! which the two agents' boxes would overlap, as MTR++ filters its joint modes.

use std::collections::HashMap;

use amp_scene::trajectory::best_products;

use crate::{metrics::polygon::ConvexPolygon, pb, submission::interaction_submission};

/// Joint modes kept per scenario, as the interaction challenge scores.
pub const JOINT_MODES: usize = 6;

/// How the agents' modes combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointRule {
    /// The most likely products.
    Product,
    /// The most likely products in which no two agents' boxes overlap at a predicted point
    /// (the most likely ones anyway where too few are free of collisions).
    AvoidCollisions,
}

impl JointRule {
    /// Both rules, the plain one first.
    pub const ALL: [Self; 2] = [Self::Product, Self::AvoidCollisions];

    /// Its name in method names and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Product => "product",
            Self::AvoidCollisions => "no_collision",
        }
    }
}

/// A motion submission as an interaction one: each scenario's single-object predictions (those
/// of its interacting pair) combined by `rule` into [`JOINT_MODES`] joint modes, best first
/// (ties in product order). `scenarios` give the agents' box sizes (their current state).
pub fn joint_of_marginal(
    submission: &pb::MotionChallengeSubmission,
    scenarios: &[pb::Scenario],
    rule: JointRule,
    method: &str,
) -> pb::MotionChallengeSubmission {
    use pb::challenge_scenario_predictions::PredictionSet;
    let sizes: HashMap<&str, &pb::Scenario> =
        scenarios.iter().map(|s| (s.scenario_id(), s)).collect();
    let entries = submission
        .scenario_predictions
        .iter()
        .map(|scenario| {
            let marginal = match &scenario.prediction_set {
                Some(PredictionSet::SinglePredictions(set)) => set.predictions.as_slice(),
                _ => &[],
            };
            let boxes: Vec<[f64; 2]> = marginal
                .iter()
                .map(|p| box_size(sizes.get(scenario.scenario_id()).copied(), p.object_id()))
                .collect();
            let modes = combine(marginal, &boxes, rule);
            (scenario.scenario_id().to_owned(), modes)
        })
        .collect();
    interaction_submission(method, entries)
}

/// Length and width of `object` at the scenario's current step (0 x 0 where unknown: such an
/// agent collides with nothing).
fn box_size(scenario: Option<&pb::Scenario>, object: i32) -> [f64; 2] {
    let state = scenario.and_then(|s| {
        let current = usize::try_from(s.current_time_index()).ok()?;
        s.tracks
            .iter()
            .find(|t| t.id() == object)?
            .states
            .get(current)
    });
    state.map_or([0.0, 0.0], |s| {
        [f64::from(s.length()), f64::from(s.width())]
    })
}

/// The joint modes of `marginal`'s objects by `rule`.
fn combine(
    marginal: &[pb::SingleObjectPrediction],
    boxes: &[[f64; 2]],
    rule: JointRule,
) -> Vec<pb::ScoredJointTrajectory> {
    // Products are pruned as they grow; the collision rule needs more candidates to choose from.
    let keep = match rule {
        JointRule::Product => JOINT_MODES,
        JointRule::AvoidCollisions => JOINT_MODES * JOINT_MODES,
    };
    let scores: Vec<Vec<f32>> = marginal
        .iter()
        .map(|p| p.trajectories.iter().map(|t| t.confidence()).collect())
        .collect();
    let scores: Vec<&[f32]> = scores.iter().map(Vec::as_slice).collect();
    let mut products = best_products(&scores, keep);
    let trajectory = |object: usize, mode: usize| &marginal[object].trajectories[mode].trajectory;
    if rule == JointRule::AvoidCollisions {
        // Each product tested once; the free ones first, each group in score order.
        let (free, colliding): (Vec<_>, Vec<_>) = products.into_iter().partition(|product| {
            let paths: Vec<Option<&pb::Trajectory>> = product
                .picks
                .iter()
                .enumerate()
                .map(|(object, &mode)| trajectory(object, mode).as_ref())
                .collect();
            !collide(&paths, boxes)
        });
        products = free.into_iter().chain(colliding).collect();
    }
    products.truncate(JOINT_MODES);
    products
        .into_iter()
        .map(|product| pb::ScoredJointTrajectory {
            trajectories: product
                .picks
                .iter()
                .enumerate()
                .map(|(object, &mode)| pb::ObjectTrajectory {
                    object_id: marginal[object].object_id,
                    trajectory: trajectory(object, mode).clone(),
                })
                .collect(),
            confidence: Some(product.score),
        })
        .collect()
}

/// Whether two of `paths` put their agents' boxes (`boxes`: length, width) over each other at
/// the same predicted point; boxes point along the path.
fn collide(paths: &[Option<&pb::Trajectory>], boxes: &[[f64; 2]]) -> bool {
    let at = |path: &pb::Trajectory, i: usize| -> Option<[f64; 2]> {
        Some([
            f64::from(*path.center_x.get(i)?),
            f64::from(*path.center_y.get(i)?),
        ])
    };
    let oriented = |path: &pb::Trajectory, i: usize, size: [f64; 2]| {
        let here = at(path, i)?;
        let (from, to) = if i + 1 < path.center_x.len() {
            (here, at(path, i + 1)?)
        } else {
            (at(path, i.checked_sub(1)?)?, here)
        };
        let heading = (to[1] - from[1]).atan2(to[0] - from[0]);
        Some(ConvexPolygon::oriented_box(here, heading, size[0], size[1]))
    };
    for a in 0..paths.len() {
        for b in a + 1..paths.len() {
            let (Some(pa), Some(pb)) = (paths[a], paths[b]) else {
                continue;
            };
            let points = pa.center_x.len().min(pb.center_x.len());
            let hit =
                (0..points).any(
                    |i| match (oriented(pa, i, boxes[a]), oriented(pb, i, boxes[b])) {
                        (Some(x), Some(y)) => x.intersection_area(&y) > 0.0,
                        _ => false,
                    },
                );
            if hit {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A prediction of `object` with modes along y = `lanes[m]`, moving +x, scored `scores[m]`.
    fn along(object: i32, lanes: &[f32], scores: &[f32]) -> pb::SingleObjectPrediction {
        pb::SingleObjectPrediction {
            object_id: Some(object),
            trajectories: lanes
                .iter()
                .zip(scores)
                .map(|(&y, &score)| pb::ScoredTrajectory {
                    trajectory: Some(pb::Trajectory {
                        center_x: (0..16).map(|i| i as f32).collect(),
                        center_y: vec![y; 16],
                    }),
                    confidence: Some(score),
                })
                .collect(),
        }
    }

    #[test]
    fn products_are_best_first_and_the_collision_rule_drops_overlapping_ones() {
        // Both agents most likely on lane 0, side by side in the same place: a collision.
        let a = along(1, &[0.0, 10.0], &[0.7, 0.3]);
        let b = along(2, &[0.0, -10.0], &[0.6, 0.4]);
        let boxes = [[4.0, 2.0], [4.0, 2.0]];
        let picks = |modes: &[pb::ScoredJointTrajectory]| -> Vec<(f32, f32)> {
            modes
                .iter()
                .map(|m| {
                    let y = |i: usize| m.trajectories[i].trajectory.as_ref().unwrap().center_y[0];
                    (y(0), y(1))
                })
                .collect()
        };
        let product = combine(&[a.clone(), b.clone()], &boxes, JointRule::Product);
        assert_eq!(
            picks(&product),
            [(0.0, 0.0), (0.0, -10.0), (10.0, 0.0), (10.0, -10.0)]
        );
        let scores: Vec<f32> = product.iter().map(|m| m.confidence()).collect();
        assert!((scores[0] - 0.42).abs() < 1e-6 && scores.windows(2).all(|w| w[0] >= w[1]));
        let free = combine(&[a, b], &boxes, JointRule::AvoidCollisions);
        assert_eq!(
            picks(&free),
            [(0.0, -10.0), (10.0, 0.0), (10.0, -10.0), (0.0, 0.0)]
        );
    }
}
