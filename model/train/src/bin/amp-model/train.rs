//! `amp-model train --train F --val F --out DIR [--config small] [--epochs N] [--resume | --init W]`.
//!
//! Writes into `DIR`: `checkpoint/` (resumable), `model.ampw` (the inference weights after the
//! latest epoch), `loss.csv`, `loss.svg` and `run.json` (the command's options, data seeds,
//! sample counts, throughput and wall time).

use std::{io::Write as _, path::PathBuf, time::Instant};

use amp_network::{AmpNetwork, devices::DeviceChoice, weights};
use amp_scene::config::{Ablation, AmpConfig};
use amp_train::training::{
    TrainOptions, Trainer, TrainingSample, curve, fit_anchors, trainer::StepReport, training_sample,
};
use amp_womd::read_scenarios;
use anyhow::{Context, bail};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Training scenarios (WOMD TFRecord).
    #[arg(long)]
    train: PathBuf,
    /// Validation scenarios, scored with the teacher-forced loss after every epoch.
    #[arg(long)]
    val: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Model preset: tiny, small or paper.
    #[arg(long, default_value = "small")]
    config: String,
    /// Epochs in all (a resumed run continues to this count).
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Scenes per optimizer step.
    #[arg(long, default_value_t = 8)]
    batch_size: usize,
    /// Initial learning rate.
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f64,
    /// Epochs at which the learning rate halves (default: at 60%, 75% and 90% of the run).
    #[arg(long, value_delimiter = ',')]
    lr_halvings: Option<Vec<usize>>,
    /// Epochs done before BatchNorm's statistics freeze (default: 60% of the run; 0 keeps a
    /// fine-tuned model's statistics as they are).
    #[arg(long)]
    freeze_batch_norm_from: Option<usize>,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 5e-3)]
    weight_decay: f32,
    /// Per-tensor gradient norm clip.
    #[arg(long, default_value_t = 1.0)]
    grad_clip: f32,
    /// Validation scenes used for the per-epoch loss (the first N).
    #[arg(long, default_value_t = 64)]
    val_scenes: usize,
    /// Seed of initialisation, sample selection, shuffling and dropout.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue the run checkpointed in `OUT/checkpoint`.
    #[arg(long)]
    resume: bool,
    /// Fine-tune: start from these weights (their config, inference settings and anchors)
    /// with a fresh optimizer and schedule.
    #[arg(long, conflicts_with_all = ["resume", "config", "without"])]
    init: Option<PathBuf>,
    /// Device to run on: flex or ndarray (CPU), wgpu or cuda in a build with `--features wgpu`
    /// or `--features cuda`.
    #[arg(long, value_parser = DeviceChoice::parse, default_value = "flex")]
    device: DeviceChoice,
    /// Devices to split every batch across (data parallelism): the first N GPUs of `--device`,
    /// or N worker threads on a CPU device. The objective is the same as on one device.
    #[arg(long, default_value_t = 1)]
    data_parallel: usize,
    /// Parts of the model to switch off (the paper's ablations; recorded in the weights'
    /// config, so the model also serves without them).
    #[arg(long, value_enum, value_delimiter = ',')]
    without: Vec<Part>,
}

/// A part of the model `--without` can switch off.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Part {
    /// The relative pose encoding in every attention (the paper's "w/o Spatial").
    Relpose,
    /// The temporal position embedding (TPE) of the decoder's cross-attentions.
    Tpe,
    /// RoPE in the decoder's temporal self-attention.
    Rope,
    /// The decoder's spatial self-attention among focal agents.
    Spatial,
    /// The short-term classifier and short-goal embeddings.
    ShortGoals,
    /// Moving non-focal agents as extra training targets.
    ExtraTargets,
    /// Freezing BatchNorm's statistics from the freeze epoch on ("F-BN").
    BnFreeze,
}

impl Part {
    fn switch_off(self, ablation: &mut Ablation) {
        match self {
            Part::Relpose => ablation.relative_pose = false,
            Part::Tpe => ablation.temporal_embedding = false,
            Part::Rope => ablation.rope = false,
            Part::Spatial => ablation.spatial_attention = false,
            Part::ShortGoals => ablation.short_goals = false,
            Part::ExtraTargets => ablation.extra_targets = false,
            Part::BnFreeze => ablation.batch_norm_freeze = false,
        }
    }
}

#[derive(Serialize)]
struct RunReport<'a> {
    command: String,
    config: &'a AmpConfig,
    options: &'a TrainOptions,
    train_file: String,
    val_file: String,
    train_samples: usize,
    val_samples: usize,
    epochs_done: usize,
    steps: usize,
    train_seconds: f64,
    data_parallel: usize,
    seconds_per_epoch: f64,
    scenes_per_second: f64,
}

fn load(
    path: &std::path::Path,
    config: &AmpConfig,
    seed: u64,
) -> anyhow::Result<Vec<TrainingSample>> {
    let mut samples = Vec::new();
    for scenario in read_scenarios(path)? {
        if let Some(sample) = training_sample(&scenario, config, seed)? {
            samples.push(sample);
        }
    }
    Ok(samples)
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    if args.batch_size == 0 || args.epochs == 0 || args.data_parallel == 0 {
        bail!("--batch-size, --epochs and --data-parallel must be positive");
    }
    let devices = args
        .device
        .devices(args.data_parallel)
        .map_err(|e| anyhow::anyhow!("--data-parallel: {e}"))?;
    let device = devices[0].clone();
    let init = match &args.init {
        Some(path) => Some(
            weights::load(path, &device).with_context(|| format!("--init {}", path.display()))?,
        ),
        None => None,
    };
    let config = match &init {
        Some(network) => network.config().clone(),
        None => {
            let mut config = AmpConfig::preset(&args.config).with_context(|| {
                format!("unknown --config {:?} (tiny, small or paper)", args.config)
            })?;
            for part in &args.without {
                part.switch_off(&mut config.ablation);
            }
            config
        }
    };
    let checkpoint = args.out.join("checkpoint");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let train = load(&args.train, &config, args.seed)?;
    let mut val = load(&args.val, &config, args.seed)?;
    val.truncate(args.val_scenes);
    if train.is_empty() {
        bail!(
            "{}: no scenario has a target valid over the whole horizon",
            args.train.display()
        );
    }
    let options = TrainOptions {
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        lr_halvings: args.lr_halvings.clone().unwrap_or_else(|| {
            [0.6, 0.75, 0.9]
                .iter()
                .map(|f| (f * args.epochs as f64).round() as usize)
                .filter(|&e| e > 0)
                .collect()
        }),
        weight_decay: args.weight_decay,
        grad_clip: args.grad_clip,
        freeze_batch_norm_from: args
            .freeze_batch_norm_from
            .unwrap_or((args.epochs * 3).div_ceil(5)),
        dropout_off_last: 1.min(args.epochs - 1),
        seed: args.seed,
    };
    let trainer = if args.resume {
        Trainer::resume(&checkpoint, options.clone(), &device.autodiff())
            .with_context(|| format!("resuming from {}", checkpoint.display()))?
    } else {
        let network = init.unwrap_or_else(|| {
            let anchors = fit_anchors(&train, &config, args.seed);
            device.seed(args.seed);
            AmpNetwork::new(&config, &anchors, &device)
        });
        Trainer::new(network, options.clone(), &device.autodiff())?
    };
    let replicas: Vec<_> = devices[1..].iter().map(|d| d.clone().autodiff()).collect();
    let mut trainer = trainer.with_replicas(&replicas);
    eprintln!(
        "{} training samples, {} validation samples, {} targets; epochs {}..{}",
        train.len(),
        val.len(),
        train.iter().map(|s| s.futures.len()).sum::<usize>(),
        trainer.state().epochs_done,
        args.epochs
    );
    let started = Instant::now();
    while trainer.state().epochs_done < args.epochs {
        let epoch_start = Instant::now();
        trainer.run_epoch(&train, &val, &mut progress)?;
        eprintln!();
        trainer.save(&checkpoint)?;
        weights::save(&trainer.network(), &args.out.join("model.ampw"))?;
        let state = trainer.state();
        std::fs::write(args.out.join("loss.csv"), curve::to_csv(&state.curve))?;
        std::fs::write(args.out.join("loss.svg"), curve::to_svg(&state.curve, 20))?;
        let validation = state.curve.last().and_then(|p| p.validation);
        eprintln!(
            "epoch {} done in {:.0} s; validation loss {}",
            state.epochs_done,
            epoch_start.elapsed().as_secs_f64(),
            validation.map_or("-".to_owned(), |v| format!(
                "{:.3} (reg_long {:.3}, cls_long {:.3})",
                v.total, v.reg_long, v.cls_long
            ))
        );
        let epochs_done = state.epochs_done;
        let report = RunReport {
            command: std::env::args().collect::<Vec<_>>().join(" "),
            config: &config,
            options: trainer.options(),
            train_file: args.train.display().to_string(),
            val_file: args.val.display().to_string(),
            train_samples: train.len(),
            val_samples: val.len(),
            epochs_done,
            steps: state.steps,
            train_seconds: state.seconds,
            data_parallel: devices.len(),
            seconds_per_epoch: state.seconds / epochs_done.max(1) as f64,
            scenes_per_second: (train.len() * epochs_done) as f64 / state.seconds.max(1e-9),
        };
        std::fs::write(
            args.out.join("run.json"),
            serde_json::to_string_pretty(&report)?,
        )?;
    }
    eprintln!(
        "trained in {:.0} s this run",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn progress(step: &StepReport) {
    let width = 30;
    let filled = (step.batch + 1) * width / step.batches.max(1);
    let bar: String = (0..width)
        .map(|i| if i < filled { '#' } else { '.' })
        .collect();
    let mut err = std::io::stderr();
    let _ = write!(
        err,
        "\repoch {:>3} [{bar}] {:>4}/{:<4} loss {:7.3} (long {:6.3} cls {:5.3} short {:5.3} dense {:5.3}) {:5.2} scenes/s ",
        step.epoch + 1,
        step.batch + 1,
        step.batches,
        step.loss.total,
        step.loss.reg_long,
        step.loss.cls_long,
        step.loss.reg_short,
        step.loss.reg_dense,
        step.scenes_per_second
    );
    let _ = err.flush();
}
