//! The MLP used throughout the network: `layers - 1` hidden blocks of Linear, BatchNorm and
//! ReLU, then a Linear. BatchNorm because the paper's training recipe freezes its statistics
//! late (section 6); at inference it uses its running statistics, so a row's output never
//! depends on the other rows of its batch.

use burn::{
    nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, Relu},
    prelude::*,
};
use rayon::prelude::*;

mod host;

pub(crate) use host::HostMlp;

/// Rows per block below which an inference forward is not split across cores.
const PARALLEL_ROWS: usize = 1024;

/// Shape of an [`Mlp`].
#[derive(Config, Debug)]
pub(crate) struct MlpConfig {
    /// Input width.
    pub d_input: usize,
    /// Width of the hidden blocks.
    pub d_hidden: usize,
    /// Output width.
    pub d_output: usize,
    /// Linear layers in all (at least 1).
    #[config(default = 2)]
    pub layers: usize,
}

/// Linear, BatchNorm, ReLU blocks and a final Linear.
#[derive(Module, Debug)]
pub(crate) struct Mlp {
    hidden: Vec<Linear>,
    norms: Vec<BatchNorm>,
    output: Linear,
    activation: Relu,
}

impl MlpConfig {
    /// Builds the MLP on `device`.
    pub(crate) fn init(&self, device: &Device) -> Mlp {
        let blocks = self.layers.max(1) - 1;
        let width = |i: usize| if i == 0 { self.d_input } else { self.d_hidden };
        Mlp {
            hidden: (0..blocks)
                .map(|i| LinearConfig::new(width(i), self.d_hidden).init(device))
                .collect(),
            norms: (0..blocks)
                .map(|_| BatchNormConfig::new(self.d_hidden).init(device))
                .collect(),
            output: LinearConfig::new(width(blocks), self.d_output).init(device),
            activation: Relu::new(),
        }
    }
}

impl Mlp {
    /// # Shapes
    /// - `x`: `[..., d_input]` -> `[..., d_output]`
    ///
    /// Off autodiff (inference, where BatchNorm uses its running statistics and rows are
    /// independent) a large input is split into one block of rows per core: burn-flex runs
    /// each of these matrix products on one thread, and a single scene's encoder and pose
    /// encodings would otherwise leave the other cores idle.
    pub(crate) fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let dims = x.dims();
        let width = dims[D - 1];
        let rows = dims[..D - 1].iter().product::<usize>();
        let h: Tensor<2> = x.reshape([rows, width]);
        let parts = (rows / PARALLEL_ROWS).min(rayon::current_num_threads());
        let h = if parts > 1 && !h.device().is_autodiff() {
            let size = rows.div_ceil(parts);
            let blocks: Vec<Tensor<2>> = (0..parts)
                .into_par_iter()
                .map(|p| self.layers(h.clone().slice_dim(0, p * size..((p + 1) * size).min(rows))))
                .collect();
            Tensor::cat(blocks, 0)
        } else {
            self.layers(h)
        };
        let mut out = dims;
        out[D - 1] = h.dims()[1];
        h.reshape(out)
    }

    /// Output width.
    pub(crate) fn outputs(&self) -> usize {
        self.output.weight.dims()[1]
    }

    /// The layers over `[rows, d_input]`.
    fn layers(&self, mut h: Tensor<2>) -> Tensor<2> {
        for (linear, norm) in self.hidden.iter().zip(&self.norms) {
            h = self.activation.forward(norm.forward(linear.forward(h)));
        }
        self.output.forward(h)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: failing loudly is the point

    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn rows_split_across_cores_give_what_each_gives_alone() {
        let device = Device::flex();
        device.seed(6);
        let mlp = MlpConfig::new(8, 16, 4).with_layers(3).init(&device);
        let rows = 3 * PARALLEL_ROWS + 7;
        let x = Tensor::<2>::random([rows, 8], Distribution::Normal(0.0, 1.0), &device);
        let whole = mlp.forward(x.clone()).try_into_vec_as::<f32>().unwrap();
        let mut alone = Vec::new();
        for start in (0..rows).step_by(100) {
            let block = x.clone().slice_dim(0, start..(start + 100).min(rows));
            alone.extend(mlp.forward(block).try_into_vec_as::<f32>().unwrap());
        }
        let gap = whole
            .iter()
            .zip(&alone)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert_eq!(whole.len(), rows * 4);
        assert!(gap < 1e-5, "split forward differs by {gap}");
    }
}
