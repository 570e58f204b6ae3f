//! The burn devices a build can run the model on, by the names the command lines take. The CPU
//! devices are always there; the GPU ones only in builds with the `wgpu` or `cuda` feature
//! (off by default, so the default build stays CPU-only and compiles no GPU stack). A weights
//! file loads on any of them.

use burn::{prelude::Device, tensor::FloatDType};

/// A device by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceChoice {
    /// burn-flex, the CPU device (the faster of the two here).
    Flex,
    /// burn-ndarray, the other CPU device (deprecated upstream; kept for comparison).
    Ndarray,
    /// burn's wgpu device (Vulkan, Metal or DX12; the adapter wgpu prefers, or
    /// `CUBECL_WGPU_DEFAULT_DEVICE`).
    #[cfg(feature = "wgpu")]
    Wgpu,
    /// burn's CUDA device 0.
    #[cfg(feature = "cuda")]
    Cuda,
}

impl DeviceChoice {
    /// Every device this build has.
    pub const ALL: &'static [Self] = &[
        Self::Flex,
        Self::Ndarray,
        #[cfg(feature = "wgpu")]
        Self::Wgpu,
        #[cfg(feature = "cuda")]
        Self::Cuda,
    ];

    /// Its name on a command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flex => "flex",
            Self::Ndarray => "ndarray",
            #[cfg(feature = "wgpu")]
            Self::Wgpu => "wgpu",
            #[cfg(feature = "cuda")]
            Self::Cuda => "cuda",
        }
    }

    /// The device named `name`, or an error that lists what this build offers and how to get
    /// the GPU ones.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .copied()
            .find(|d| d.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|d| d.name()).collect();
                format!(
                    "unknown device {name:?}: this build has {} (wgpu and cuda need a build with \
                     --features wgpu or --features cuda)",
                    names.join(", ")
                )
            })
    }

    /// `count` devices of this kind to split training batches across: the first `count` GPUs
    /// the backend lists, or `count` workers on the one CPU device (each runs its share of a
    /// batch in its own thread); an error where the machine has fewer GPUs.
    pub fn devices(self, count: usize) -> Result<Vec<Device>, String> {
        if count <= 1 {
            return Ok(vec![self.device()]);
        }
        match self {
            Self::Flex | Self::Ndarray => Ok(vec![self.device(); count]),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => first_gpus(self, burn::tensor::DeviceType::Wgpu, count),
            #[cfg(feature = "cuda")]
            Self::Cuda => first_gpus(self, burn::tensor::DeviceType::Cuda, count),
        }
    }

    /// The burn device.
    pub fn device(self) -> Device {
        match self {
            Self::Flex => Device::flex(),
            #[allow(deprecated)]
            Self::Ndarray => Device::ndarray(),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
            #[cfg(feature = "cuda")]
            Self::Cuda => Device::cuda(0),
        }
    }
}

/// The float type a device stores and computes its tensors in. Half precision halves the
/// memory of weights and activations and, on GPUs with half-precision units, speeds the
/// matrix products (CubeCL's matrix kernels accumulate half-precision products in f32); the
/// engine's host-side attention reads the values as f32. Inference only: training stays in
/// f32 (burn 0.22 has no autocast or loss scaling, and Adam's small updates vanish in f16).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// Single precision, every device's default.
    F32,
    /// IEEE half precision (10-bit mantissa).
    F16,
    /// bfloat16 (8-bit mantissa, f32's range).
    Bf16,
}

impl Precision {
    const ALL: [Self; 3] = [Self::F32, Self::F16, Self::Bf16];

    /// Its name on a command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::F16 => "f16",
            Self::Bf16 => "bf16",
        }
    }

    /// The precision named `name`, or an error listing the names.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| format!("unknown float type {name:?}: f32, f16 or bf16"))
    }

    /// `choice`'s device, computing in this precision: an error where its backend cannot
    /// (ndarray computes only in f32; wgpu in f16 only on adapters with shader-f16) or where
    /// the device already holds tensors of another type (the type is set once per device and
    /// process, before its first tensor).
    pub fn device(self, choice: DeviceChoice) -> Result<Device, String> {
        let mut device = choice.device();
        let dtype = match self {
            Self::F32 => FloatDType::F32,
            Self::F16 => FloatDType::F16,
            Self::Bf16 => FloatDType::BF16,
        };
        if device.settings().float_dtype == dtype {
            return Ok(device);
        }
        if !device.supports_dtype(dtype) {
            return Err(format!(
                "the {} device cannot compute in {}",
                choice.name(),
                self.name()
            ));
        }
        device
            .configure(dtype)
            .map_err(|e| format!("the {} device in {}: {e:?}", choice.name(), self.name()))?;
        Ok(device)
    }
}

/// The first `count` devices the backend of `kind` lists.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn first_gpus(
    choice: DeviceChoice,
    kind: burn::tensor::DeviceType,
    count: usize,
) -> Result<Vec<Device>, String> {
    let listed = Device::enumerate(kind).into_vec();
    if listed.len() < count {
        return Err(format!(
            "{count} {} devices asked for, this machine has {}",
            choice.name(),
            listed.len()
        ));
    }
    Ok(listed.into_iter().take(count).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_device_parses_by_its_name_and_others_are_refused_with_the_list() {
        for &d in DeviceChoice::ALL {
            assert_eq!(DeviceChoice::parse(d.name()), Ok(d));
        }
        assert_eq!(DeviceChoice::Flex.devices(3).unwrap().len(), 3);
        for p in Precision::ALL {
            assert_eq!(Precision::parse(p.name()), Ok(p));
        }
        assert!(
            Precision::parse("f8")
                .unwrap_err()
                .contains("f32, f16 or bf16")
        );
        let err = Precision::Bf16.device(DeviceChoice::Ndarray).unwrap_err();
        assert_eq!(err, "the ndarray device cannot compute in bf16");
        assert_eq!(DeviceChoice::Ndarray.devices(0).unwrap().len(), 1);
        let err = DeviceChoice::parse("tpu").unwrap_err();
        assert!(
            err.contains("\"tpu\"") && err.contains("flex, ndarray"),
            "{err}"
        );
    }
}
