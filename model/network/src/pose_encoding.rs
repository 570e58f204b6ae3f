//! The relative pose encoding `Pos(i, j) = MLP(Fourier(dx, dy, dθ))` of eq. 3: how element `j`
//! sits in element `i`'s frame, the only geometry any attention sees.

use std::f64::consts::PI;

use burn::prelude::*;
use rayon::prelude::*;

use super::{
    kernels::sin_cos,
    mlp::{HostMlp, Mlp, MlpConfig},
};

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
pub(crate) struct PoseEncoding {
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
    pub(crate) fn encode(&self, relative: &[f32], device: &Device) -> Tensor<2> {
        let rows = relative.len() / 3;
        let fourier = fourier(&self.poses(relative), self.bands, self.length_scale);
        self.mlp.forward(Tensor::from_data(
            TensorData::new(fourier, [rows, features(self.bands)]),
            device,
        ))
    }

    /// [`Self::encode`] of each of `lists` on the host, for inference (BatchNorm on its
    /// running statistics): `rows x d_output` row-major each. The Fourier features and both
    /// layers of a block of poses are computed together while they are in cache, with no tensor
    /// made or read back; the MLP is read off its tensors and folded once for all the lists.
    pub(crate) fn encode_host<const N: usize>(&self, lists: [&[f32]; N]) -> [Vec<f32>; N] {
        let mlp = self.mlp.host();
        lists.map(|relative| self.encode_with(&mlp, relative))
    }

    /// One list of poses through `mlp`, this encoding's MLP on the host.
    fn encode_with(&self, mlp: &HostMlp, relative: &[f32]) -> Vec<f32> {
        let relative = self.poses(relative);
        let width = mlp.outputs();
        let mut out = vec![0f32; relative.len() / 3 * width];
        let arch = pulp::Arch::new();
        out.par_chunks_mut(width * POSES_PER_TASK)
            .zip(relative.par_chunks(3 * POSES_PER_TASK))
            .for_each_init(
                || (Vec::new(), [Vec::new(), Vec::new()]),
                |(features, hidden), (out, poses)| {
                    arch.dispatch(EncodeTask {
                        encoding: self,
                        mlp,
                        poses,
                        out,
                        features,
                        hidden,
                    })
                },
            );
        out
    }

    /// Width of an encoding.
    pub(crate) fn width(&self) -> usize {
        self.mlp.outputs()
    }

    /// The poses as encoded: all zero when the encoding is switched off.
    fn poses<'a>(&self, relative: &'a [f32]) -> std::borrow::Cow<'a, [f32]> {
        if self.relative {
            relative.into()
        } else {
            vec![0.0; relative.len()].into()
        }
    }
}

/// One block of poses of [`PoseEncoding::encode_host`], run under the widest vector
/// instructions the CPU has.
struct EncodeTask<'a> {
    encoding: &'a PoseEncoding,
    mlp: &'a HostMlp,
    poses: &'a [f32],
    out: &'a mut [f32],
    features: &'a mut Vec<f32>,
    hidden: &'a mut [Vec<f32>; 2],
}

impl pulp::WithSimd for EncodeTask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let bands = self.encoding.bands;
        let width = features(bands);
        self.features.resize(self.poses.len() / 3 * width, 0.0);
        for (row, pose) in self.features.chunks_mut(width).zip(self.poses.chunks(3)) {
            fourier_row(pose, row, bands, self.encoding.length_scale);
        }
        self.mlp.forward(self.features, self.out, self.hidden);
    }
}

/// Poses per parallel task of [`fourier`] and [`PoseEncoding::encode_host`].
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
                fourier_row(pose, row, bands, length_scale);
            }
        });
    out
}

/// The Fourier features of one pose `(dx, dy, dθ)` into `row`.
#[inline(always)]
fn fourier_row(pose: &[f32], row: &mut [f32], bands: usize, length_scale: f64) {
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

/// `sin` and `cos` of `2^b a` for each band `b`.
#[inline(always)]
fn doubling(a: f64, sin: &mut [f32], cos: &mut [f32]) {
    let (mut s, mut c) = sin_cos(a);
    for (sin, cos) in sin.iter_mut().zip(cos) {
        *sin = s as f32;
        *cos = c as f32;
        (s, c) = (2.0 * s * c, c * c - s * s);
    }
}

/// `sin` and `cos` of `b a` for `b` in `1..=bands`.
#[inline(always)]
fn multiples(a: f64, sin: &mut [f32], cos: &mut [f32]) {
    let (s1, c1) = sin_cos(a);
    let (mut s, mut c) = (s1, c1);
    for (sin, cos) in sin.iter_mut().zip(cos) {
        *sin = s as f32;
        *cos = c as f32;
        (s, c) = (s * c1 + c * s1, c * c1 - s * s1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use amp_test_kit::tensors::{max_difference, values};

    /// The host encoding of the inference passes equals the tensor one, with the encoding on
    /// and switched off (every pose the zero pose), over more poses than one task holds.
    #[test]
    fn host_encoding_equals_the_tensor_encoding() {
        let device = Device::flex();
        device.seed(5);
        let rows = POSES_PER_TASK + 77;
        let relative: Vec<f32> = (0..rows * 3)
            .map(|i| ((i * 7919) % 1000) as f32 / 10.0 - 50.0)
            .collect();
        for relative_on in [true, false] {
            let encoding = PoseEncodingConfig::new(8, 32)
                .with_relative(relative_on)
                .init(&device);
            let expected = values(encoding.encode(&relative, &device));
            let [host] = encoding.encode_host([&relative]);
            assert_eq!(host.len(), rows * 32);
            let gap = max_difference(&expected, &host);
            assert!(gap < 1e-4, "relative {relative_on}: differs by {gap}");
        }
    }
}
