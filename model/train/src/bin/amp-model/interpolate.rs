//! `amp-model interpolate --from BASE --to FINE --weight W --out M`: the weights
//! `(1 - W) * BASE + W * FINE` of a model fine-tuned from another (WiSE-FT; see
//! `amp_network::interpolation`), with FINE's inference settings. Calibrate the result's fuse
//! exponent on a tuning split before shipping it.

use std::path::PathBuf;

use amp_network::{devices::DeviceChoice, weights};

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The model the fine-tuning started from.
    #[arg(long)]
    from: PathBuf,
    /// The fine-tuned model (same architecture).
    #[arg(long)]
    to: PathBuf,
    /// The weight of `--to`, 0 to 1 (0.5: WiSE-FT's default, halfway).
    #[arg(long, default_value_t = 0.5)]
    weight: f64,
    /// Where to write the interpolated weights.
    #[arg(long)]
    out: PathBuf,
    /// Device to mix on.
    #[arg(long, value_parser = DeviceChoice::parse, default_value = "flex")]
    device: DeviceChoice,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let device = args.device.device();
    let from = weights::load(&args.from, &device)?;
    let to = weights::load(&args.to, &device)?;
    let mixed = from.interpolated(&to, args.weight).map_err(|e| {
        anyhow::anyhow!(
            "--from {} and --to {}: {e}",
            args.from.display(),
            args.to.display()
        )
    })?;
    weights::save(&mixed, &args.out)?;
    eprintln!(
        "{:.3} x {} + {:.3} x {} written to {}",
        1.0 - args.weight,
        args.from.display(),
        args.weight,
        args.to.display(),
        args.out.display()
    );
    Ok(())
}
