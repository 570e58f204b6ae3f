//! The MLP used throughout the network: `layers - 1` hidden blocks of Linear, BatchNorm and
//! ReLU, then a Linear. BatchNorm because the paper's training recipe freezes its statistics
//! late (section 6); at inference it uses its running statistics, so a row's output never
//! depends on the other rows of its batch.

use burn::{
    nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, Relu},
    prelude::*,
};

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
    pub(crate) fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let dims = x.dims();
        let width = dims[D - 1];
        let rows = dims[..D - 1].iter().product::<usize>();
        let mut h: Tensor<2> = x.reshape([rows, width]);
        for (linear, norm) in self.hidden.iter().zip(&self.norms) {
            h = self.activation.forward(norm.forward(linear.forward(h)));
        }
        let h = self.output.forward(h);
        let mut out = dims;
        out[D - 1] = h.dims()[1];
        h.reshape(out)
    }
}
