//! The latency against throughput sweep: saturation first (closed loop, enough callers to
//! keep the server's batches full), then open-loop Poisson runs at fractions of it. Written as
//! CSV, a Markdown table and an SVG plot.

use std::{fmt::Write as _, path::Path, time::Duration};

use amp_support::plot::{Chart, Series};
use anyhow::{Context, bail};

use super::{
    drive::{Load, Stop},
    report::{Report, Shape},
};

/// Runs the sweep: the closed-loop saturation run, then one open-loop run per fraction.
pub(crate) async fn run(
    load: &Load,
    callers: usize,
    fractions: &[f64],
    stop: Stop,
    latency_target: Duration,
    seed: u64,
) -> anyhow::Result<Vec<Report>> {
    if let Some(bad) = fractions.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
        bail!("--sweep fractions must be positive, got {bad}");
    }
    let closed = Shape::closed(callers, latency_target);
    let (outcomes, elapsed) = load.closed(callers, None, stop).await;
    let saturation = Report::new(&closed, &outcomes, elapsed);
    eprintln!(
        "saturation: {:.2} req/s with {callers} callers",
        saturation.throughput_rps
    );
    if saturation.ok == 0 {
        bail!(
            "no request succeeded at saturation: {:?}",
            saturation.errors
        );
    }
    let mut reports = vec![saturation];
    for (i, fraction) in fractions.iter().enumerate() {
        let rate = fraction * reports[0].throughput_rps;
        let shape = Shape::open(rate, latency_target);
        let (outcomes, elapsed) = load.open(rate, stop, seed.wrapping_add(i as u64)).await;
        let report = Report::new(&shape, &outcomes, elapsed);
        eprintln!("{fraction:.2} x saturation: {}", report.text().trim_end());
        reports.push(report);
    }
    Ok(reports)
}

const COLUMNS: [&str; 12] = [
    "mode",
    "offered_rps",
    "throughput_rps",
    "goodput_rps",
    "sent",
    "failed",
    "first_step_p50_ms",
    "first_step_p99_ms",
    "inter_step_p50_ms",
    "inter_step_p99_ms",
    "latency_p50_ms",
    "latency_p99_ms",
];

fn cells(r: &Report) -> [String; 12] {
    let offered = match (r.rate, r.concurrency) {
        (Some(rate), _) => format!("{rate:.3}"),
        (_, Some(n)) => format!("{n} callers"),
        _ => String::new(),
    };
    [
        r.mode.clone(),
        offered,
        format!("{:.3}", r.throughput_rps),
        format!("{:.3}", r.goodput_rps),
        r.sent.to_string(),
        r.failed.to_string(),
        format!("{:.1}", r.first_step_ms.p50),
        format!("{:.1}", r.first_step_ms.p99),
        format!("{:.1}", r.inter_step_ms.p50),
        format!("{:.1}", r.inter_step_ms.p99),
        format!("{:.1}", r.latency_ms.p50),
        format!("{:.1}", r.latency_ms.p99),
    ]
}

/// The sweep as a Markdown table.
pub(crate) fn table(reports: &[Report]) -> String {
    let mut out = format!(
        "| {} |\n|{}\n",
        COLUMNS.join(" | "),
        "---|".repeat(COLUMNS.len())
    );
    for r in reports {
        let _ = writeln!(out, "| {} |", cells(r).join(" | "));
    }
    out
}

/// Writes `sweep.csv`, `sweep.md` and `sweep.svg` (latency percentiles against achieved
/// throughput of the open-loop runs) into `dir`.
pub(crate) fn write(dir: &Path, reports: &[Report]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut csv = COLUMNS.join(",") + "\n";
    for r in reports {
        csv += &(cells(r).join(",") + "\n");
    }
    let open: Vec<&Report> = reports.iter().filter(|r| r.rate.is_some()).collect();
    let line = |name: &str, color: &str, value: fn(&Report) -> f64| Series {
        name: name.to_owned(),
        color: color.to_owned(),
        points: open.iter().map(|r| (r.throughput_rps, value(r))).collect(),
        markers: true,
    };
    let chart = Chart {
        x_label: "throughput (predictions/s)".into(),
        y_label: "latency (ms)".into(),
        series: vec![
            line("end to end p50", "#1f77b4", |r| r.latency_ms.p50),
            line("end to end p99", "#d62728", |r| r.latency_ms.p99),
            line("first step p99", "#2ca02c", |r| r.first_step_ms.p99),
        ],
    };
    for (name, text) in [
        ("sweep.csv", csv),
        ("sweep.md", table(reports)),
        ("sweep.svg", chart.to_svg()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
