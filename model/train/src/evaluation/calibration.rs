//! Fitting the learned confidence ([`Confidence`]) on a model's own rollouts of scenes it did
//! not train on: per agent type, a conditional logit over each agent's decoded rollouts whose
//! label is the rollout that ends nearest the truth (the classifier's own training target, now
//! among rollouts instead of one-shot trajectories). Convex; fitted by Newton's method with a
//! small ridge towards the first token's scores, which are also what a type keeps when too few
//! of its agents are seen.

use serde::Serialize;

use super::ScenarioPrediction;
use amp_scene::{
    AgentType,
    trajectory::{Confidence, FEATURES, FIRST_TOKEN_WEIGHTS, dot, features, softmax},
};
use amp_womd::{pb, tracks_to_predict};

/// Agents of a type needed to fit its weights.
pub const MIN_AGENTS: usize = 20;

/// One agent's rollouts and the one that ended nearest the truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The agent's type.
    pub kind: AgentType,
    /// Each rollout's features.
    pub features: Vec<[f64; FEATURES]>,
    /// Index of the rollout ending nearest the truth.
    pub best: usize,
}

/// The choices of every predicted object whose true position at its rollouts' last step is
/// known; `steps` states after the current one.
pub fn choices(
    predictions: &[ScenarioPrediction],
    scenarios: &[pb::Scenario],
    steps: usize,
    bandwidth: f64,
) -> Vec<Choice> {
    let mut out = Vec::new();
    for (prediction, scenario) in predictions.iter().zip(scenarios) {
        let Ok(current) = usize::try_from(scenario.current_time_index()) else {
            continue;
        };
        for object in &prediction.objects {
            let truth = tracks_to_predict(scenario)
                .find(|t| t.id() == object.object_id)
                .and_then(|t| t.states.get(current + steps))
                .filter(|s| s.valid());
            let (Some(truth), false) = (truth, object.candidates.is_empty()) else {
                continue;
            };
            let target = [truth.center_x(), truth.center_y()];
            let distance = |end: [f64; 2]| (end[0] - target[0]).hypot(end[1] - target[1]);
            let best = object
                .candidates
                .iter()
                .enumerate()
                .min_by(|a, b| distance(a.1.end).total_cmp(&distance(b.1.end)))
                .map_or(0, |(i, _)| i);
            out.push(Choice {
                kind: object.kind,
                features: features(&object.candidates, bandwidth),
                best,
            });
        }
    }
    out
}

/// What the fit of one type found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fit {
    /// The type.
    pub kind: String,
    /// Agents it was fitted on.
    pub agents: usize,
    /// The weights (the first token's where too few agents were seen).
    pub weights: [f64; FEATURES],
    /// Mean negative log-likelihood of the nearest rollout with the first token's scores.
    pub loss_first_token: f64,
    /// The same with the fitted weights.
    pub loss_fitted: f64,
}

/// Fits every predictable type's weights on `choices`.
pub fn calibrate(choices: &[Choice], bandwidth: f64, ridge: f64) -> (Confidence, Vec<Fit>) {
    let fits: Vec<Fit> = AgentType::ALL
        .iter()
        .filter(|k| k.is_predictable())
        .map(|&kind| {
            let of_kind: Vec<&Choice> = choices.iter().filter(|c| c.kind == kind).collect();
            let weights = if of_kind.len() >= MIN_AGENTS {
                fit(&of_kind, ridge)
            } else {
                FIRST_TOKEN_WEIGHTS
            };
            Fit {
                kind: format!("{kind:?}"),
                agents: of_kind.len(),
                weights,
                loss_first_token: objective(&of_kind, &FIRST_TOKEN_WEIGHTS, 0.0).0,
                loss_fitted: objective(&of_kind, &weights, 0.0).0,
            }
        })
        .collect();
    let confidence = Confidence {
        weights: fits.iter().map(|f| f.weights).collect(),
        bandwidth,
    };
    (confidence, fits)
}

/// Newton's method from the first token's weights, with a backtracking line search.
fn fit(choices: &[&Choice], ridge: f64) -> [f64; FEATURES] {
    let mut w = FIRST_TOKEN_WEIGHTS;
    for _ in 0..100 {
        let (value, gradient, hessian) = objective(choices, &w, ridge);
        let Some(step) = solve(hessian, gradient.map(|g| -g)) else {
            break;
        };
        let slope: f64 = dot(&gradient, &step);
        let mut t = 1.0;
        let mut next = w;
        while t > 1e-10 {
            next = std::array::from_fn(|i| w[i] + t * step[i]);
            if objective(choices, &next, ridge).0 <= value + 1e-4 * t * slope {
                break;
            }
            t /= 2.0;
        }
        let moved = step.iter().map(|s| (t * s).abs()).fold(0.0, f64::max);
        w = next;
        if moved < 1e-9 {
            break;
        }
    }
    w
}

/// Mean negative log-likelihood of the best rollouts plus `ridge / 2 * |w - first token|^2`,
/// with its gradient and Hessian.
fn objective(
    choices: &[&Choice],
    w: &[f64; FEATURES],
    ridge: f64,
) -> (f64, [f64; FEATURES], [[f64; FEATURES]; FEATURES]) {
    let n = choices.len().max(1) as f64;
    let mut value = 0.0;
    let mut gradient = [0.0; FEATURES];
    let mut hessian = [[0.0; FEATURES]; FEATURES];
    for choice in choices {
        let logits: Vec<f64> = choice.features.iter().map(|f| dot(w, f)).collect();
        let p = softmax(&logits);
        value -= p[choice.best].max(f64::MIN_POSITIVE).ln() / n;
        let mean: [f64; FEATURES] = std::array::from_fn(|i| {
            p.iter()
                .zip(&choice.features)
                .map(|(pj, f)| pj * f[i])
                .sum()
        });
        for i in 0..FEATURES {
            gradient[i] += (mean[i] - choice.features[choice.best][i]) / n;
            for j in 0..FEATURES {
                let second: f64 = p
                    .iter()
                    .zip(&choice.features)
                    .map(|(pk, f)| pk * f[i] * f[j])
                    .sum();
                hessian[i][j] += (second - mean[i] * mean[j]) / n;
            }
        }
    }
    for i in 0..FEATURES {
        let off = w[i] - FIRST_TOKEN_WEIGHTS[i];
        value += ridge / 2.0 * off * off;
        gradient[i] += ridge * off;
        hessian[i][i] += ridge;
    }
    (value, gradient, hessian)
}

/// `a x = b` by Gaussian elimination with partial pivoting; `None` if `a` is singular.
fn solve(mut a: [[f64; FEATURES]; FEATURES], mut b: [f64; FEATURES]) -> Option<[f64; FEATURES]> {
    for col in 0..FEATURES {
        let pivot = (col..FEATURES).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..FEATURES {
            let factor = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (value, above) in a[row].iter_mut().zip(pivot_row).skip(col) {
                *value -= factor * above;
            }
            b[row] -= factor * b[col];
        }
    }
    let mut x = [0.0; FEATURES];
    for row in (0..FEATURES).rev() {
        let rest: f64 = (row + 1..FEATURES).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - rest) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_support::seeded::Uniform;

    /// Agents whose best rollout is drawn from a known conditional logit.
    fn drawn(weights: [f64; FEATURES], agents: usize, seed: u64) -> Vec<Choice> {
        let mut rng = Uniform::new(seed);
        (0..agents)
            .map(|_| {
                let features: Vec<[f64; FEATURES]> = (0..8)
                    .map(|_| std::array::from_fn(|_| rng.next_f64() * 3.0 - 1.5))
                    .collect();
                let logits: Vec<f64> = features.iter().map(|f| dot(&weights, f)).collect();
                let p = softmax(&logits);
                let u = rng.next_f64();
                let mut total = 0.0;
                let best = p
                    .iter()
                    .position(|pi| {
                        total += pi;
                        total > u
                    })
                    .unwrap_or(p.len() - 1);
                Choice {
                    kind: AgentType::Vehicle,
                    features,
                    best,
                }
            })
            .collect()
    }

    #[test]
    fn the_fit_recovers_the_weights_that_drew_the_choices() {
        let truth = [0.5, 1.5, -1.0, 0.25];
        let choices = drawn(truth, 4000, 7);
        let (confidence, fits) = calibrate(&choices, 2.0, 1e-6);
        for (got, want) in confidence.weights[0].iter().zip(truth) {
            assert!((got - want).abs() < 0.15, "{:?}", confidence.weights[0]);
        }
        assert!(fits[0].loss_fitted < fits[0].loss_first_token);
        assert_eq!(fits[0].agents, 4000);
        // Pedestrians and cyclists were not seen: they keep the first token's scores.
        assert_eq!(confidence.weights[1], FIRST_TOKEN_WEIGHTS);
        assert_eq!(fits[2].agents, 0);
    }

    #[test]
    fn linear_systems_are_solved_and_singular_ones_refused() {
        let mut a = [[0.0; FEATURES]; FEATURES];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = (i + 1) as f64;
            row[(i + 1) % FEATURES] = 1.0;
        }
        let x = [1.0, -2.0, 0.5, 3.0];
        let b: [f64; FEATURES] = std::array::from_fn(|i| dot(&a[i], &x));
        let solved = solve(a, b).unwrap();
        assert!(solved.iter().zip(x).all(|(s, x)| (s - x).abs() < 1e-12));
        assert_eq!(solve([[0.0; FEATURES]; FEATURES], b), None);
    }
}
