//! From decoded token-frame values to scene-frame states, and the fuse of eq. 10 applied to
//! one sequence.

use crate::detokenizer::STATE_VALUES;
use amp_scene::{
    tokens::{Frame, Pose},
    trajectory::fuse_weights,
};

/// A decoded state `[x, y, cos, sin]` in `frame` as a scene-frame pose.
pub(super) fn to_scene(frame: &Frame, value: &[f32]) -> Pose {
    let [x, y] = frame.to_world(f64::from(value[0]), f64::from(value[1]));
    Pose::new(
        x,
        y,
        frame.origin().heading + f64::from(value[3]).atan2(f64::from(value[2])),
    )
}

/// Row `row` of decoded values (`states` states of `STATE_VALUES` each per row), in the
/// row's token `frame`, as scene-frame poses.
pub(super) fn row_states(values: &[f32], row: usize, states: usize, frame: &Pose) -> Vec<Pose> {
    let width = states * STATE_VALUES;
    let frame = frame.frame();
    values[row * width..(row + 1) * width]
        .chunks(STATE_VALUES)
        .map(|v| to_scene(&frame, v))
        .collect()
}

/// The states of chunk `chunk`: the short-term prediction of its token blended with the
/// overlapping steps of the long-term predictions of chunks `0..=chunk` (`long[u]` made at
/// chunk `u`, its first state the first state of chunk `u`). Headings blend as unit vectors.
pub(super) fn fuse_chunk(short: &[Pose], long: &[Vec<Pose>], chunk: usize, tau: f64) -> Vec<Pose> {
    let steps = short.len();
    let weights = fuse_weights(chunk, tau);
    (0..steps)
        .map(|j| {
            let mut sources = vec![(weights[0], short[j])];
            for (u, prediction) in long.iter().enumerate().take(chunk + 1) {
                if let Some(&pose) = prediction.get(steps * (chunk - u) + j) {
                    sources.push((weights[1 + u], pose));
                }
            }
            let total: f64 = sources.iter().map(|s| s.0).sum();
            let (mut x, mut y, mut c, mut s) = (0.0, 0.0, 0.0, 0.0);
            for (w, p) in &sources {
                x += w * p.x;
                y += w * p.y;
                c += w * p.heading.cos();
                s += w * p.heading.sin();
            }
            Pose::new(x / total, y / total, s.atan2(c))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoded_values_land_in_the_scene_frame() {
        let frame = Pose::new(10.0, 5.0, std::f64::consts::FRAC_PI_2);
        let p = to_scene(&frame.frame(), &[2.0, 0.0, 0.0, 1.0]);
        assert!((p.x - 10.0).abs() < 1e-9 && (p.y - 7.0).abs() < 1e-9);
        assert!((p.heading - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn the_first_chunk_averages_short_and_long_by_the_weights() {
        let short = vec![Pose::new(1.0, 0.0, 0.0); 2];
        let long = vec![vec![Pose::new(3.0, 0.0, 0.0); 10]];
        let fused = fuse_chunk(&short, &long, 0, 0.5);
        assert!((fused[0].x - 2.0).abs() < 1e-12, "equal weights at chunk 0");
        let long = vec![
            vec![Pose::new(0.0, 0.0, 0.0); 10],
            vec![Pose::new(4.0, 0.0, 0.0); 10],
        ];
        let fused = fuse_chunk(&short, &long, 1, 1.0);
        // weights 2, 1, 2 over short, long[0], long[1], normalised by 5.
        assert!((fused[1].x - (2.0 * 1.0 + 2.0 * 4.0) / 5.0).abs() < 1e-12);
    }
}
