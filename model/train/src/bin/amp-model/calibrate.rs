//! `amp-model calibrate --model M --out N [--fuse-tau T] [--confidence --scenarios F]`: the
//! inference settings of a trained model, which need no retraining, written into its weights
//! file: the fuse exponent (eq. 10), and with `--confidence` the learned confidence of its
//! rollouts, fitted on scenes it did not train on. A report goes beside the weights.

use std::{
    io::Write as _,
    path::{Path, PathBuf},
};

use amp_network::{AmpNetwork, devices::DeviceChoice, weights};
use amp_scene::trajectory::Confidence;
use amp_train::evaluation::{
    Decoding,
    calibration::{Fit, calibrate, choices},
    predict_scenarios,
};
use amp_womd::read_scenarios;
use anyhow::Context;
use burn::prelude::Device;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Weights file to calibrate.
    #[arg(long)]
    model: PathBuf,
    /// Fit the learned confidence of the model's rollouts on `--scenarios` (without it, the
    /// weights written have none: the first token's scores rank the rollouts).
    #[arg(long, requires = "scenarios")]
    confidence: bool,
    /// Scenarios (WOMD TFRecord) the model did not train on, and that it will not be scored
    /// on (a split of its own), for `--confidence` (refused without it: nothing else reads
    /// them).
    #[arg(long, requires = "confidence")]
    scenarios: Option<PathBuf>,
    /// Where to write the calibrated weights; the report goes beside it (`NAME-calibration.json`).
    #[arg(long)]
    out: PathBuf,
    /// Use every Nth scenario only.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Goal modes decoded per focal agent, as the server decodes them.
    #[arg(long, default_value_t = 32)]
    decode_modes: usize,
    /// Fuse exponent (eq. 10) to write into the weights (and to decode with for
    /// `--confidence`) [default: the model's own].
    #[arg(long, allow_hyphen_values = true)]
    fuse_tau: Option<f64>,
    /// NMS distance (metres between kept end points) to write into the weights [default: the
    /// model's own].
    #[arg(long, allow_hyphen_values = true, value_parser = crate::metres)]
    nms_distance: Option<f64>,
    /// Width (metres) of the kernel of the end-point density.
    #[arg(long, default_value_t = 2.0)]
    bandwidth: f64,
    /// Ridge towards the first token's scores.
    #[arg(long, default_value_t = 1e-3)]
    ridge: f64,
    /// Scenes per engine batch.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Device to run on.
    #[arg(long, value_parser = DeviceChoice::parse, default_value = "flex")]
    device: DeviceChoice,
}

#[derive(Serialize)]
struct Report {
    model: String,
    fuse_tau: f64,
    nms_distance: f64,
    /// With `--confidence`: what it was fitted on, and the fits.
    confidence: Option<Fitted>,
}

#[derive(Serialize)]
struct Fitted {
    scenarios: String,
    every: usize,
    num_scenarios: usize,
    decode_modes: usize,
    bandwidth: f64,
    ridge: f64,
    fits: Vec<Fit>,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    if !(args.bandwidth.is_finite() && args.bandwidth > 0.0) {
        anyhow::bail!(
            "--bandwidth must be a positive number of metres, got {}",
            args.bandwidth
        );
    }
    let device = args.device.device();
    let mut network = weights::load(&args.model, &device)?;
    if let Some(tau) = args.fuse_tau {
        network = network.with_fuse_tau(tau);
    }
    if let Some(metres) = args.nms_distance {
        network = network.with_nms_distance(metres);
    }
    let network = network.with_confidence(None);
    let (confidence, fitted) = match &args.scenarios {
        Some(path) if args.confidence => {
            let (confidence, fitted) = fit(args, &network, &device, path)?;
            (Some(confidence), Some(fitted))
        }
        _ => (None, None),
    };
    let calibrated = network.with_confidence(confidence);
    weights::save(&calibrated, &args.out)?;
    let report = Report {
        model: args.model.display().to_string(),
        fuse_tau: calibrated.config().fuse_tau,
        nms_distance: calibrated.config().nms_distance,
        confidence: fitted,
    };
    let stem = args
        .out
        .file_stem()
        .map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned());
    let path = args.out.with_file_name(format!("{stem}-calibration.json"));
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "weights with fuse tau {}, NMS distance {} m and {} written to {}, report to {}",
        report.fuse_tau,
        report.nms_distance,
        if report.confidence.is_some() {
            "a learned confidence"
        } else {
            "no learned confidence"
        },
        args.out.display(),
        path.display()
    );
    Ok(())
}

/// Decodes `path` with `network` and fits the confidence of its rollouts.
fn fit(
    args: &Args,
    network: &AmpNetwork,
    device: &Device,
    path: &Path,
) -> anyhow::Result<(Confidence, Fitted)> {
    let scenarios: Vec<_> = read_scenarios(path)?
        .into_iter()
        .step_by(args.every.max(1))
        .collect();
    let total = scenarios.len();
    let predictions = predict_scenarios(
        network,
        device,
        &scenarios,
        Decoding {
            batch: args.batch,
            decode_modes: args.decode_modes,
            joint_rollout: None,
        },
        &mut |done| {
            let _ = write!(std::io::stderr(), "\rdecoded {done}/{total} scenarios ");
            let _ = std::io::stderr().flush();
        },
    )?;
    eprintln!();
    let steps = network.config().future_steps();
    let chosen = choices(&predictions, &scenarios, steps, args.bandwidth);
    let (confidence, fits) = calibrate(&chosen, args.bandwidth, args.ridge);
    for fit in &fits {
        eprintln!(
            "{:<10} {:>5} agents  weights [ln p, ln density, ln(1+drift), ln(1+length)] = [{}]  loss {:.4} -> {:.4}",
            fit.kind,
            fit.agents,
            fit.weights
                .iter()
                .map(|w| format!("{w:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            fit.loss_first_token,
            fit.loss_fitted
        );
    }
    let fitted = Fitted {
        scenarios: path.display().to_string(),
        every: args.every,
        num_scenarios: total,
        decode_modes: args.decode_modes,
        bandwidth: args.bandwidth,
        ridge: args.ridge,
        fits,
    };
    Ok((confidence, fitted))
}
