//! The training objective of eq. 11: winner-take-all regression of the short- and long-term
//! predictions, classification of the long-term goal and the short-term anchor, and the dense
//! future regression of the context encoder.
//!
//! The positive goal of a target is the long anchor nearest its ground-truth end point (in its
//! frame now), the same for every token of the target, as the goal an inference sequence keeps.
//! All regression targets are in the frame of the token that predicts them. Regression is a
//! smooth L1 (Huber, delta 1 m) averaged over real values.

use burn::{prelude::*, tensor::activation::log_softmax};

use super::sample::TrainingSample;
use amp_network::{Anchors, PredictingToken, STATE_VALUES, TeacherForced, int_tensor};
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
        let n = parts.len().max(1) as f32;
        let sum = |f: fn(&LossParts) -> f32| parts.iter().map(f).sum::<f32>() / n;
        LossParts {
            total: sum(|p| p.total),
            reg_short: sum(|p| p.reg_short),
            cls_short: sum(|p| p.cls_short),
            reg_long: sum(|p| p.reg_long),
            cls_long: sum(|p| p.cls_long),
            reg_dense: sum(|p| p.reg_dense),
        }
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

/// The objective of one teacher-forced batch; returns the scalar to back-propagate and its
/// parts.
pub fn objective(
    samples: &[&TrainingSample],
    output: &TeacherForced,
    modes: &[usize],
    anchors: &Anchors,
    config: &AmpConfig,
    device: &Device,
) -> (Tensor<1>, LossParts) {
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
    let reg_short = huber(
        output.decoded.short.clone(),
        tensor3(short, [n, steps, STATE_VALUES]),
        None,
    );
    let reg_long = huber(
        output.decoded.long.clone(),
        tensor3(long, [n, horizon, STATE_VALUES]),
        Some(tensor3(long_mask, [n, horizon, STATE_VALUES])),
    );
    let cls_long = cross_entropy(output.mode_logits.clone(), modes, device);
    let cls_short = cross_entropy(output.decoded.short_logits.clone(), &short_class, device);
    let reg_dense = dense_loss(samples, output.dense_future.as_ref(), horizon, device);
    let mut total = reg_short.clone() + cls_short.clone() + reg_long.clone() + cls_long.clone();
    if let Some(dense) = &reg_dense {
        total = total + dense.clone();
    }
    let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
    let parts = LossParts {
        total: value(&total),
        reg_short: value(&reg_short),
        cls_short: value(&cls_short),
        reg_long: value(&reg_long),
        cls_long: value(&cls_long),
        reg_dense: reg_dense.as_ref().map_or(0.0, value),
    };
    (total, parts)
}

fn dense_loss(
    samples: &[&TrainingSample],
    dense_future: Option<&Tensor<2>>,
    horizon: usize,
    device: &Device,
) -> Option<Tensor<1>> {
    let dense_future = dense_future?;
    let mut target = Vec::new();
    let mut mask = Vec::new();
    for d in samples.iter().flat_map(|s| &s.dense) {
        target.extend_from_slice(&d.positions);
        mask.extend(d.mask.iter().flat_map(|&m| [f32::from(u8::from(m)); 2]));
    }
    if !mask.iter().any(|&m| m > 0.0) {
        return None;
    }
    let rows = target.len() / (2 * horizon);
    let tensor =
        |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [rows, 2 * horizon]), device);
    Some(huber(
        dense_future.clone(),
        tensor(target),
        Some(tensor(mask)),
    ))
}

/// Smooth L1 with delta 1, averaged over the entries where `mask` is 1 (all without a mask).
fn huber<const D: usize>(
    prediction: Tensor<D>,
    target: Tensor<D>,
    mask: Option<Tensor<D>>,
) -> Tensor<1> {
    let d = (prediction - target).abs();
    let m = d.clone().clamp_max(1.0);
    let h = m.clone() * m.clone() * 0.5 + (d - m);
    match mask {
        None => h.mean(),
        Some(mask) => {
            let count = mask.clone().sum().clamp_min(1.0);
            (h * mask).sum() / count
        }
    }
}

/// Mean negative log-likelihood of `classes` under `logits` (`[n, k]`).
fn cross_entropy(logits: Tensor<2>, classes: &[usize], device: &Device) -> Tensor<1> {
    let n = classes.len();
    let index = int_tensor(classes, device).reshape([n, 1]);
    log_softmax(logits, 1).gather(1, index).mean().neg()
}
