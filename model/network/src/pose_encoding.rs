//! The relative pose encoding `Pos(i, j) = MLP(Fourier(dx, dy, dθ))` of eq. 3: how element `j`
//! sits in element `i`'s frame, the only geometry any attention sees.

use std::f64::consts::PI;

use burn::prelude::*;

use super::mlp::{Mlp, MlpConfig};

/// Shape of a [`PoseEncoding`].
#[derive(Config, Debug)]
pub(crate) struct PoseEncodingConfig {
    /// Frequencies per component.
    pub bands: usize,
    /// Output width.
    pub d_output: usize,
    /// Distances are divided by this (metres) before the Fourier features: the lowest
    /// frequency's period is twice this.
    #[config(default = 100.0)]
    pub length_scale: f64,
}

/// Fourier features of a relative pose, then an MLP.
#[derive(Module, Debug)]
pub struct PoseEncoding {
    mlp: Mlp,
    bands: usize,
    length_scale: f64,
}

impl PoseEncodingConfig {
    /// Builds the encoding on `device`.
    pub(crate) fn init(&self, device: &Device) -> PoseEncoding {
        PoseEncoding {
            mlp: MlpConfig::new(features(self.bands), self.d_output, self.d_output).init(device),
            bands: self.bands,
            length_scale: self.length_scale,
        }
    }
}

/// Width of the Fourier features: sin and cos of each band of x, y and θ, plus scaled x and y.
fn features(bands: usize) -> usize {
    6 * bands + 2
}

impl PoseEncoding {
    /// # Shapes
    /// - `relative`: `[..., 3]` relative poses `(dx, dy, dθ)` -> `[..., d_output]`
    pub fn forward<const D: usize>(&self, relative: Tensor<D>) -> Tensor<D> {
        let device = relative.device();
        let xy = relative.clone().slice_dim(D - 1, 0..2) / self.length_scale;
        let theta = relative.slice_dim(D - 1, 2..3);
        let spatial: Vec<f32> = (0..self.bands)
            .map(|b| (PI * 2f64.powi(b as i32)) as f32)
            .collect();
        let angular: Vec<f32> = (1..=self.bands).map(|b| b as f32).collect();
        let spatial = Tensor::<1>::from_data(TensorData::new(spatial, [self.bands]), &device);
        let angular = Tensor::<1>::from_data(TensorData::new(angular, [self.bands]), &device);
        let x = xy.clone().slice_dim(D - 1, 0..1) * broadcast::<D>(spatial.clone());
        let y = xy.clone().slice_dim(D - 1, 1..2) * broadcast::<D>(spatial);
        let t = theta * broadcast::<D>(angular);
        let fourier = Tensor::cat(
            vec![
                x.clone().sin(),
                x.cos(),
                y.clone().sin(),
                y.cos(),
                t.clone().sin(),
                t.cos(),
                xy,
            ],
            D - 1,
        );
        self.mlp.forward(fourier)
    }
}

/// A `[n]` tensor as `[1, ..., 1, n]`, to broadcast along the last axis.
fn broadcast<const D: usize>(t: Tensor<1>) -> Tensor<D> {
    let mut shape = [1usize; D];
    shape[D - 1] = t.dims()[0];
    t.reshape(shape)
}
