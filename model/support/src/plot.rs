//! Line charts as self-contained SVG, for people reading a run's results without tools: the
//! loss curve of training, latency against throughput of a load sweep.

use std::fmt::Write as _;

/// One line of a chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Its legend entry.
    pub name: String,
    /// Any SVG colour.
    pub color: String,
    /// `(x, y)` in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Whether each point gets a dot.
    pub markers: bool,
}

/// Axes from 0 (or below, for negative values) to the largest value, labelled.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Under the x axis.
    pub x_label: String,
    /// Beside the y axis.
    pub y_label: String,
    /// Drawn in order, legend top right.
    pub series: Vec<Series>,
}

impl Chart {
    /// The chart as an SVG document, 720 x 400.
    pub fn to_svg(&self) -> String {
        let (width, height, margin) = (720.0, 400.0, 50.0);
        let all = || self.series.iter().flat_map(|s| s.points.iter());
        let x_max = all().map(|p| p.0).fold(1e-9, f64::max);
        let x_min = all().map(|p| p.0).fold(0.0, f64::min);
        let y_max = all().map(|p| p.1).fold(1e-9, f64::max);
        let y_min = all().map(|p| p.1).fold(0.0, f64::min);
        let sx = |x: f64| margin + (x - x_min) / (x_max - x_min).max(1e-9) * (width - 2.0 * margin);
        let sy = |y: f64| {
            height - margin - (y - y_min) / (y_max - y_min).max(1e-9) * (height - 2.0 * margin)
        };
        let mut out = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
             <line x1=\"{margin}\" y1=\"{b}\" x2=\"{r}\" y2=\"{b}\" stroke=\"black\"/>\n\
             <line x1=\"{margin}\" y1=\"{margin}\" x2=\"{margin}\" y2=\"{b}\" stroke=\"black\"/>\n\
             <text x=\"{cx}\" y=\"{tb}\" text-anchor=\"middle\">{x_label}</text>\n\
             <text x=\"12\" y=\"{ty}\">{y_label}</text>\n",
            b = height - margin,
            r = width - margin,
            cx = width / 2.0,
            tb = height - 12.0,
            ty = margin - 12.0,
            x_label = escape(&self.x_label),
            y_label = escape(&self.y_label),
        );
        for k in 0..=4 {
            let y = y_min + (y_max - y_min) * f64::from(k) / 4.0;
            let x = x_min + (x_max - x_min) * f64::from(k) / 4.0;
            let _ = writeln!(
                out,
                "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
                margin - 4.0,
                sy(y) + 4.0,
                tick(y),
                sx(x),
                height - margin + 16.0,
                tick(x)
            );
        }
        for (i, series) in self.series.iter().enumerate() {
            let points: Vec<String> = series
                .points
                .iter()
                .map(|&(x, y)| format!("{:.1},{:.1}", sx(x), sy(y)))
                .collect();
            let color = escape(&series.color);
            let _ = writeln!(
                out,
                "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"1.5\" points=\"{}\"/>",
                points.join(" ")
            );
            if series.markers {
                for &(x, y) in &series.points {
                    let _ = writeln!(
                        out,
                        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"/>",
                        sx(x),
                        sy(y)
                    );
                }
            }
            let _ = writeln!(
                out,
                "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"{color}\">{}</text>",
                width - 260.0,
                margin + 16.0 * i as f64,
                escape(&series.name)
            );
        }
        out.push_str("</svg>\n");
        out
    }
}

/// A tick label: two decimals for small values, none for large ones.
fn tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_series_is_drawn_with_its_legend() {
        let chart = Chart {
            x_label: "rate <req/s>".into(),
            y_label: "ms".into(),
            series: vec![
                Series {
                    name: "p50".into(),
                    color: "#1f77b4".into(),
                    points: vec![(0.0, 1.0), (2.0, 3.0)],
                    markers: true,
                },
                Series {
                    name: "p99".into(),
                    color: "#d62728".into(),
                    points: vec![(0.0, 2.0), (2.0, 9.0)],
                    markers: false,
                },
            ],
        };
        let svg = chart.to_svg();
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 2);
        assert!(svg.contains(">p50<") && svg.contains(">p99<"));
        assert!(svg.contains("rate &lt;req/s&gt;"), "labels are escaped");
        // The largest y sits on the top margin, the smallest x on the y axis.
        assert!(svg.contains("670.0,50.0"), "{svg}");
        assert!(svg.contains("50.0,"));
    }
}
