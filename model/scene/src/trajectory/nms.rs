//! MTR's non-maximum suppression: greedily take the best-scoring mode, suppress the modes whose
//! end point lies within `distance` of it, repeat. When every remaining mode is suppressed
//! before enough are taken, the best-scoring suppressed ones fill the rest, as MTR's
//! `batch_nms` does, so a caller always gets `count` trajectories when there are that many.
//! End points of joint modes are the agents' end points side by side (`[xa, ya, xb, yb]`): two
//! joint modes are then near when their agents' end points are, taken together.

/// One kept mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selected {
    /// Index of the mode.
    pub mode: usize,
    /// Its score renormalised over the kept modes.
    pub probability: f32,
}

/// Keeps `count` of the modes whose end points and scores are given, best first.
pub fn nms<const D: usize>(
    end_points: &[[f32; D]],
    scores: &[f32],
    distance: f32,
    count: usize,
) -> Vec<Selected> {
    let n = end_points.len().min(scores.len());
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut taken = vec![false; n];
    let mut suppressed = vec![false; n];
    let mut kept = Vec::with_capacity(count.min(n));
    let limit = distance * distance;
    while kept.len() < count.min(n) {
        let pick = order
            .iter()
            .copied()
            .find(|&m| !taken[m] && !suppressed[m])
            .or_else(|| order.iter().copied().find(|&m| !taken[m]));
        let Some(pick) = pick else { break };
        taken[pick] = true;
        let here = end_points[pick];
        for (m, flag) in suppressed.iter_mut().enumerate() {
            let squared: f32 = end_points[m]
                .iter()
                .zip(&here)
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            if squared < limit {
                *flag = true;
            }
        }
        kept.push(pick);
    }
    let total: f32 = kept.iter().map(|&m| scores[m].max(0.0)).sum();
    kept.into_iter()
        .map(|mode| Selected {
            mode,
            probability: if total > 0.0 {
                scores[mode].max(0.0) / total
            } else {
                1.0 / count as f32
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn close_end_points_are_suppressed() {
        let ends = [
            [0.0, 0.0],
            [1.0, 0.0],
            [10.0, 0.0],
            [10.5, 0.0],
            [20.0, 0.0],
        ];
        let scores = [0.4, 0.3, 0.1, 0.15, 0.05];
        let kept = nms(&ends, &scores, 2.5, 3);
        let modes: Vec<usize> = kept.iter().map(|s| s.mode).collect();
        assert_eq!(modes, vec![0, 3, 4]);
        let total: f32 = kept.iter().map(|s| s.probability).sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert!((kept[0].probability - 0.4 / 0.6).abs() < 1e-6);
    }

    #[test]
    fn suppressed_modes_fill_up_when_needed() {
        let ends = [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]];
        let kept = nms(&ends, &[0.2, 0.5, 0.3], 2.5, 3);
        let modes: Vec<usize> = kept.iter().map(|s| s.mode).collect();
        assert_eq!(modes, vec![1, 2, 0]);
        assert_eq!(nms(&ends, &[0.2, 0.5, 0.3], 2.5, 6).len(), 3);
    }

    #[test]
    fn joint_end_points_are_near_only_when_both_agents_are() {
        // Modes 0 and 1 share the first agent's end but not the second's: both are kept.
        let ends = [
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 9.0, 0.0],
            [0.5, 0.0, 0.5, 0.0],
        ];
        let kept = nms(&ends, &[0.5, 0.3, 0.2], 2.5, 2);
        let modes: Vec<usize> = kept.iter().map(|s| s.mode).collect();
        assert_eq!(modes, vec![0, 1], "mode 2 is near mode 0 for both agents");
    }
}
