//! Joint modes of agents predicted independently: each joint mode picks one trajectory of
//! every agent and is scored by the product of their probabilities (the agents treated as
//! independent). The joint baselines of `amp_womd` rank with this, and the engine's joint
//! rollout picks its candidate joint modes with it.

/// One joint mode: the product of the picked trajectories' scores, and which trajectory of each
/// agent it picks (`picks[a]` indexes agent `a`'s list).
#[derive(Clone, Debug, PartialEq)]
pub struct JointPick {
    /// Product of the picked scores.
    pub score: f32,
    /// One index per agent.
    pub picks: Vec<usize>,
}

/// The `keep` most likely joint modes of agents whose trajectories score `scores[a]`, best
/// first (ties in the order the products are formed: the first agent's index varies slowest).
/// Products are pruned to `keep` as each agent is added, which loses nothing: a product
/// outside the best `keep` of a prefix stays outside once more (non-negative) factors are added:
/// the `keep` better prefixes times the same factor stay better.
/// Empty where any agent has no trajectory, or where there are no agents.
pub fn best_products(scores: &[&[f32]], keep: usize) -> Vec<JointPick> {
    if scores.is_empty() {
        return Vec::new();
    }
    let mut products = vec![JointPick {
        score: 1.0,
        picks: Vec::with_capacity(scores.len()),
    }];
    for agent in scores {
        products = products
            .into_iter()
            .flat_map(|product| {
                agent.iter().enumerate().map(move |(m, &s)| {
                    let mut picks = product.picks.clone();
                    picks.push(m);
                    JointPick {
                        score: product.score * s,
                        picks,
                    }
                })
            })
            .collect();
        // Stable: equal products keep their formation order.
        products.sort_by(|a, b| b.score.total_cmp(&a.score));
        products.truncate(keep);
    }
    products
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_products_come_first_and_pruning_keeps_the_true_best() {
        let a = [0.5, 0.3, 0.2];
        let b = [0.6, 0.4];
        let best = best_products(&[&a, &b], 4);
        let picks: Vec<Vec<usize>> = best.iter().map(|p| p.picks.clone()).collect();
        assert_eq!(picks, [vec![0, 0], vec![0, 1], vec![1, 0], vec![1, 1]]);
        assert!((best[0].score - 0.30).abs() < 1e-6);
        assert!((best[3].score - 0.12).abs() < 1e-6);
        // The same as ranking all 6 products and keeping 4.
        let mut all: Vec<(f32, [usize; 2])> = (0..3)
            .flat_map(|i| (0..2).map(move |j| (a[i] * b[j], [i, j])))
            .collect();
        all.sort_by(|x, y| y.0.total_cmp(&x.0));
        for (p, (score, pick)) in best.iter().zip(&all) {
            assert_eq!(p.picks, pick);
            assert!((p.score - score).abs() < 1e-6);
        }
    }

    #[test]
    fn no_agents_or_an_agent_without_trajectories_has_no_joint_mode() {
        assert!(best_products(&[], 6).is_empty());
        assert!(best_products(&[&[0.5, 0.5], &[]], 6).is_empty());
    }
}
