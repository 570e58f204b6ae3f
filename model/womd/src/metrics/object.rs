//! One object's scored trajectories, and the statistics of one breakdown they add to.

use crate::pb;

use super::{
    config::{MetricsConfig, StepConfig},
    ground_truth::{
        GtTrack, Positions, average_displacement, classify, displacement, is_true_positive,
        position,
    },
    polygon::ConvexPolygon,
    precision::{PrecisionStats, Sample},
};

/// An object to predict, its ground truth and its submitted trajectories in submission order.
#[derive(Debug, Clone)]
pub(super) struct ObjectPrediction {
    pub(super) track: GtTrack,
    trajectories: Vec<(f32, Positions)>,
}

impl ObjectPrediction {
    /// Checks the trajectory lengths; `index` is the prediction's place, for errors.
    pub(super) fn new(
        config: &MetricsConfig,
        track: GtTrack,
        prediction: &pb::SingleObjectPrediction,
        index: usize,
    ) -> Result<Self, String> {
        let points = config.trajectory_points();
        let trajectories = prediction
            .trajectories
            .iter()
            .enumerate()
            .map(|(t, scored)| {
                let trajectory = scored.trajectory.clone().unwrap_or_default();
                if trajectory.center_x.len() != points || trajectory.center_y.len() != points {
                    return Err(format!(
                        "predictions[{index}].trajectories[{t}] has {} x and {} y positions, expected {points}",
                        trajectory.center_x.len(),
                        trajectory.center_y.len()
                    ));
                }
                Ok((scored.confidence(), [trajectory.center_x, trajectory.center_y]))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            track,
            trajectories,
        })
    }

    /// The trajectories that count: the first `max_predictions`.
    fn scored(&self, config: &MetricsConfig) -> &[(f32, Positions)] {
        &self.trajectories[..self.trajectories.len().min(config.max_predictions)]
    }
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
    /// Adds one object's measurements at `step`; `others` are the scenario's tracks valid now.
    pub(super) fn add(
        &mut self,
        config: &MetricsConfig,
        step: &StepConfig,
        object: &ObjectPrediction,
        others: &[GtTrack],
    ) {
        let scored = object.scored(config);
        let last = step.measurement_step;
        let min = |f: &dyn Fn(&Positions) -> Option<f64>| {
            scored.iter().filter_map(|(_, t)| f(t)).reduce(f64::min)
        };
        if let Some(ade) = min(&|t| average_displacement(config, t, &object.track, last)) {
            self.min_ade.add(ade);
        }
        if let Some(fde) = min(&|t| displacement(config, t, &object.track, last)) {
            self.min_fde.add(fde);
        }
        let hits: Vec<Option<bool>> = scored
            .iter()
            .map(|(_, t)| is_true_positive(config, step, t, &object.track))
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
        let Some(kind) = classify(config, &object.track) else {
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

/// Whether the most confident trajectory's box, sized as the object's logged box, overlaps any
/// other object's logged box at a step up to `last`; `None` when nothing was submitted.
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
    let trajectory = &scored[best.0].1;
    Some((0..=last).any(|step| {
        let track_step = config.track_step(step);
        let Some(own) = object.track.states.get(track_step) else {
            return false;
        };
        let center = position(trajectory, step);
        let heading = box_heading(trajectory, step);
        let predicted = ConvexPolygon::oriented_box(center, heading, own.length, own.width);
        others
            .iter()
            .filter(|t| t.id != object.track.id)
            .any(|other| {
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
    }))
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
