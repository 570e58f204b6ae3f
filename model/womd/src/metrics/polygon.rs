//! Oriented boxes and the area two of them share, for the overlap rate.
//!
//! Both boxes are convex, so clipping one by the other's edges (Sutherland-Hodgman) gives their
//! intersection exactly; its shoelace area decides whether they overlap.

/// A convex polygon with counter-clockwise vertices.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ConvexPolygon(Vec<[f64; 2]>);

impl ConvexPolygon {
    /// The box of `length` along `heading` and `width` across it, centred at `center`. A negative
    /// size (WOMD writes -1 for unknown) spans the same box as its absolute value.
    pub(crate) fn oriented_box(center: [f64; 2], heading: f64, length: f64, width: f64) -> Self {
        let (sin, cos) = heading.sin_cos();
        let (half_l, half_w) = (length.abs() / 2.0, width.abs() / 2.0);
        let corner =
            |l: f64, w: f64| [center[0] + cos * l - sin * w, center[1] + sin * l + cos * w];
        Self(vec![
            corner(half_l, half_w),
            corner(-half_l, half_w),
            corner(-half_l, -half_w),
            corner(half_l, -half_w),
        ])
    }

    /// The area of the intersection of two convex polygons.
    pub(crate) fn intersection_area(&self, other: &Self) -> f64 {
        if !self.bounds_touch(other) {
            return 0.0;
        }
        let mut clipped = self.0.clone();
        let n = other.0.len();
        for i in 0..n {
            if clipped.is_empty() {
                return 0.0;
            }
            let (a, b) = (other.0[i], other.0[(i + 1) % n]);
            clipped = clip(&clipped, a, b);
        }
        area(&clipped)
    }

    fn bounds_touch(&self, other: &Self) -> bool {
        let bounds = |p: &Self| {
            p.0.iter().fold(
                [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ],
                |b, v| {
                    [
                        b[0].min(v[0]),
                        b[1].min(v[1]),
                        b[2].max(v[0]),
                        b[3].max(v[1]),
                    ]
                },
            )
        };
        let (a, b) = (bounds(self), bounds(other));
        a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
    }
}

/// Which side of the directed line a -> b the point lies on (positive: left).
fn side(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// The part of `polygon` left of the directed line a -> b.
fn clip(polygon: &[[f64; 2]], a: [f64; 2], b: [f64; 2]) -> Vec<[f64; 2]> {
    let mut out = Vec::with_capacity(polygon.len() + 2);
    for (i, &current) in polygon.iter().enumerate() {
        let previous = polygon[(i + polygon.len() - 1) % polygon.len()];
        let (s_prev, s_cur) = (side(a, b, previous), side(a, b, current));
        if s_cur >= 0.0 {
            if s_prev < 0.0 {
                out.push(crossing(previous, current, s_prev, s_cur));
            }
            out.push(current);
        } else if s_prev >= 0.0 {
            out.push(crossing(previous, current, s_prev, s_cur));
        }
    }
    out
}

fn crossing(p: [f64; 2], q: [f64; 2], s_p: f64, s_q: f64) -> [f64; 2] {
    let t = s_p / (s_p - s_q);
    [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
}

fn area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (p, q) = (polygon[i], polygon[(i + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum();
    twice / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_share_the_area_they_cover() {
        let a = ConvexPolygon::oriented_box([0.0, 0.0], 0.0, 4.0, 2.0);
        let b = ConvexPolygon::oriented_box([1.0, 0.5], 0.0, 4.0, 2.0);
        assert!((a.intersection_area(&b) - 3.0 * 1.5).abs() < 1e-12);
        assert!((a.intersection_area(&a) - 8.0).abs() < 1e-12);
        let far = ConvexPolygon::oriented_box([10.0, 0.0], 0.3, 4.0, 2.0);
        assert_eq!(a.intersection_area(&far), 0.0);
        let touching = ConvexPolygon::oriented_box([4.0, 0.0], 0.0, 4.0, 2.0);
        assert!(a.intersection_area(&touching).abs() < 1e-12);
    }

    #[test]
    fn a_rotated_square_inside_a_big_one_keeps_its_area() {
        let big = ConvexPolygon::oriented_box([0.0, 0.0], 0.0, 10.0, 10.0);
        let small = ConvexPolygon::oriented_box([1.0, -1.0], 0.7, 2.0, 1.0);
        assert!((big.intersection_area(&small) - 2.0).abs() < 1e-12);
        let unknown = ConvexPolygon::oriented_box([1.0, -1.0], 0.7, -2.0, -1.0);
        assert!((big.intersection_area(&unknown) - 2.0).abs() < 1e-12);
    }
}
