//! The loss curve of a run, as CSV for tools and as an SVG plot for people.

use std::fmt::Write as _;

use super::trainer::CurvePoint;
use amp_support::plot::{Chart, Series};

/// One line per optimizer step; validation columns are filled on epoch ends.
pub fn to_csv(curve: &[CurvePoint]) -> String {
    let mut out = String::from(
        "step,epoch,learning_rate,train_total,train_reg_short,train_cls_short,train_reg_long,train_cls_long,train_reg_dense,validation_total\n",
    );
    for p in curve {
        let t = &p.train;
        let _ = writeln!(
            out,
            "{},{:.4},{:e},{},{},{},{},{},{},{}",
            p.step,
            p.epoch,
            p.learning_rate,
            t.total,
            t.reg_short,
            t.cls_short,
            t.reg_long,
            t.cls_long,
            t.reg_dense,
            p.validation
                .map(|v| v.total.to_string())
                .unwrap_or_default()
        );
    }
    out
}

/// Training loss (a moving mean over `smooth` steps) and validation loss against epochs.
pub fn to_svg(curve: &[CurvePoint], smooth: usize) -> String {
    let train = curve
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let from = i.saturating_sub(smooth.max(1) - 1);
            let window = &curve[from..=i];
            let mean =
                window.iter().map(|q| f64::from(q.train.total)).sum::<f64>() / window.len() as f64;
            (p.epoch, mean)
        })
        .collect();
    let validation = curve
        .iter()
        .filter_map(|p| p.validation.map(|v| (p.epoch, f64::from(v.total))))
        .collect();
    Chart {
        x_label: "epoch".into(),
        y_label: "loss".into(),
        series: vec![
            Series {
                name: format!("train (mean of {smooth} steps)"),
                color: "#1f77b4".into(),
                points: train,
                markers: false,
            },
            Series {
                name: "validation".into(),
                color: "#d62728".into(),
                points: validation,
                markers: true,
            },
        ],
    }
    .to_svg()
}
