//! Data parallelism: a batch split across devices (the GPUs of one machine, or replicas of a CPU
//! device), each shard's forward and backward on its own device in its own long-lived thread,
//! the gradients summed on the main device for one optimizer step there.
//!
//! A step is two rounds: every replica forwards its shard and reports how many values each
//! term of the objective holds; the batch's counts go back, each replica averages its shard by
//! them (so the shards' losses add up to the whole batch's), back-propagates and returns its
//! gradients. With BatchNorm frozen and dropout off the summed gradient is the whole batch's
//! gradient on one device; before the freeze each device normalises by its own shard's
//! statistics, as data-parallel training without synchronised BatchNorm does.
//!
//! The threads live as long as the trainer: burn keys a BatchNorm's running-statistics updates
//! by thread and averages them when they are read, so a thread per step would leave stale
//! entries behind.

use std::{
    sync::mpsc::{Receiver, Sender, channel},
    thread::JoinHandle,
};

use burn::{module::Module, optim::GradientsParams, prelude::*};

use super::{
    TrainingError,
    loss::{LossCounts, LossParts, forward_objective},
    sample::TrainingSample,
};
use amp_network::{AmpNetwork, Anchors, dropout};

/// What the trainer sends a replica.
enum Order {
    /// Forward this shard with these weights.
    Shard {
        network: Box<AmpNetwork>,
        samples: Vec<TrainingSample>,
        mask_seed: u64,
    },
    /// The whole batch's counts: average by them and back-propagate.
    Counts(LossCounts),
}

/// What a replica answers.
enum Answer {
    Counts(LossCounts),
    Gradients(GradientsParams, LossParts),
}

/// One device's worker.
pub(crate) struct Replica {
    device: Device,
    orders: Option<Sender<Order>>,
    answers: Receiver<Answer>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Replica {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Replica")
            .field("device", &self.device)
            .finish_non_exhaustive()
    }
}

impl Replica {
    /// Starts the worker of `device` (an autodiff device); its gradients go to `main` (the
    /// trainer's device without autodiff).
    pub(crate) fn start(device: Device, main: Device, anchors: Anchors) -> Self {
        let (orders, inbox) = channel();
        let (outbox, answers) = channel();
        let worker_device = device.clone();
        let thread = std::thread::Builder::new()
            .name("amp-replica".to_owned())
            .spawn(move || serve(&worker_device, &main, &anchors, &inbox, &outbox))
            .ok();
        Self {
            device,
            orders: Some(orders),
            answers,
            thread,
        }
    }

    /// Hands the replica its shard of a step and the seed of its dropout masks.
    pub(crate) fn forward(
        &self,
        network: &AmpNetwork,
        samples: &[&TrainingSample],
        mask_seed: u64,
    ) -> Result<(), TrainingError> {
        self.send(Order::Shard {
            network: Box::new(network.clone()),
            samples: samples.iter().map(|&s| s.clone()).collect(),
            mask_seed,
        })
    }

    /// The counts of the shard handed over last.
    pub(crate) fn counts(&self) -> Result<LossCounts, TrainingError> {
        match self.answers.recv() {
            Ok(Answer::Counts(counts)) => Ok(counts),
            _ => Err(self.gone()),
        }
    }

    /// Hands the replica the whole batch's counts: it averages its shard by them and
    /// back-propagates.
    pub(crate) fn backward(&self, batch: LossCounts) -> Result<(), TrainingError> {
        self.send(Order::Counts(batch))
    }

    /// The shard's gradients (on the main device) and loss parts, once back-propagated.
    pub(crate) fn gradients(&self) -> Result<(GradientsParams, LossParts), TrainingError> {
        match self.answers.recv() {
            Ok(Answer::Gradients(grads, parts)) => Ok((grads, parts)),
            _ => Err(self.gone()),
        }
    }

    fn send(&self, order: Order) -> Result<(), TrainingError> {
        self.orders
            .as_ref()
            .and_then(|o| o.send(order).ok())
            .ok_or_else(|| self.gone())
    }

    fn gone(&self) -> TrainingError {
        TrainingError::Replica(format!("{:?}", self.device))
    }
}

impl Drop for Replica {
    fn drop(&mut self) {
        self.orders = None;
        if let Some(thread) = self.thread.take() {
            // A worker that panicked has already lost its step, which the trainer reported.
            let _ = thread.join();
        }
    }
}

/// The worker's loop: a shard, then the batch's counts, until the trainer hangs up.
fn serve(
    device: &Device,
    main: &Device,
    anchors: &Anchors,
    orders: &Receiver<Order>,
    answers: &Sender<Answer>,
) {
    while let Ok(Order::Shard {
        network,
        samples,
        mask_seed,
    }) = orders.recv()
    {
        dropout::seed_masks(mask_seed);
        let replica = network.fork(device);
        let refs: Vec<&TrainingSample> = samples.iter().collect();
        let objective = forward_objective(&replica, &refs, anchors, device);
        if answers.send(Answer::Counts(objective.counts())).is_err() {
            return;
        }
        let Ok(Order::Counts(batch)) = orders.recv() else {
            return;
        };
        let (loss, parts) = objective.averaged(batch);
        let grads =
            GradientsParams::from_grads(loss.backward(), &replica).to_device(main, &replica);
        if answers.send(Answer::Gradients(grads, parts)).is_err() {
            return;
        }
    }
}
