//! The loss curve of a run, as CSV for tools and as an SVG plot for people.

use std::fmt::Write as _;

use super::trainer::CurvePoint;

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
    let (width, height, margin) = (720.0, 400.0, 50.0);
    let train: Vec<(f64, f64)> = curve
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
    let validation: Vec<(f64, f64)> = curve
        .iter()
        .filter_map(|p| p.validation.map(|v| (p.epoch, f64::from(v.total))))
        .collect();
    let all = train.iter().chain(&validation);
    let x_max = all.clone().map(|p| p.0).fold(1e-9, f64::max);
    let y_max = all.clone().map(|p| p.1).fold(1e-9, f64::max);
    let y_min = all.map(|p| p.1).fold(y_max, f64::min).min(0.0);
    let sx = |x: f64| margin + x / x_max * (width - 2.0 * margin);
    let sy = |y: f64| {
        height - margin - (y - y_min) / (y_max - y_min).max(1e-9) * (height - 2.0 * margin)
    };
    let path = |points: &[(f64, f64)]| {
        points
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", sx(x), sy(y)))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <line x1=\"{margin}\" y1=\"{b}\" x2=\"{r}\" y2=\"{b}\" stroke=\"black\"/>\n\
         <line x1=\"{margin}\" y1=\"{margin}\" x2=\"{margin}\" y2=\"{b}\" stroke=\"black\"/>\n\
         <text x=\"{cx}\" y=\"{tb}\" text-anchor=\"middle\">epoch</text>\n\
         <text x=\"12\" y=\"{margin}\">loss</text>\n",
        b = height - margin,
        r = width - margin,
        cx = width / 2.0,
        tb = height - 12.0,
    );
    for k in 0..=4 {
        let y = y_min + (y_max - y_min) * f64::from(k) / 4.0;
        let x = x_max * f64::from(k) / 4.0;
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{y:.2}</text>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{x:.1}</text>",
            margin - 4.0,
            sy(y) + 4.0,
            sx(x),
            height - margin + 16.0
        );
    }
    let _ = writeln!(
        out,
        "<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1.5\" points=\"{}\"/>",
        path(&train)
    );
    if !validation.is_empty() {
        let _ = writeln!(
            out,
            "<polyline fill=\"none\" stroke=\"#d62728\" stroke-width=\"2\" points=\"{}\"/>",
            path(&validation)
        );
        for &(x, y) in &validation {
            let _ = writeln!(
                out,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"#d62728\"/>",
                sx(x),
                sy(y)
            );
        }
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"#1f77b4\">train (mean of {smooth} steps)</text>\n<text x=\"{:.1}\" y=\"{:.1}\" fill=\"#d62728\">validation</text>\n</svg>",
        width - 260.0,
        margin,
        width - 260.0,
        margin + 16.0
    );
    out
}
