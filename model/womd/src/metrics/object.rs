//! One prediction's scored trajectories, and the statistics of one breakdown they add to.
//!
//! A prediction is of one object (the motion challenge) or jointly of two (the interaction
//! challenge). The official op scores both with the same code: each joint mode counts only if
//! every agent's ground truth is valid where it is measured, displacements are averaged over
//! the agents, a mode is a true positive only if every agent is within its thresholds, and a
//! joint prediction is one sample, under the most significant of its agents' types.

use crate::pb;

use super::{
    config::{MetricsConfig, StepConfig},
    ground_truth::{
        GtTrack, Positions, TrajectoryType, average_displacement, classify, displacement,
        is_true_positive, position,
    },
    polygon::ConvexPolygon,
    precision::{PrecisionStats, Sample},
};

/// A prediction: its agents' ground truth and its scored modes in submission order, each mode
/// a confidence and one trajectory per agent (in the agents' order).
#[derive(Debug, Clone)]
pub(super) struct ObjectPrediction {
    pub(super) tracks: Vec<GtTrack>,
    modes: Vec<(f32, Vec<Positions>)>,
}

impl ObjectPrediction {
    /// One object's prediction; `index` is its place, for errors.
    pub(super) fn single(
        config: &MetricsConfig,
        track: GtTrack,
        prediction: &pb::SingleObjectPrediction,
        index: usize,
    ) -> Result<Self, String> {
        let modes = prediction
            .trajectories
            .iter()
            .enumerate()
            .map(|(t, scored)| {
                let at = format!("predictions[{index}].trajectories[{t}]");
                let positions = positions(config, scored.trajectory.as_ref(), &at)?;
                Ok((scored.confidence(), vec![positions]))
            })
            .collect::<Result<_, String>>()?;
        Ok(Self {
            tracks: vec![track],
            modes,
        })
    }

    /// A joint prediction of `tracks` (in the order of the first mode's trajectories): every
    /// mode must hold one trajectory of each.
    pub(super) fn joint(
        config: &MetricsConfig,
        tracks: Vec<GtTrack>,
        prediction: &pb::JointPrediction,
    ) -> Result<Self, String> {
        let modes = prediction
            .joint_trajectories
            .iter()
            .enumerate()
            .map(|(m, mode)| {
                let ids: Vec<i32> = mode.trajectories.iter().map(|t| t.object_id()).collect();
                let order: Vec<i32> = tracks.iter().map(|t| t.id).collect();
                if ids != order {
                    return Err(format!(
                        "joint_trajectories[{m}] is of objects {ids:?}, the others of {order:?}"
                    ));
                }
                let trajectories = mode
                    .trajectories
                    .iter()
                    .enumerate()
                    .map(|(a, t)| {
                        let at = format!("joint_trajectories[{m}].trajectories[{a}]");
                        positions(config, t.trajectory.as_ref(), &at)
                    })
                    .collect::<Result<_, String>>()?;
                Ok((mode.confidence(), trajectories))
            })
            .collect::<Result<_, String>>()?;
        Ok(Self { tracks, modes })
    }

    /// The modes that count: the first `max_predictions`.
    fn scored(&self, config: &MetricsConfig) -> &[(f32, Vec<Positions>)] {
        &self.modes[..self.modes.len().min(config.max_predictions)]
    }

    /// The type the prediction is reported under: its agents' most significant, in the
    /// official order (unset, other, vehicle, pedestrian, cyclist).
    pub(super) fn object_type(&self) -> i32 {
        let significance = |t: i32| [0, 2, 3, 4, 1].get(t as usize).copied().unwrap_or(0);
        self.tracks
            .iter()
            .map(|t| t.object_type)
            .fold(0, |best, t| {
                if significance(t) > significance(best) {
                    t
                } else {
                    best
                }
            })
    }

    /// The mAP bucket: its agents' most significant trajectory type.
    fn trajectory_type(&self, config: &MetricsConfig) -> Option<TrajectoryType> {
        self.tracks
            .iter()
            .filter_map(|t| classify(config, t))
            .fold(None, |best, t| match best {
                Some(b) if b.significance() >= t.significance() => Some(b),
                _ => Some(t),
            })
    }

    /// `per_agent` of every agent of one mode, averaged; `None` if any agent has none.
    fn joint_mean(
        &self,
        mode: &[Positions],
        per_agent: impl Fn(&Positions, &GtTrack) -> Option<f64>,
    ) -> Option<f64> {
        let values: Option<Vec<f64>> = mode
            .iter()
            .zip(&self.tracks)
            .map(|(t, track)| per_agent(t, track))
            .collect();
        values.map(|v| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// Whether every agent of one mode is within its thresholds; `None` if any agent's ground
    /// truth is invalid at the measurement step.
    fn hit(&self, config: &MetricsConfig, step: &StepConfig, mode: &[Positions]) -> Option<bool> {
        let hits: Option<Vec<bool>> = mode
            .iter()
            .zip(&self.tracks)
            .map(|(t, track)| is_true_positive(config, step, t, track))
            .collect();
        hits.map(|h| h.iter().all(|&hit| hit))
    }
}

/// A submitted trajectory's positions, `config.trajectory_points()` of each coordinate.
fn positions(
    config: &MetricsConfig,
    trajectory: Option<&pb::Trajectory>,
    at: &str,
) -> Result<Positions, String> {
    let points = config.trajectory_points();
    let trajectory = trajectory.cloned().unwrap_or_default();
    if trajectory.center_x.len() != points || trajectory.center_y.len() != points {
        return Err(format!(
            "{at} has {} x and {} y positions, expected {points}",
            trajectory.center_x.len(),
            trajectory.center_y.len()
        ));
    }
    Ok([trajectory.center_x, trajectory.center_y])
}

/// A running mean.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Mean {
    total: f64,
    count: usize,
}

impl Mean {
    fn add(&mut self, value: f64) {
        self.total += value;
        self.count += 1;
    }

    fn merge(&mut self, other: &Mean) {
        self.total += other.total;
        self.count += other.count;
    }

    /// The mean, 0 without samples (as the official accumulator).
    pub(super) fn value(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total / self.count as f64
        }
    }
}

/// The accumulated statistics of one object type at one horizon.
#[derive(Debug, Clone, Default)]
pub(super) struct Stats {
    pub(super) min_ade: Mean,
    pub(super) min_fde: Mean,
    pub(super) miss_rate: Mean,
    pub(super) overlap_rate: Mean,
    pub(super) precision: PrecisionStats,
}

impl Stats {
    /// Adds `other`'s measurements (of other objects) to these.
    pub(super) fn merge(&mut self, other: &Stats) {
        self.min_ade.merge(&other.min_ade);
        self.min_fde.merge(&other.min_fde);
        self.miss_rate.merge(&other.miss_rate);
        self.overlap_rate.merge(&other.overlap_rate);
        self.precision.merge(&other.precision);
    }

    /// Adds one prediction's measurements at `step`; `others` are the scenario's tracks valid
    /// now.
    pub(super) fn add(
        &mut self,
        config: &MetricsConfig,
        step: &StepConfig,
        object: &ObjectPrediction,
        others: &[GtTrack],
    ) {
        let scored = object.scored(config);
        let last = step.measurement_step;
        let min = |per_agent: &dyn Fn(&Positions, &GtTrack) -> Option<f64>| {
            scored
                .iter()
                .filter_map(|(_, mode)| object.joint_mean(mode, per_agent))
                .reduce(f64::min)
        };
        if let Some(ade) = min(&|t, track| average_displacement(config, t, track, last)) {
            self.min_ade.add(ade);
        }
        if let Some(fde) = min(&|t, track| displacement(config, t, track, last)) {
            self.min_fde.add(fde);
        }
        let hits: Vec<Option<bool>> = scored
            .iter()
            .map(|(_, mode)| object.hit(config, step, mode))
            .collect();
        if hits.contains(&Some(true)) {
            self.miss_rate.add(0.0);
        } else if hits.contains(&Some(false)) {
            self.miss_rate.add(1.0);
        }
        if let Some(overlap) = overlaps(config, last, object, others) {
            self.overlap_rate.add(if overlap { 1.0 } else { 0.0 });
        }
        self.add_precision(config, &hits, object);
    }

    fn add_precision(
        &mut self,
        config: &MetricsConfig,
        hits: &[Option<bool>],
        object: &ObjectPrediction,
    ) {
        let Some(kind) = object.trajectory_type(config) else {
            return;
        };
        let scored = object.scored(config);
        let mut order: Vec<usize> = (0..scored.len()).collect();
        order.sort_by(|&a, &b| scored[b].0.total_cmp(&scored[a].0));
        let bucket = &mut self.precision.0[kind.bucket()];
        let mut found = false;
        let mut measured = false;
        for i in order {
            let Some(hit) = hits[i] else { continue };
            bucket.samples.push(Sample {
                confidence: scored[i].0,
                true_positive: hit && !found,
            });
            found |= hit;
            measured = true;
        }
        if measured {
            bucket.objects += 1;
        }
    }
}

/// Whether the most confident mode puts any of its agents' boxes, sized as the agent's logged
/// box, over another object's logged box at a step up to `last` (the other agent of a pair
/// counts as another object); `None` when nothing was submitted.
fn overlaps(
    config: &MetricsConfig,
    last: usize,
    object: &ObjectPrediction,
    others: &[GtTrack],
) -> Option<bool> {
    let scored = object.scored(config);
    let sum: f32 = scored.iter().map(|(c, _)| c).sum();
    let best = scored
        .iter()
        .enumerate()
        .map(|(i, (c, _))| (i, if sum == 0.0 { 1.0 } else { c / sum }))
        .fold(None, |best: Option<(usize, f32)>, (i, c)| match best {
            Some((_, b)) if b >= c => best,
            _ => Some((i, c)),
        })?;
    let mode = &scored[best.0].1;
    Some(
        mode.iter()
            .zip(&object.tracks)
            .any(|(trajectory, track)| overlaps_any(config, last, trajectory, track, others)),
    )
}

/// Whether `trajectory`, boxed as `track`'s logged box, overlaps another track of `others`.
fn overlaps_any(
    config: &MetricsConfig,
    last: usize,
    trajectory: &Positions,
    track: &GtTrack,
    others: &[GtTrack],
) -> bool {
    (0..=last).any(|step| {
        let track_step = config.track_step(step);
        let Some(own) = track.states.get(track_step) else {
            return false;
        };
        let center = position(trajectory, step);
        let heading = box_heading(trajectory, step);
        let predicted = ConvexPolygon::oriented_box(center, heading, own.length, own.width);
        others.iter().filter(|t| t.id != track.id).any(|other| {
            other.states.get(track_step).is_some_and(|s| {
                s.valid
                    && predicted.intersection_area(&ConvexPolygon::oriented_box(
                        [s.x, s.y],
                        s.heading,
                        s.length,
                        s.width,
                    )) > 0.0
            })
        })
    })
}

/// The heading of a predicted box: along the trajectory, the mean of the headings of the
/// segments before and after the point.
fn box_heading(trajectory: &Positions, step: usize) -> f64 {
    let n = trajectory[0].len();
    let angle = |a: usize, b: usize| {
        let (p, q) = (position(trajectory, a), position(trajectory, b));
        (q[1] - p[1]).atan2(q[0] - p[0])
    };
    if n < 2 {
        0.0
    } else if step == 0 {
        angle(0, 1)
    } else if step == n - 1 {
        angle(step - 1, step)
    } else {
        (angle(step, step + 1) + angle(step - 1, step)) / 2.0
    }
}
