//! Nearest-neighbour selection in plain Rust: a partial selection (`select_nth_unstable`) over
//! squared distances, much cheaper than a full sort or a tensor `topk`.

use std::cmp::Ordering;

use super::geometry::Pose;

/// Indices of the (at most) `k` candidates nearest `query`, nearest first. Ties are broken by
/// the candidates' own coordinates, never by their position in the slice, so the choice does
/// not depend on the order in which a caller listed them.
pub fn nearest(query: &Pose, candidates: &[Pose], k: usize) -> Vec<usize> {
    let mut ranked: Vec<(f64, usize)> = candidates
        .iter()
        .enumerate()
        .map(|(i, c)| (query.distance_squared(c), i))
        .collect();
    let order = |a: &(f64, usize), b: &(f64, usize)| -> Ordering {
        // Lazily: nearly every comparison is settled by the distance alone.
        a.0.total_cmp(&b.0).then_with(|| {
            let (pa, pb) = (&candidates[a.1], &candidates[b.1]);
            pa.x.total_cmp(&pb.x)
                .then(pa.y.total_cmp(&pb.y))
                .then(pa.heading.total_cmp(&pb.heading))
        })
    };
    if k == 0 {
        return Vec::new();
    }
    if ranked.len() > k {
        ranked.select_nth_unstable_by(k - 1, order);
        ranked.truncate(k);
    }
    ranked.sort_unstable_by(order);
    ranked.into_iter().map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_full_sort() {
        let candidates: Vec<Pose> = (0..200)
            .map(|i| {
                let a = f64::from(i) * 0.731;
                Pose::new((a * 3.1).sin() * 50.0, (a * 1.7).cos() * 50.0, a)
            })
            .collect();
        let query = Pose::new(3.0, -4.0, 0.0);
        let mut all: Vec<usize> = (0..candidates.len()).collect();
        all.sort_by(|&a, &b| {
            query
                .distance_squared(&candidates[a])
                .total_cmp(&query.distance_squared(&candidates[b]))
        });
        assert_eq!(nearest(&query, &candidates, 16), all[..16]);
        assert_eq!(nearest(&query, &candidates[..5], 16).len(), 5);
        assert!(nearest(&query, &candidates, 0).is_empty());
    }

    #[test]
    fn ties_do_not_depend_on_input_order() {
        let a = Pose::new(1.0, 0.0, 0.0);
        let b = Pose::new(0.0, 1.0, 0.0);
        let c = Pose::new(5.0, 5.0, 0.0);
        let q = Pose::default();
        assert_eq!(nearest(&q, &[a, b, c], 1), vec![1]);
        assert_eq!(nearest(&q, &[b, a, c], 1), vec![0]);
    }
}
