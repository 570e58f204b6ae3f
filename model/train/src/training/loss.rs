//! The training objective of eq. 11: winner-take-all regression of the short- and long-term
//! predictions, classification of the long-term goal and the short-term anchor, and the dense
//! future regression of the context encoder.
//!
//! The positive goal of a target is the long anchor nearest its ground-truth end point (in its
//! frame now), the same for every token of the target, as the goal an inference sequence keeps.
//! All regression targets are in the frame of the token that predicts them. Regression is a
//! smooth L1 (Huber, delta 1 m) averaged over real values.
//!
//! [`objective`] keeps each term as a sum with the count of values it averages over
//! ([`Objective`]): a batch split across devices averages every shard by the whole batch's
//! counts, so the shards' losses, and their gradients, add up to the batch's.

use burn::{prelude::*, tensor::activation::log_softmax};

use super::sample::TrainingSample;
use amp_network::{
    AmpNetwork, Anchors, PredictingToken, STATE_VALUES, TeacherForced, TrainingScene, int_tensor,
};
use amp_scene::{config::AmpConfig, tokens::Pose};

/// The five terms of the objective and their sum, as numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossParts {
    /// Everything.
    pub total: f32,
    /// Short-term regression.
    pub reg_short: f32,
    /// Short-term anchor classification.
    pub cls_short: f32,
    /// Long-term regression of the positive goal.
    pub reg_long: f32,
    /// Long-term goal classification.
    pub cls_long: f32,
    /// Dense future regression of context agents.
    pub reg_dense: f32,
}

impl LossParts {
    /// The mean of several.
    pub fn mean(parts: &[LossParts]) -> LossParts {
        Self::scaled_sum(parts, 1.0 / parts.len().max(1) as f32)
    }

    /// The sum of several: the parts of a batch's shards, averaged by the batch's counts, add
    /// up to the batch's.
    pub fn sum(parts: &[LossParts]) -> LossParts {
        Self::scaled_sum(parts, 1.0)
    }

    fn scaled_sum(parts: &[LossParts], scale: f32) -> LossParts {
        let sum = |f: fn(&LossParts) -> f32| parts.iter().map(f).sum::<f32>() * scale;
        LossParts {
            total: sum(|p| p.total),
            reg_short: sum(|p| p.reg_short),
            cls_short: sum(|p| p.cls_short),
            reg_long: sum(|p| p.reg_long),
            cls_long: sum(|p| p.cls_long),
            reg_dense: sum(|p| p.reg_dense),
        }
    }

    /// The parts of the terms' values (in [`Objective`] order), with their total.
    fn of_terms(terms: [f32; TERMS]) -> LossParts {
        let [reg_short, cls_short, reg_long, cls_long, reg_dense] = terms;
        LossParts {
            total: terms.iter().sum(),
            reg_short,
            cls_short,
            reg_long,
            cls_long,
            reg_dense,
        }
    }
}

/// The objective's terms: short-term regression and classification, long-term regression and
/// classification, dense regression.
const TERMS: usize = 5;

/// How many values each term of the objective averages over (regressed numbers, classified
/// rows), in [`Objective`] order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossCounts([f32; TERMS]);

impl std::ops::Add for LossCounts {
    type Output = Self;

    fn add(self, other: Self) -> Self {
        Self(std::array::from_fn(|t| self.0[t] + other.0[t]))
    }
}

/// One batch's objective before averaging: each term's sum over its values (in the autodiff
/// graph; `None` for a term with no value, as the dense term of scenes without context agents)
/// and how many values that is.
#[derive(Debug)]
pub struct Objective {
    sums: [Option<Tensor<1>>; TERMS],
    counts: LossCounts,
    device: Device,
}

impl Objective {
    /// How many values each term sums.
    pub fn counts(&self) -> LossCounts {
        self.counts
    }

    /// The scalar to back-propagate, every term's sum divided by its count in `counts` (the
    /// batch's own, or for a shard of a batch the whole batch's), and its parts as numbers.
    pub fn averaged(self, counts: LossCounts) -> (Tensor<1>, LossParts) {
        let mut total = Tensor::<1>::zeros([1], &self.device);
        let mut values = [0.0; TERMS];
        for (t, sum) in self.sums.into_iter().enumerate() {
            let Some(sum) = sum else { continue };
            let term = sum.div_scalar(counts.0[t].max(1.0));
            values[t] = term.clone().into_scalar::<f32>();
            total = total + term;
        }
        (total, LossParts::of_terms(values))
    }
}

/// The positive goal mode of every predicting row, in the teacher-forced row order (scene,
/// target, chunk).
pub fn positive_modes(
    samples: &[&TrainingSample],
    anchors: &Anchors,
    config: &AmpConfig,
) -> Vec<usize> {
    let mut modes = Vec::new();
    for sample in samples {
        for (focal, future) in sample.tokens.focal.iter().zip(&sample.futures) {
            let row = Anchors::type_row(focal.kind).unwrap_or(0);
            let end = &future[config.future_steps() - 1];
            let [x, y] = focal.current.to_local(end.x, end.y);
            let goal = nearest(
                &anchors.long[row * config.modes * 2..(row + 1) * config.modes * 2],
                [x as f32, y as f32],
            );
            modes.extend(std::iter::repeat_n(goal, config.future_tokens));
        }
    }
    modes
}

fn nearest(anchors: &[f32], p: [f32; 2]) -> usize {
    anchors
        .chunks_exact(2)
        .map(|a| (a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2))
        .enumerate()
        .fold(
            (0, f32::INFINITY),
            |best, (i, d)| if d < best.1 { (i, d) } else { best },
        )
        .0
}

/// A ground-truth pose as the network writes it in `frame`: x, y, cos and sin of the heading.
fn state_in(frame: &Pose, pose: &Pose) -> [f32; STATE_VALUES] {
    let [x, y, heading] = frame.relative(pose);
    [x, y, heading.cos(), heading.sin()]
}

/// The objective of one teacher-forced batch, its terms summed (see [`Objective::averaged`]).
pub fn objective(
    samples: &[&TrainingSample],
    output: &TeacherForced,
    modes: &[usize],
    anchors: &Anchors,
    config: &AmpConfig,
    device: &Device,
) -> Objective {
    let steps = config.steps_per_token;
    let horizon = config.future_steps();
    let n = output.tokens.len();
    let mut short = Vec::with_capacity(n * steps * STATE_VALUES);
    let mut short_class = Vec::with_capacity(n);
    let mut long = vec![0.0f32; n * horizon * STATE_VALUES];
    let mut long_mask = vec![0.0f32; n * horizon * STATE_VALUES];
    for (r, token) in output.tokens.iter().enumerate() {
        let PredictingToken {
            scene,
            agent,
            chunk,
            pose,
            ..
        } = *token;
        let sample = samples[scene];
        let future = &sample.futures[agent];
        let first = chunk * steps;
        for p in &future[first..first + steps] {
            short.extend(state_in(&pose, p));
        }
        let kind = sample.tokens.focal[agent].kind;
        let row = Anchors::type_row(kind).unwrap_or(0);
        let short_end = state_in(&pose, &future[first + steps - 1]);
        short_class.push(nearest(
            &anchors.short[row * config.short_modes * 2..(row + 1) * config.short_modes * 2],
            [short_end[0], short_end[1]],
        ));
        for (t, p) in future[first..].iter().enumerate() {
            let at = (r * horizon + t) * STATE_VALUES;
            long[at..at + STATE_VALUES].copy_from_slice(&state_in(&pose, p));
            long_mask[at..at + STATE_VALUES].fill(1.0);
        }
    }
    let tensor3 =
        |v: Vec<f32>, d: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, d), device);
    let short_values = short.len() as f32;
    let long_values = long_mask.iter().sum::<f32>();
    let reg_short = huber_sum(
        output.decoded.short.clone(),
        tensor3(short, [n, steps, STATE_VALUES]),
        None,
    );
    let reg_long = huber_sum(
        output.decoded.long.clone(),
        tensor3(long, [n, horizon, STATE_VALUES]),
        Some(tensor3(long_mask, [n, horizon, STATE_VALUES])),
    );
    let cls_long = cross_entropy_sum(output.mode_logits.clone(), modes, device);
    // Without short goals the classifier feeds nothing, so it is not trained.
    let cls_short = config
        .ablation
        .short_goals
        .then(|| cross_entropy_sum(output.decoded.short_logits.clone(), &short_class, device));
    let (reg_dense, dense_values) =
        match dense_loss_sum(samples, output.dense_future.as_ref(), horizon, device) {
            Some((sum, values)) => (Some(sum), values),
            None => (None, 0.0),
        };
    Objective {
        sums: [
            Some(reg_short),
            cls_short,
            Some(reg_long),
            Some(cls_long),
            reg_dense,
        ],
        counts: LossCounts([short_values, n as f32, long_values, n as f32, dense_values]),
        device: device.clone(),
    }
}

/// The dense term's sum and how many values it sums; `None` without a real dense value.
fn dense_loss_sum(
    samples: &[&TrainingSample],
    dense_future: Option<&Tensor<2>>,
    horizon: usize,
    device: &Device,
) -> Option<(Tensor<1>, f32)> {
    let dense_future = dense_future?;
    let mut target = Vec::new();
    let mut mask = Vec::new();
    for d in samples.iter().flat_map(|s| &s.dense) {
        target.extend_from_slice(&d.positions);
        mask.extend(d.mask.iter().flat_map(|&m| [f32::from(u8::from(m)); 2]));
    }
    let values = mask.iter().sum::<f32>();
    if values == 0.0 {
        return None;
    }
    let rows = target.len() / (2 * horizon);
    let tensor =
        |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [rows, 2 * horizon]), device);
    Some((
        huber_sum(dense_future.clone(), tensor(target), Some(tensor(mask))),
        values,
    ))
}

/// Smooth L1 with delta 1, summed over the entries where `mask` is 1 (all without a mask).
fn huber_sum<const D: usize>(
    prediction: Tensor<D>,
    target: Tensor<D>,
    mask: Option<Tensor<D>>,
) -> Tensor<1> {
    let d = (prediction - target).abs();
    let m = d.clone().clamp_max(1.0);
    let h = m.clone() * m.clone() * 0.5 + (d - m);
    match mask {
        None => h.sum(),
        Some(mask) => (h * mask).sum(),
    }
}

/// Summed negative log-likelihood of `classes` under `logits` (`[n, k]`).
fn cross_entropy_sum(logits: Tensor<2>, classes: &[usize], device: &Device) -> Tensor<1> {
    let n = classes.len();
    let index = int_tensor(classes, device).reshape([n, 1]);
    log_softmax(logits, 1).gather(1, index).sum().neg()
}

/// The teacher-forced forward of a batch and its objective.
pub(super) fn forward_objective(
    network: &AmpNetwork,
    samples: &[&TrainingSample],
    anchors: &Anchors,
    device: &Device,
) -> Objective {
    let config = network.config();
    let modes = positive_modes(samples, anchors, config);
    let scenes: Vec<TrainingScene<'_>> = samples
        .iter()
        .map(|s| TrainingScene {
            tokens: &s.tokens,
            futures: &s.futures,
        })
        .collect();
    let output = network.teacher_forced(&scenes, &modes, device);
    objective(samples, &output, &modes, anchors, config, device)
}
