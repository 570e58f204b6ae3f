//! The relative pose encoding `Pos(i, j) = MLP(Fourier(dx, dy, dθ))` of eq. 3: how element `j`
//! sits in element `i`'s frame, the only geometry any attention sees.

use std::f64::consts::PI;

use burn::prelude::*;
use rayon::prelude::*;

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
    /// Whether the poses are encoded at all (the `relative_pose` ablation switch: off, every
    /// pose is encoded as the zero pose).
    #[config(default = true)]
    pub relative: bool,
}

/// Fourier features of a relative pose, then an MLP.
#[derive(Module, Debug)]
pub struct PoseEncoding {
    mlp: Mlp,
    bands: usize,
    length_scale: f64,
    relative: bool,
}

impl PoseEncodingConfig {
    /// Builds the encoding on `device`.
    pub(crate) fn init(&self, device: &Device) -> PoseEncoding {
        PoseEncoding {
            mlp: MlpConfig::new(features(self.bands), self.d_output, self.d_output).init(device),
            bands: self.bands,
            length_scale: self.length_scale,
            relative: self.relative,
        }
    }
}

/// Width of the Fourier features: sin and cos of each band of x, y and θ, plus scaled x and y.
fn features(bands: usize) -> usize {
    6 * bands + 2
}

impl PoseEncoding {
    /// # Shapes
    /// - `relative`: `rows x 3` relative poses `(dx, dy, dθ)`, row-major -> `[rows, d_output]`
    pub fn encode(&self, relative: &[f32], device: &Device) -> Tensor<2> {
        let rows = relative.len() / 3;
        let zero_poses;
        let relative = if self.relative {
            relative
        } else {
            zero_poses = vec![0.0; relative.len()];
            &zero_poses
        };
        let features = fourier(relative, self.bands, self.length_scale);
        let width = features.len() / rows.max(1);
        self.mlp.forward(Tensor::from_data(
            TensorData::new(features, [rows, width]),
            device,
        ))
    }
}

/// Poses per parallel task of [`fourier`].
const POSES_PER_TASK: usize = 512;

/// The Fourier features of each relative pose: sin and cos of `π 2^b x` and `π 2^b y` for
/// the `bands` bands `b` (distances over `length_scale`), of `b θ` for `b` in `1..=bands`,
/// then the scaled `x` and `y`.
///
/// On the host because poses are data (no gradient flows into them), in f64 by recurrences
/// (doubling for the spatial bands, angle addition for the angular ones): one sine and one
/// cosine per component instead of one per band, and no rounding of large angles to f32.
fn fourier(relative: &[f32], bands: usize, length_scale: f64) -> Vec<f32> {
    let width = features(bands);
    let rows = relative.len() / 3;
    let mut out = vec![0f32; rows * width];
    out.par_chunks_mut(width * POSES_PER_TASK)
        .zip(relative.par_chunks(3 * POSES_PER_TASK))
        .for_each(|(out, poses)| {
            for (row, pose) in out.chunks_mut(width).zip(poses.chunks(3)) {
                let x = f64::from(pose[0]) / length_scale;
                let y = f64::from(pose[1]) / length_scale;
                let theta = f64::from(pose[2]);
                let (sin, rest) = row.split_at_mut(bands);
                let (cos, rest) = rest.split_at_mut(bands);
                doubling(PI * x, sin, cos);
                let (sin, rest) = rest.split_at_mut(bands);
                let (cos, rest) = rest.split_at_mut(bands);
                doubling(PI * y, sin, cos);
                let (sin, rest) = rest.split_at_mut(bands);
                let (cos, rest) = rest.split_at_mut(bands);
                multiples(theta, sin, cos);
                rest[0] = x as f32;
                rest[1] = y as f32;
            }
        });
    out
}

/// `sin` and `cos` of `2^b a` for each band `b`.
fn doubling(a: f64, sin: &mut [f32], cos: &mut [f32]) {
    let (mut s, mut c) = a.sin_cos();
    for (sin, cos) in sin.iter_mut().zip(cos) {
        *sin = s as f32;
        *cos = c as f32;
        (s, c) = (2.0 * s * c, c * c - s * s);
    }
}

/// `sin` and `cos` of `b a` for `b` in `1..=bands`.
fn multiples(a: f64, sin: &mut [f32], cos: &mut [f32]) {
    let (s1, c1) = a.sin_cos();
    let (mut s, mut c) = (s1, c1);
    for (sin, cos) in sin.iter_mut().zip(cos) {
        *sin = s as f32;
        *cos = c as f32;
        (s, c) = (s * c1 + c * s1, c * c1 - s * s1);
    }
}
