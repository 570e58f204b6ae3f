//! Dropout whose masks come from a generator of the calling thread, which the trainer seeds for
//! each shard of each step ([`seed_masks`]). burn's own dropout draws from burn-flex's one
//! process-wide generator, which two data-parallel workers reach in whichever order they run:
//! two runs with the same seed then trained different models.

use std::cell::RefCell;

use amp_support::seeded::Uniform;
use burn::{
    module::{Flag, Param},
    prelude::*,
    tensor::TensorData,
};

thread_local! {
    static MASKS: RefCell<Uniform> = RefCell::new(Uniform::new(0));
}

/// Starts this thread's dropout masks from `seed`: the masks a forward pass draws on this thread
/// are then a function of the seed alone.
pub fn seed_masks(seed: u64) {
    MASKS.with(|masks| *masks.borrow_mut() = Uniform::new(seed));
}

/// Zeroes each element with probability `prob` and scales the kept ones by `1 / (1 - prob)`,
/// in training only: on a device without autodiff, or once frozen (burn's `freeze_group`
/// clears `training`, as it does for its own dropout), it passes its input through.
#[derive(Module, Debug)]
pub(crate) struct Dropout {
    prob: f64,
    training: Param<Flag>,
}

impl Dropout {
    /// A dropout of `prob` (in `[0, 1)`, as the config's validation guarantees).
    pub(crate) fn new(prob: f64) -> Self {
        Self {
            prob,
            training: Param::from_bool(true),
        }
    }

    /// # Shapes
    /// - `input`: any -> the same
    pub(crate) fn forward<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        if !self.training.is_enabled() || !input.device().is_autodiff() || self.prob <= 0.0 {
            return input;
        }
        let keep = 1.0 - self.prob;
        let scale = (1.0 / keep) as f32;
        let shape = input.shape();
        let mask: Vec<f32> = MASKS.with(|masks| {
            let mut masks = masks.borrow_mut();
            (0..shape.num_elements())
                .map(|_| if masks.next_f64() < keep { scale } else { 0.0 })
                .collect()
        });
        let mask = Tensor::from_data(TensorData::new(mask, shape), &input.device());
        input * mask
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: failing loudly is the point

    use super::*;

    fn masked(dropout: &Dropout, device: &Device, seed: u64) -> Vec<f32> {
        seed_masks(seed);
        let input = Tensor::<2>::ones([64, 32], device);
        dropout.forward(input).try_into_vec_as::<f32>().unwrap()
    }

    #[test]
    fn the_masks_follow_the_seed_whichever_thread_draws_them() {
        let device = Device::flex().autodiff();
        let dropout = Dropout::new(0.25);
        let here = masked(&dropout, &device, 7);
        let zeroed = here.iter().filter(|v| **v == 0.0).count();
        assert!(
            (300..=720).contains(&zeroed),
            "{zeroed} of 2048 zeroed at 0.25"
        );
        assert!(
            here.iter()
                .all(|v| *v == 0.0 || (*v - 1.0 / 0.75).abs() < 1e-6)
        );
        let there = std::thread::spawn({
            let (dropout, device) = (dropout.clone(), device.clone());
            move || masked(&dropout, &device, 7)
        })
        .join()
        .unwrap();
        assert_eq!(here, there, "same seed on another thread, same masks");
        assert_ne!(
            here,
            masked(&dropout, &device, 8),
            "another seed, other masks"
        );
    }

    #[test]
    fn it_passes_its_input_through_outside_training() {
        let ones = vec![1.0; 64 * 32];
        let dropout = Dropout::new(0.25);
        assert_eq!(masked(&dropout, &Device::flex(), 7), ones, "no autodiff");
        let frozen = dropout.freeze();
        assert_eq!(
            masked(&frozen, &Device::flex().autodiff(), 7),
            ones,
            "frozen"
        );
    }
}
