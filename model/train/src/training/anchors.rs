//! The goal anchors of a training set (paper section 3.5): k-means of where targets are 8 s
//! from now (`modes` per type) and one token from now (`short_modes` per type), in the agent's
//! frame at the current step.

use super::sample::TrainingSample;
use amp_network::{ANCHOR_TYPES, Anchors};
use amp_scene::config::AmpConfig;
use amp_support::seeded::Uniform;

/// Lloyd iterations after the k-means++ seeding.
const ITERATIONS: usize = 50;

/// Clusters the targets of `samples`; types with fewer targets than anchors keep the fixed
/// spread of [`Anchors::spread`] for the anchors their points cannot fill.
pub fn fit_anchors(samples: &[TrainingSample], config: &AmpConfig, seed: u64) -> Anchors {
    let mut long_points = vec![Vec::new(); ANCHOR_TYPES];
    let mut short_points = vec![Vec::new(); ANCHOR_TYPES];
    for sample in samples {
        for (focal, future) in sample.tokens.focal.iter().zip(&sample.futures) {
            let Some(row) = Anchors::type_row(focal.kind) else {
                continue;
            };
            let at = |step: usize| {
                let p = &future[step - 1];
                let [x, y] = focal.current.to_local(p.x, p.y);
                [x as f32, y as f32]
            };
            long_points[row].push(at(config.future_steps()));
            short_points[row].push(at(config.steps_per_token));
        }
    }
    let spread = Anchors::spread(config);
    let fit = |points: &[Vec<[f32; 2]>], fallback: &[f32], k: usize| -> Vec<f32> {
        points
            .iter()
            .enumerate()
            .flat_map(|(row, p)| {
                let default = &fallback[row * k * 2..(row + 1) * k * 2];
                kmeans(p, k, default, seed ^ row as u64)
            })
            .collect()
    };
    Anchors {
        long: fit(&long_points, &spread.long, config.modes),
        short: fit(&short_points, &spread.short, config.short_modes),
    }
}

/// `k` centres of `points` (flattened x, y); with fewer than `k` distinct points the rest
/// come from `default`.
fn kmeans(points: &[[f32; 2]], k: usize, default: &[f32], seed: u64) -> Vec<f32> {
    let mut centres: Vec<[f32; 2]> = Vec::with_capacity(k);
    let distance = |a: &[f32; 2], b: &[f32; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let nearest = |centres: &[[f32; 2]], p: &[f32; 2]| {
        centres.iter().map(|c| distance(c, p)).enumerate().fold(
            (0, f32::INFINITY),
            |best, (i, d)| if d < best.1 { (i, d) } else { best },
        )
    };
    let mut random = Uniform::new(seed);
    if !points.is_empty() {
        centres.push(points[random.index(points.len())]);
    }
    while centres.len() < k && !points.is_empty() {
        let weights: Vec<f64> = points
            .iter()
            .map(|p| f64::from(nearest(&centres, p).1))
            .collect();
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut pick = random.next_f64() * total;
        let index = weights
            .iter()
            .position(|w| {
                pick -= w;
                pick <= 0.0
            })
            .unwrap_or(points.len() - 1);
        centres.push(points[index]);
    }
    for _ in 0..ITERATIONS {
        let mut sums = vec![[0.0f64; 3]; centres.len()];
        for p in points {
            let (i, _) = nearest(&centres, p);
            sums[i][0] += f64::from(p[0]);
            sums[i][1] += f64::from(p[1]);
            sums[i][2] += 1.0;
        }
        for (c, s) in centres.iter_mut().zip(&sums) {
            if s[2] > 0.0 {
                *c = [(s[0] / s[2]) as f32, (s[1] / s[2]) as f32];
            }
        }
    }
    centres.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut out: Vec<f32> = centres.iter().flatten().copied().collect();
    out.extend_from_slice(&default[out.len()..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kmeans_finds_separated_clusters_and_fills_from_the_default() {
        let mut points = Vec::new();
        for i in 0..50 {
            let e = i as f32 * 0.01;
            points.push([e, 0.0]);
            points.push([10.0 + e, 5.0]);
        }
        let centres = kmeans(&points, 2, &[7.0; 4], 3);
        assert_eq!(centres.len(), 4);
        assert!(
            (centres[0] - 0.245).abs() < 1e-3 && centres[1].abs() < 1e-6,
            "{centres:?}"
        );
        assert!((centres[2] - 10.245).abs() < 1e-3 && (centres[3] - 5.0).abs() < 1e-6);
        let few = kmeans(&points[..1], 3, &[7.0; 6], 3);
        assert_eq!(few, vec![0.0, 0.0, 7.0, 7.0, 7.0, 7.0]);
        assert_eq!(
            kmeans(&points, 2, &[7.0; 4], 3),
            centres,
            "seeded: the same every time"
        );
    }
}
