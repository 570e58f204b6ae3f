//! One scenario with its predictions as an SVG picture: the map, every agent's box now, the
//! focal agents' history and ground-truth future, and their predicted trajectories shaded by
//! probability.

use std::fmt::Write as _;

use super::predict::ScenarioPrediction;
use amp_womd::{pb, tracks_to_predict};

/// Pixels per metre.
const SCALE: f64 = 6.0;
/// Metres of margin around the focal agents' motion.
const MARGIN: f64 = 15.0;

/// The picture of `scenario` with `prediction` (its tracks to predict in the same order).
pub fn render_svg(scenario: &pb::Scenario, prediction: &ScenarioPrediction) -> String {
    let current = usize::try_from(scenario.current_time_index()).unwrap_or(0);
    let focal: Vec<&pb::Track> = tracks_to_predict(scenario).collect();
    let mut points: Vec<[f64; 2]> = focal
        .iter()
        .flat_map(|t| {
            t.states
                .iter()
                .filter(|s| s.valid())
                .map(|s| [s.center_x(), s.center_y()])
        })
        .collect();
    for object in &prediction.objects {
        for (_, states) in &object.fused {
            points.extend(states.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]));
        }
    }
    let min = points
        .iter()
        .fold([f64::INFINITY; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
    let max = points.iter().fold([f64::NEG_INFINITY; 2], |m, p| {
        [m[0].max(p[0]), m[1].max(p[1])]
    });
    let (x0, y0) = (min[0] - MARGIN, min[1] - MARGIN);
    let (w, h) = (
        max[0] - min[0] + 2.0 * MARGIN,
        max[1] - min[1] + 2.0 * MARGIN,
    );
    let px = |x: f64| (x - x0) * SCALE;
    let py = |y: f64| (y0 + h - y) * SCALE;
    let path = |pts: &mut dyn Iterator<Item = [f64; 2]>| {
        pts.map(|p| format!("{:.1},{:.1}", px(p[0]), py(p[1])))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{:.0}\" height=\"{:.0}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"#fbfbf8\"/>\n",
        w * SCALE,
        h * SCALE
    );
    for feature in &scenario.map_features {
        use pb::map_feature::FeatureData;
        let (pts, style): (&[pb::MapPoint], &str) = match &feature.feature_data {
            Some(FeatureData::Lane(l)) => (
                &l.polyline,
                "fill=\"none\" stroke=\"#c8c8c8\" stroke-width=\"1\"",
            ),
            Some(FeatureData::RoadLine(l)) => (
                &l.polyline,
                "fill=\"none\" stroke=\"#e0b040\" stroke-width=\"1\" stroke-dasharray=\"4 4\"",
            ),
            Some(FeatureData::RoadEdge(l)) => (
                &l.polyline,
                "fill=\"none\" stroke=\"#555\" stroke-width=\"1.5\"",
            ),
            Some(FeatureData::Crosswalk(c)) => (
                &c.polygon,
                "fill=\"#e8e8f4\" stroke=\"#aab\" stroke-width=\"1\"",
            ),
            _ => continue,
        };
        let tag = if matches!(feature.feature_data, Some(FeatureData::Crosswalk(_))) {
            "polygon"
        } else {
            "polyline"
        };
        let _ = writeln!(
            out,
            "<{tag} {style} points=\"{}\"/>",
            path(&mut pts.iter().map(|p| [p.x(), p.y()]))
        );
    }
    for track in &scenario.tracks {
        if let Some(s) = track.states.get(current).filter(|s| s.valid()) {
            let _ = writeln!(
                out,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#9aa\" transform=\"rotate({:.1} {:.1} {:.1})\"/>",
                px(s.center_x()) - f64::from(s.length()) * SCALE / 2.0,
                py(s.center_y()) - f64::from(s.width()) * SCALE / 2.0,
                f64::from(s.length()) * SCALE,
                f64::from(s.width()) * SCALE,
                -f64::from(s.heading()).to_degrees(),
                px(s.center_x()),
                py(s.center_y())
            );
        }
    }
    for (track, object) in focal.iter().zip(&prediction.objects) {
        let best = object.fused.iter().map(|t| t.0).fold(1e-6f32, f32::max);
        for (p, states) in object.fused.iter().rev() {
            let opacity = 0.15 + 0.85 * f64::from(p / best);
            let _ = writeln!(
                out,
                "<polyline fill=\"none\" stroke=\"#d62728\" stroke-width=\"2\" stroke-opacity=\"{opacity:.2}\" points=\"{}\"/>",
                path(&mut states.iter().map(|q| [f64::from(q[0]), f64::from(q[1])]))
            );
            if let Some(end) = states.last() {
                let _ = writeln!(
                    out,
                    "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"#d62728\" fill-opacity=\"{opacity:.2}\"/>",
                    px(f64::from(end[0])),
                    py(f64::from(end[1]))
                );
            }
        }
        let valid = |range: std::ops::Range<usize>| {
            track.states[range.start.min(track.states.len())..range.end.min(track.states.len())]
                .iter()
                .filter(|s| s.valid())
                .map(|s| [s.center_x(), s.center_y()])
                .collect::<Vec<_>>()
        };
        let _ = writeln!(
            out,
            "<polyline fill=\"none\" stroke=\"#2ca02c\" stroke-width=\"2.5\" stroke-dasharray=\"6 3\" points=\"{}\"/>",
            path(&mut valid(current..track.states.len()).into_iter())
        );
        let _ = writeln!(
            out,
            "<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"3\" points=\"{}\"/>",
            path(&mut valid(0..current + 1).into_iter())
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"8\" y=\"16\">{} - history (blue), ground truth (green, dashed), 6 predictions (red, darker = likelier)</text>\n</svg>",
        scenario.scenario_id()
    );
    out
}
