//! The training loop: AdamW with gradient clipping, a step learning-rate schedule, BatchNorm
//! statistics frozen late and dropout off for the last epochs (the paper's section 6 recipe),
//! checkpoints that resume exactly, batches split across devices where several are given
//! ([`Trainer::with_replicas`], see [`super::parallel`]).
//!
//! A checkpoint directory holds the weights (`model.ampw`, the validation module: running
//! statistics included), the optimizer moments (`optimizer.bpk`) and `state.json` (epoch,
//! options, loss history). Every random choice derives from the seed, the epoch and the step
//! (the dropout masks from the seed, the step and the shard, whichever thread draws them:
//! [`amp_network::dropout`]), so a run on one device resumed from a checkpoint continues exactly
//! as the uninterrupted run would. With replicas on a CPU device two runs still differ: before
//! the freeze BatchNorm's running statistics are shared by the workers' threads and averaged
//! whenever one reads them (burn's `RunningState`), and with BatchNorm frozen a `tiny` run of a
//! few steps still differed in 1 of 3 tries (a source not found yet; a parallel kernel's
//! reduction order under two workers is the suspect).

use std::path::Path;

use burn::{
    grad_clipping::GradientClippingConfig,
    module::{Module, ParamGroup},
    optim::{AdamWConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer},
    prelude::*,
};
use serde::{Deserialize, Serialize};

use super::{
    TrainingError,
    loss::{LossParts, forward_objective},
    parallel::Replica,
    sample::TrainingSample,
};
use amp_network::{AmpNetwork, Anchors, dropout, weights};
use amp_support::seeded::mix;

/// How a run trains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Passes over the training set.
    pub epochs: usize,
    /// Scenes per optimizer step.
    pub batch_size: usize,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Epochs (1-based, at their start) at which the learning rate halves.
    pub lr_halvings: Vec<usize>,
    /// AdamW weight decay.
    pub weight_decay: f32,
    /// Per-tensor gradient norm clip.
    pub grad_clip: f32,
    /// From this epoch (0-based) on, BatchNorm statistics are frozen.
    pub freeze_batch_norm_from: usize,
    /// Dropout is off for this many final epochs.
    pub dropout_off_last: usize,
    /// Seeds the shuffle and dropout.
    pub seed: u64,
}

/// One point of the loss curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Optimizer steps taken so far.
    pub step: usize,
    /// Fractional epoch.
    pub epoch: f64,
    /// Learning rate of the step.
    pub learning_rate: f64,
    /// Training loss of the step's batch.
    pub train: LossParts,
    /// Validation loss, on epoch ends.
    pub validation: Option<LossParts>,
}

/// What survives between runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs completed.
    pub epochs_done: usize,
    /// Optimizer steps taken.
    pub steps: usize,
    /// Training seconds spent so far, over all runs.
    pub seconds: f64,
    /// The loss curve.
    pub curve: Vec<CurvePoint>,
}

/// Progress of one step, for the progress display.
#[derive(Clone, Copy, Debug)]
pub struct StepReport {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Batch within the epoch.
    pub batch: usize,
    /// Batches per epoch.
    pub batches: usize,
    /// Loss of the batch.
    pub loss: LossParts,
    /// Scenes per second over the epoch so far.
    pub scenes_per_second: f64,
}

/// A model being trained.
pub struct Trainer {
    network: AmpNetwork,
    optimizer: ModuleOptimizer,
    anchors: Anchors,
    options: TrainOptions,
    state: TrainState,
    device: Device,
    /// Workers of the other devices a batch is split across.
    replicas: Vec<Replica>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("options", &self.options)
            .field("state", &self.state)
            .field("replicas", &self.replicas)
            .finish_non_exhaustive()
    }
}

const WEIGHTS_FILE: &str = "model.ampw";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const STATE_FILE: &str = "state.json";

impl Trainer {
    /// Starts training `network`, built on a plain device; `device` is that device's autodiff
    /// counterpart, where batches are made.
    pub fn new(
        network: AmpNetwork,
        options: TrainOptions,
        device: &Device,
    ) -> Result<Self, TrainingError> {
        let anchors = network.detokenizer().anchors()?;
        let mut trainer = Self {
            network: network.train(),
            optimizer: optimizer(&options),
            anchors,
            options,
            state: TrainState {
                epochs_done: 0,
                steps: 0,
                seconds: 0.0,
                curve: Vec::new(),
            },
            device: device.clone(),
            replicas: Vec::new(),
        };
        trainer.apply_schedule(0);
        Ok(trainer)
    }

    /// Continues the run checkpointed in `dir` with `options` (epochs may grow).
    pub fn resume(
        dir: &Path,
        options: TrainOptions,
        device: &Device,
    ) -> Result<Self, TrainingError> {
        let network = weights::load(&dir.join(WEIGHTS_FILE), device)?.train();
        let optimizer = optimizer(&options)
            .load(dir.join(OPTIMIZER_FILE))
            .map_err(|e| {
                TrainingError::Checkpoint(format!("{}: {e:?}", dir.join(OPTIMIZER_FILE).display()))
            })?;
        let text = std::fs::read_to_string(dir.join(STATE_FILE)).map_err(|e| {
            TrainingError::Checkpoint(format!("{}: {e}", dir.join(STATE_FILE).display()))
        })?;
        let state: TrainState = serde_json::from_str(&text).map_err(|e| {
            TrainingError::Checkpoint(format!("{}: {e}", dir.join(STATE_FILE).display()))
        })?;
        let anchors = network.detokenizer().anchors()?;
        let epoch = state.epochs_done;
        let mut trainer = Self {
            network,
            optimizer,
            anchors,
            options,
            state,
            device: device.clone(),
            replicas: Vec::new(),
        };
        trainer.apply_schedule(epoch);
        Ok(trainer)
    }

    /// Splits every batch between this trainer's device and `devices` (autodiff devices, one
    /// worker thread each; a CPU device may be named more than once), summing the gradients on
    /// the trainer's device. The objective and the checkpoints are the same as on one device.
    pub fn with_replicas(mut self, devices: &[Device]) -> Self {
        let main = self.device.clone().without_autodiff();
        self.replicas = devices
            .iter()
            .map(|d| Replica::start(d.clone(), main.clone(), self.anchors.clone()))
            .collect();
        self
    }

    /// The run so far.
    pub fn state(&self) -> &TrainState {
        &self.state
    }

    /// The options.
    pub fn options(&self) -> &TrainOptions {
        &self.options
    }

    /// The trained network, ready for inference.
    pub fn network(&self) -> AmpNetwork {
        self.network.valid()
    }

    /// The learning rate of an epoch.
    pub fn learning_rate(&self, epoch: usize) -> f64 {
        let halvings = self
            .options
            .lr_halvings
            .iter()
            .filter(|&&e| e <= epoch)
            .count();
        self.options.learning_rate / f64::from(1u32 << halvings.min(30))
    }

    /// Runs one epoch over `train` and validates on `validation`; `report` sees every step.
    pub fn run_epoch(
        &mut self,
        train: &[TrainingSample],
        validation: &[TrainingSample],
        report: &mut dyn FnMut(&StepReport),
    ) -> Result<(), TrainingError> {
        let epoch = self.state.epochs_done;
        self.apply_schedule(epoch);
        let lr = self.learning_rate(epoch);
        let order = shuffled(train.len(), self.options.seed, epoch);
        let batches: Vec<&[usize]> = order.chunks(self.options.batch_size.max(1)).collect();
        let started = std::time::Instant::now();
        let mut scenes = 0usize;
        for (b, batch) in batches.iter().enumerate() {
            let samples: Vec<&TrainingSample> = batch.iter().map(|&i| &train[i]).collect();
            let loss = self.step(&samples, lr)?;
            scenes += samples.len();
            let elapsed = started.elapsed().as_secs_f64();
            self.state.curve.push(CurvePoint {
                step: self.state.steps,
                epoch: epoch as f64 + (b + 1) as f64 / batches.len() as f64,
                learning_rate: lr,
                train: loss,
                validation: None,
            });
            report(&StepReport {
                epoch,
                batch: b,
                batches: batches.len(),
                loss,
                scenes_per_second: scenes as f64 / elapsed.max(1e-9),
            });
        }
        self.state.seconds += started.elapsed().as_secs_f64();
        let validation_loss = self.validate(validation)?;
        if let Some(last) = self.state.curve.last_mut() {
            last.validation = validation_loss;
        }
        self.state.epochs_done += 1;
        Ok(())
    }

    fn apply_schedule(&mut self, epoch: usize) {
        let network = self.network.clone();
        let freeze = self.network.config().ablation.batch_norm_freeze;
        let network = if freeze && epoch >= self.options.freeze_batch_norm_from {
            network.freeze_group(ParamGroup::from_predicates(vec!["norms", "training"]))
        } else {
            network
        };
        self.network = if epoch + self.options.dropout_off_last >= self.options.epochs {
            network.freeze_group(ParamGroup::from_predicates(vec!["dropout", "training"]))
        } else {
            network
        };
    }

    fn step(&mut self, samples: &[&TrainingSample], lr: f64) -> Result<LossParts, TrainingError> {
        let (grads, parts) = self.gradients(samples)?;
        if !parts.total.is_finite() {
            return Err(TrainingError::Diverged {
                step: self.state.steps,
                loss: parts.total,
            });
        }
        self.network = self.optimizer.step(lr, self.network.clone(), grads);
        self.state.steps += 1;
        Ok(parts)
    }

    /// The gradient of the objective over one batch, as a step takes it, and the batch's loss:
    /// the batch in consecutive shards, one per device (fewer for a batch smaller than the
    /// devices), each averaged by the whole batch's counts, the gradients summed.
    pub fn gradients(
        &self,
        samples: &[&TrainingSample],
    ) -> Result<(GradientsParams, LossParts), TrainingError> {
        let shard = samples.len().div_ceil(1 + self.replicas.len()).max(1);
        let mut shards = samples.chunks(shard);
        let own = shards.next().unwrap_or_default();
        let helpers: Vec<&Replica> = self
            .replicas
            .iter()
            .zip(shards)
            .enumerate()
            .map(|(i, (replica, samples))| {
                (replica.forward(&self.network, samples, self.mask_seed(i + 1))).map(|()| replica)
            })
            .collect::<Result<_, _>>()?;
        dropout::seed_masks(self.mask_seed(0));
        let objective = forward_objective(&self.network, own, &self.anchors, &self.device);
        let mut batch = objective.counts();
        for replica in &helpers {
            batch = batch + replica.counts()?;
        }
        for replica in &helpers {
            replica.backward(batch)?;
        }
        let (loss, own_parts) = objective.averaged(batch);
        let mut sum = GradientsAccumulator::new();
        sum.accumulate(
            &self.network,
            GradientsParams::from_grads(loss.backward(), &self.network),
        );
        let mut parts = vec![own_parts];
        for replica in &helpers {
            let (grads, shard_parts) = replica.gradients()?;
            sum.accumulate(&self.network, grads);
            parts.push(shard_parts);
        }
        Ok((sum.grads(), LossParts::sum(&parts)))
    }

    /// The seed of the dropout masks of one shard of this step: a function of the run's seed,
    /// the step and the shard, whichever thread draws them and when.
    fn mask_seed(&self, shard: usize) -> u64 {
        mix(self.options.seed ^ 0xd509 ^ ((self.state.steps as u64) << 16) ^ shard as u64)
    }

    /// The mean teacher-forced loss over `samples` with the inference module (no gradients,
    /// running statistics, no dropout); `None` without samples.
    pub fn validate(&self, samples: &[TrainingSample]) -> Result<Option<LossParts>, TrainingError> {
        if samples.is_empty() {
            return Ok(None);
        }
        let network = self.network.valid();
        let device = network
            .devices()
            .first()
            .cloned()
            .unwrap_or_else(|| self.device.clone());
        let mut parts = Vec::new();
        for batch in samples.chunks(self.options.batch_size.max(1)) {
            let refs: Vec<&TrainingSample> = batch.iter().collect();
            let objective = forward_objective(&network, &refs, &self.anchors, &device);
            let counts = objective.counts();
            parts.push(objective.averaged(counts).1);
        }
        Ok(Some(LossParts::mean(&parts)))
    }

    /// Writes the checkpoint to `dir` (created if needed).
    pub fn save(&self, dir: &Path) -> Result<(), TrainingError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| TrainingError::Checkpoint(format!("{}: {e}", dir.display())))?;
        weights::save(&self.network.valid(), &dir.join(WEIGHTS_FILE))?;
        self.optimizer.save(dir.join(OPTIMIZER_FILE)).map_err(|e| {
            TrainingError::Checkpoint(format!("{}: {e:?}", dir.join(OPTIMIZER_FILE).display()))
        })?;
        let text = serde_json::to_string_pretty(&self.state)
            .map_err(|e| TrainingError::Checkpoint(e.to_string()))?;
        std::fs::write(dir.join(STATE_FILE), text).map_err(|e| {
            TrainingError::Checkpoint(format!("{}: {e}", dir.join(STATE_FILE).display()))
        })
    }
}

fn optimizer(options: &TrainOptions) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(options.weight_decay)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(options.grad_clip)))
        .init()
}

/// The epoch's order of `n` samples, from the seed alone.
fn shuffled(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let key = mix(seed ^ 0x5eed ^ ((epoch as u64) << 40));
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| mix(key ^ i as u64));
    order
}
