//! Weight-space interpolation of two trainings of one network (WiSE-FT, Wortsman et al.,
//! "Robust fine-tuning of zero-shot models", 2022): `(1 - w) * from + w * to`, every parameter
//! and BatchNorm running statistic alike. A model fine-tuned on new data often loses on data
//! unlike both; the interpolation with the model it started from keeps much of the gain and
//! recovers much of the robustness, at no training cost. It only means something when `to` was
//! fine-tuned from `from` (both then lie in one basin of the loss); two unrelated trainings
//! interpolate to noise.

use burn::{
    module::{Module, ModuleMapper, ModuleVisitor, Param},
    prelude::*,
};

use amp_scene::config::AmpConfig;

use crate::AmpNetwork;

/// Why two networks do not interpolate.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum InterpolationError {
    /// The weight of `to` is not a number in 0..=1.
    #[error("the interpolation weight must be a number in 0..=1, got {0}")]
    Weight(f64),
    /// The two are different architectures (their configs differ beyond inference settings).
    #[error("the two networks have different architectures: {0}")]
    Architecture(String),
    /// A parameter's shape, or the number of parameters, differs.
    #[error("the two networks' parameters differ: {0}")]
    Parameters(String),
}

impl AmpNetwork {
    /// `(1 - weight) * self + weight * to`, parameter by parameter, with `to`'s config and so
    /// its inference settings (fuse exponent, NMS distance, learned confidence: fitted to `to`,
    /// and the caller recalibrates the result anyway).
    pub fn interpolated(&self, to: &AmpNetwork, weight: f64) -> Result<Self, InterpolationError> {
        if !(0.0..=1.0).contains(&weight) {
            return Err(InterpolationError::Weight(weight));
        }
        let mut architecture = self.config().clone();
        architecture.fuse_tau = to.config().fuse_tau;
        architecture.nms_distance = to.config().nms_distance;
        architecture.confidence.clone_from(&to.config().confidence);
        if &architecture != to.config() {
            return Err(InterpolationError::Architecture(first_difference(
                &architecture,
                to.config(),
            )));
        }
        // `to` mapped, so the result is `to` in all but its parameters: config, anchors and
        // every setting come with it.
        let mut values = Values(Vec::new());
        self.visit(&mut values);
        let mut mix = Mix {
            other: values.0.into_iter(),
            weight: 1.0 - weight,
            problem: None,
        };
        let mixed = to.clone().map(&mut mix);
        if let Some(problem) = mix.problem {
            return Err(InterpolationError::Parameters(problem));
        }
        if mix.other.next().is_some() {
            return Err(InterpolationError::Parameters(
                "the first network has more parameters".into(),
            ));
        }
        Ok(mixed)
    }
}

/// The first config field (alphabetically) in which `a` and `b` differ, with both values.
fn first_difference(a: &AmpConfig, b: &AmpConfig) -> String {
    let (a, b) = (serde_json::to_value(a), serde_json::to_value(b));
    if let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) = (a, b) {
        for (field, value) in &a {
            let other = b.get(field).unwrap_or(&serde_json::Value::Null);
            if value != other {
                return format!("{field} is {value} against {other}");
            }
        }
    }
    "their configs differ".into()
}

/// Every float parameter's values, in module order.
struct Values(Vec<TensorData>);

impl ModuleVisitor for Values {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.val().into_data());
    }
}

/// Mixes each float parameter, `(1 - weight) * parameter + weight * other`, with the next of
/// `other`'s values, taken in the same module order.
struct Mix {
    other: std::vec::IntoIter<TensorData>,
    weight: f64,
    /// The first mismatch; parameters after it are left as they were.
    problem: Option<String>,
}

impl ModuleMapper for Mix {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.problem.is_some() {
            return param;
        }
        let Some(other) = self.other.next() else {
            self.problem = Some("the first network has fewer parameters".into());
            return param;
        };
        let shape = param.val().shape();
        if other.shape() != &shape {
            self.problem = Some(format!(
                "a parameter of shape {:?} against {shape:?}",
                other.shape()
            ));
            return param;
        }
        let weight = self.weight;
        param.map(|tensor| {
            let other = Tensor::<D>::from_data(other, &tensor.device());
            tensor.mul_scalar(1.0 - weight) + other.mul_scalar(weight)
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // test code: failing loudly is the point
mod tests {
    use super::*;
    use crate::Anchors;

    fn values(network: &AmpNetwork) -> Vec<f32> {
        let mut values = Values(Vec::new());
        network.visit(&mut values);
        values
            .0
            .into_iter()
            .flat_map(|d| d.try_to_vec::<f32>().unwrap())
            .collect()
    }

    fn two_tiny() -> (AmpNetwork, AmpNetwork) {
        let (config, device) = (AmpConfig::tiny(), Device::flex());
        let anchors = Anchors::spread(&config);
        let from = AmpNetwork::new(&config, &anchors, &device);
        let to = AmpNetwork::new(&config, &anchors, &device).with_fuse_tau(0.25);
        (from, to)
    }

    #[test]
    fn mixes_every_parameter_and_takes_the_second_networks_settings() {
        let (from, to) = two_tiny();
        let (a, b) = (values(&from), values(&to));
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).any(|(x, y)| x != y), "two draws differ");
        let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| (p - q).abs() <= 1e-6);
        let at = |w: f64| values(&from.interpolated(&to, w).unwrap());
        assert!(close(&at(0.0), &a));
        assert!(close(&at(1.0), &b));
        let middle: Vec<f32> = a.iter().zip(&b).map(|(x, y)| 0.75 * x + 0.25 * y).collect();
        assert!(close(&at(0.25), &middle));
        let mixed = from.interpolated(&to, 0.5).unwrap();
        assert_eq!(mixed.config(), to.config());
    }

    #[test]
    fn refuses_other_architectures_and_weights_outside_0_to_1() {
        let (from, to) = two_tiny();
        for weight in [-0.1, 1.5, f64::NAN] {
            let refused = from.interpolated(&to, weight).unwrap_err();
            assert!(
                matches!(refused, InterpolationError::Weight(_)),
                "{refused}"
            );
        }
        let small = AmpConfig::small();
        let other = AmpNetwork::new(&small, &Anchors::spread(&small), &Device::flex());
        let refused = from.interpolated(&other, 0.5).unwrap_err();
        assert!(
            matches!(&refused, InterpolationError::Architecture(m) if m.contains(" is ") && m.contains(" against ")),
            "{refused}"
        );
    }
}
