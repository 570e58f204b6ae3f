//! How a decode step's sequences are cut into chunks that run at once, one per core.
//!
//! Sequences never attend to each other after the observed tokens, except the two of a joint
//! rollout's pair, which are planned as one unit; so any cut between units is exact. Two
//! things decide the cut: every core needs work (a single scene is split), and no chunk should
//! be so large that its per-pair tensors leave the caches (docs/performance.md, "Where the
//! engine's time goes", has the measurement behind the bound).

use std::ops::Range;

/// The most sequences one chunk decodes.
pub(super) const MAX_CHUNK: usize = 512;
/// Below this many sequences a split costs more than it saves.
pub(super) const MIN_SPLIT: usize = 64;

/// Sequences `sequences` of scene `scene` (an index into the step's scenes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct Piece {
    pub(super) scene: usize,
    pub(super) sequences: Range<usize>,
}

/// Cuts scenes of `counts[i]` sequences (or units of them, for [`plan_runs`]) into chunks of
/// consecutive pieces: at least `workers` chunks when there are `MIN_SPLIT` per worker, none
/// over [`MAX_CHUNK`], sizes as even as whole sequences allow. Scenes with none are left out.
pub(super) fn plan(counts: &[usize], workers: usize) -> Vec<Vec<Piece>> {
    let total: usize = counts.iter().sum();
    if total == 0 {
        return Vec::new();
    }
    let chunks = if total >= MIN_SPLIT * workers.max(1) {
        workers.max(total.div_ceil(MAX_CHUNK))
    } else {
        total.div_ceil(MAX_CHUNK)
    }
    .max(1);
    let mut plan: Vec<Vec<Piece>> = vec![Vec::new(); chunks];
    let mut start_of_scene = 0;
    for (scene, &count) in counts.iter().enumerate() {
        let mut at = 0;
        while at < count {
            let global = start_of_scene + at;
            let chunk = global * chunks / total;
            let chunk_end = ((chunk + 1) * total).div_ceil(chunks);
            let end = count.min(chunk_end - start_of_scene);
            plan[chunk].push(Piece {
                scene,
                sequences: at..end,
            });
            at = end;
        }
        start_of_scene += count;
    }
    plan.retain(|c| !c.is_empty());
    plan
}

/// Every piece of `plan` with its chunk and the rows its sequences take in that chunk's forward
/// (a chunk decodes its pieces' sequences in order): how a step's predictions are read back.
pub(super) fn placed(plan: &[Vec<Piece>]) -> impl Iterator<Item = (usize, &Piece, Range<usize>)> {
    plan.iter().enumerate().flat_map(|(chunk, pieces)| {
        pieces.iter().scan(0, move |row, piece| {
            let rows = *row..*row + piece.sequences.len();
            *row = rows.end;
            Some((chunk, piece, rows))
        })
    })
}

/// [`plan`] for scenes made of runs of sequences, `runs[i]` the (sequences, unit) of scene
/// `i`'s runs in order: a run is cut only at multiples of its unit (a joint rollout's pairs:
/// 2). Piece ranges are sequences of the scene.
pub(super) fn plan_runs(runs: &[Vec<(usize, usize)>], workers: usize) -> Vec<Vec<Piece>> {
    // Each run a scene of whole units for `plan`, mapped back to its scene and offset.
    let mut origin = Vec::new();
    let mut whole = Vec::new();
    for (scene, scene_runs) in runs.iter().enumerate() {
        let mut offset = 0;
        for &(count, unit) in scene_runs {
            let unit = unit.max(1);
            debug_assert!(count.is_multiple_of(unit), "a run is whole units");
            origin.push((scene, offset, unit));
            whole.push(count / unit);
            offset += count;
        }
    }
    plan(&whole, workers)
        .into_iter()
        .map(|pieces| {
            pieces
                .into_iter()
                .map(|p| {
                    let (scene, offset, unit) = origin[p.scene];
                    Piece {
                        scene,
                        sequences: offset + p.sequences.start * unit
                            ..offset + p.sequences.end * unit,
                    }
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sizes(plan: &[Vec<Piece>]) -> Vec<usize> {
        plan.iter()
            .map(|c| c.iter().map(|p| p.sequences.len()).sum())
            .collect()
    }

    /// Every sequence of every scene once, in order.
    fn covers(plan: &[Vec<Piece>], counts: &[usize]) {
        let mut next = vec![0; counts.len()];
        for piece in plan.iter().flatten() {
            assert_eq!(piece.sequences.start, next[piece.scene], "{plan:?}");
            assert!(!piece.sequences.is_empty());
            next[piece.scene] = piece.sequences.end;
        }
        assert_eq!(next, counts);
    }

    #[test]
    fn one_scene_is_split_between_the_workers() {
        let cut = plan(&[512], 2);
        assert_eq!(sizes(&cut), [256, 256]);
        covers(&cut, &[512]);
    }

    #[test]
    fn a_small_step_stays_whole() {
        assert_eq!(sizes(&plan(&[64], 2)), [64]);
        assert_eq!(plan(&[0, 0], 2), Vec::<Vec<Piece>>::new());
    }

    #[test]
    fn large_batches_are_cut_into_cache_sized_chunks() {
        let counts = [512, 64, 512, 8, 512, 512, 256, 512, 0, 512];
        let cut = plan(&counts, 2);
        let total: usize = counts.iter().sum();
        assert_eq!(cut.len(), total.div_ceil(MAX_CHUNK));
        assert!(
            sizes(&cut)
                .iter()
                .all(|&s| s <= MAX_CHUNK && s + 1 >= total / cut.len())
        );
        covers(&cut, &counts);
    }

    #[test]
    fn pairs_are_never_cut_apart() {
        // One marginal sequence, then 129 pairs: 130 units, cut for two workers at unit 65,
        // inside the pairs. Planned per sequence, the cut would fall at 130, splitting the pair
        // that starts at 129.
        let runs = vec![vec![(1, 1), (258, 2)]];
        let cut = plan_runs(&runs, 2);
        covers(&cut, &[259]);
        assert_eq!(cut.len(), 2, "split between the workers");
        let boundary = cut[0].last().unwrap().sequences.end;
        assert!(
            boundary > 1 && (boundary - 1).is_multiple_of(2),
            "cut at {boundary}: {cut:?}"
        );
        let per_sequence = plan(&[259], 2);
        let avoided = per_sequence[0][0].sequences.end;
        assert_eq!(
            (avoided - 1) % 2,
            1,
            "per sequence, the cut at {avoided} splits a pair"
        );
        let single: Vec<Vec<(usize, usize)>> =
            [300, 261, 77].iter().map(|&c| vec![(c, 1)]).collect();
        assert_eq!(
            sizes(&plan_runs(&single, 2)),
            sizes(&plan(&[300, 261, 77], 2))
        );
    }

    #[test]
    fn many_small_scenes_share_chunks() {
        let counts = [64; 7];
        let cut = plan(&counts, 2);
        assert_eq!(cut.len(), 2);
        assert_eq!(sizes(&cut).iter().sum::<usize>(), 448);
        covers(&cut, &counts);
    }
}
