//! An [`Mlp`] evaluated on the host, for inference passes that stay off burn (the pose
//! encodings of every neighbour pair): BatchNorm's running statistics folded into the Linear
//! before it, then the layers as blocked matrix products over rows already in cache.

use super::Mlp;
use crate::{
    attention::host,
    kernels::{matmul, relu},
};

/// One folded layer: `x W + b`, then ReLU unless it is the last.
#[derive(Debug)]
struct HostLinear {
    /// `[inputs, outputs]` row-major, as burn's `Linear` stores it.
    weight: Vec<f32>,
    /// `[outputs]`.
    bias: Vec<f32>,
    outputs: usize,
    relu: bool,
}

/// The layers of an [`Mlp`] on the host (inference: BatchNorm uses its running statistics).
#[derive(Debug)]
pub(crate) struct HostMlp {
    layers: Vec<HostLinear>,
}

impl Mlp {
    /// The MLP on the host, each BatchNorm folded into its Linear:
    /// `(x W + b - mean) γ / sqrt(var + ε) + β = x (W s) + ((b - mean) s + β)`, `s = γ / sqrt(var + ε)`.
    pub(crate) fn host(&self) -> HostMlp {
        let linear = |linear: &burn::nn::Linear| {
            let weight = host(linear.weight.val());
            let outputs = linear.weight.dims()[1];
            let bias = linear
                .bias
                .as_ref()
                .map_or_else(|| vec![0.0; outputs], |b| host(b.val()));
            (weight, bias, outputs)
        };
        let mut layers: Vec<HostLinear> = self
            .hidden
            .iter()
            .zip(&self.norms)
            .map(|(l, norm)| {
                let (mut weight, mut bias, outputs) = linear(l);
                let gamma = host(norm.gamma.val());
                let beta = host(norm.beta.val());
                let mean = host(norm.running_mean.value());
                let var = host(norm.running_var.value());
                let scale: Vec<f32> = gamma
                    .iter()
                    .zip(&var)
                    .map(|(g, v)| (f64::from(*g) / (f64::from(*v) + norm.epsilon).sqrt()) as f32)
                    .collect();
                for row in weight.chunks_mut(outputs) {
                    for (w, s) in row.iter_mut().zip(&scale) {
                        *w *= s;
                    }
                }
                for (j, b) in bias.iter_mut().enumerate() {
                    *b = (*b - mean[j]) * scale[j] + beta[j];
                }
                HostLinear {
                    weight,
                    bias,
                    outputs,
                    relu: true,
                }
            })
            .collect();
        let (weight, bias, outputs) = linear(&self.output);
        layers.push(HostLinear {
            weight,
            bias,
            outputs,
            relu: false,
        });
        HostMlp { layers }
    }
}

impl HostMlp {
    /// Output width.
    pub(crate) fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// `x` (`[rows, inputs]`) through every layer into `out` (`[rows, outputs]`), the hidden
    /// rows in `scratch`. Call it under a [`pulp::Arch::dispatch`] to get vector code.
    #[inline(always)]
    pub(crate) fn forward(&self, x: &[f32], out: &mut [f32], scratch: &mut [Vec<f32>; 2]) {
        let Some((last, hidden)) = self.layers.split_last() else {
            return;
        };
        let rows = out.len() / last.outputs.max(1);
        let [current, spare] = scratch;
        let (mut current, mut spare) = (current, spare);
        let mut width = None;
        for layer in hidden {
            let written = rows * layer.outputs;
            spare.resize(written, 0.0);
            let input = width.map_or(x, |w| &current[..w]);
            apply(layer, input, &mut spare[..written]);
            std::mem::swap(&mut current, &mut spare);
            width = Some(written);
        }
        apply(last, width.map_or(x, |w| &current[..w]), out);
    }
}

/// One layer over `input` into `out`.
#[inline(always)]
fn apply(layer: &HostLinear, input: &[f32], out: &mut [f32]) {
    matmul(out, input, &layer.weight, layer.outputs);
    for row in out.chunks_mut(layer.outputs) {
        for (o, b) in row.iter_mut().zip(&layer.bias) {
            *o += b;
        }
        if layer.relu {
            relu(row);
        }
    }
}

#[cfg(test)]
mod tests {
    use amp_test_kit::tensors::{max_difference, values};
    use burn::{module::RunningState, prelude::*, tensor::Distribution};

    use super::super::MlpConfig;

    /// Rows through the host MLP equal burn's inference forward, with BatchNorm statistics
    /// far from the identity and widths that leave partial register blocks (37 rows, 20 and
    /// 24 columns).
    #[test]
    fn host_forward_equals_the_tensor_forward() {
        let device = Device::flex();
        device.seed(11);
        let mut mlp = MlpConfig::new(50, 24, 20).with_layers(3).init(&device);
        let vector = |low: f64, high: f64| {
            Tensor::<1>::random([24], Distribution::Uniform(low, high), &device)
        };
        for norm in &mut mlp.norms {
            norm.running_mean = RunningState::new(vector(-2.0, 2.0));
            norm.running_var = RunningState::new(vector(0.1, 4.0));
            norm.gamma = burn::module::Param::from_tensor(vector(0.5, 1.5));
            norm.beta = burn::module::Param::from_tensor(vector(-1.0, 1.0));
        }
        let rows = 37;
        let x = Tensor::<2>::random([rows, 50], Distribution::Normal(0.0, 1.0), &device);
        let expected = values(mlp.forward(x.clone()));
        let host = mlp.host();
        let input = values(x);
        let mut out = vec![f32::NAN; rows * host.outputs()];
        host.forward(&input, &mut out, &mut [Vec::new(), Vec::new()]);
        assert_eq!(host.outputs(), 20);
        let gap = max_difference(&expected, &out);
        assert!(gap < 1e-4, "host forward differs by {gap}");
        assert!(expected.iter().any(|v| v.abs() > 0.1), "a trivial output");
    }
}
