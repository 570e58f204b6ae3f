//! Cutting map elements into the short polylines the map tokenizer encodes.
//!
//! A map token covers at most a fixed number of points (20 in the paper's setup), so long
//! elements are cut into chunks. Consecutive chunks share their boundary point, so the chunks
//! still connect, and a chunk never has fewer than two points. Gaps (consecutive points farther
//! apart than a threshold) split an element first, so a chunk never bridges a hole in the data.

/// How map elements are cut into chunks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolylineChunking {
    /// Points per chunk (at least 2; values below are taken as 2).
    pub max_points: usize,
    /// Consecutive points farther apart than this, in metres, split the element. WOMD samples
    /// lanes every 0.5 m, so 2 m is a real hole, not a sparse stretch.
    pub max_gap: f64,
}

impl Default for PolylineChunking {
    fn default() -> Self {
        Self {
            max_points: 20,
            max_gap: 2.0,
        }
    }
}

/// Splits `points` at gaps, drops repeated points, and cuts each piece into chunks of at most
/// `max_points` points sharing their boundary point. Pieces left with a single point are
/// dropped: they carry no direction.
pub fn chunk_polyline(points: &[[f64; 2]], chunking: &PolylineChunking) -> Vec<Vec<[f64; 2]>> {
    let max_points = chunking.max_points.max(2);
    let max_gap = chunking.max_gap;
    let mut pieces: Vec<Vec<[f64; 2]>> = Vec::new();
    let mut piece: Vec<[f64; 2]> = Vec::new();
    for &point in points {
        if let Some(&last) = piece.last() {
            let gap = (point[0] - last[0]).hypot(point[1] - last[1]);
            if gap == 0.0 {
                continue;
            }
            if gap > max_gap {
                pieces.push(std::mem::take(&mut piece));
            }
        }
        piece.push(point);
    }
    pieces.push(piece);

    let mut chunks = Vec::new();
    for piece in pieces.into_iter().filter(|p| p.len() >= 2) {
        let mut start = 0;
        while start + 1 < piece.len() {
            let end = (start + max_points).min(piece.len());
            chunks.push(piece[start..end].to_vec());
            start = end - 1;
        }
    }
    chunks
}

/// Returns the polygon with its first point repeated at the end (if it is not already), so a
/// polyline walk covers every edge.
pub fn close_polygon(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut closed = points.to_vec();
    if let (Some(&first), Some(&last)) = (points.first(), points.last())
        && points.len() > 1
        && first != last
    {
        closed.push(first);
    }
    closed
}

#[cfg(test)]
mod tests {
    use super::*;

    const WOMD: PolylineChunking = PolylineChunking {
        max_points: 20,
        max_gap: 2.0,
    };

    fn line(n: usize, spacing: f64) -> Vec<[f64; 2]> {
        (0..n).map(|i| [i as f64 * spacing, 0.0]).collect()
    }

    #[test]
    fn the_default_is_the_womd_setup() {
        assert_eq!(PolylineChunking::default(), WOMD);
    }

    #[test]
    fn chunks_share_boundary_points_and_respect_the_limit() {
        let chunks = chunk_polyline(&line(45, 0.5), &WOMD);
        let lens: Vec<usize> = chunks.iter().map(Vec::len).collect();
        assert_eq!(lens, vec![20, 20, 7]);
        assert_eq!(chunks[0][19], chunks[1][0]);
        assert_eq!(chunks[1][19], chunks[2][0]);
        assert_eq!(chunks[2][6], [22.0, 0.0]);
    }

    #[test]
    fn gaps_split_and_lonely_points_are_dropped() {
        let mut points = line(5, 0.5);
        points.push([100.0, 0.0]);
        points.extend(line(3, 0.5).iter().map(|p| [p[0] + 200.0, p[1]]));
        let chunks = chunk_polyline(&points, &WOMD);
        assert_eq!(chunks.len(), 2);
        assert_eq!(chunks[0].len(), 5);
        assert_eq!(chunks[1][0], [200.0, 0.0]);
    }

    #[test]
    fn repeated_points_collapse() {
        let chunks = chunk_polyline(&[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0]], &WOMD);
        assert_eq!(chunks, vec![vec![[0.0, 0.0], [1.0, 0.0]]]);
        assert!(chunk_polyline(&[[3.0, 3.0], [3.0, 3.0]], &WOMD).is_empty());
        assert!(chunk_polyline(&[], &WOMD).is_empty());
    }

    #[test]
    fn polygons_close_once() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let closed = close_polygon(&square);
        assert_eq!(closed.len(), 5);
        assert_eq!(closed[4], [0.0, 0.0]);
        assert_eq!(close_polygon(&closed), closed);
        assert_eq!(close_polygon(&[[1.0, 2.0]]), vec![[1.0, 2.0]]);
    }
}
