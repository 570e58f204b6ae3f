//! Poses and relative poses. Every quantity the network sees is expressed in some element's own
//! frame, which is what makes predictions SE(2)-equivariant: moving and turning a whole scene
//! leaves every relative pose unchanged. Computed in f64 so that world frames far from the
//! origin lose nothing before the difference is taken.

use crate::wrap_angle;

/// A position and heading in the scene frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians.
    pub heading: f64,
}

impl Pose {
    /// A pose.
    pub fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    /// A point of the scene frame in this pose's frame.
    pub fn to_local(&self, x: f64, y: f64) -> [f64; 2] {
        self.frame().to_local(x, y)
    }

    /// A vector (a velocity, say) of the scene frame in this pose's frame.
    pub fn rotate_to_local(&self, vx: f64, vy: f64) -> [f64; 2] {
        let (s, c) = self.heading.sin_cos();
        [c * vx + s * vy, -s * vx + c * vy]
    }

    /// A point of this pose's frame in the scene frame.
    pub fn to_world(&self, x: f64, y: f64) -> [f64; 2] {
        self.frame().to_world(x, y)
    }

    /// This pose's frame with its rotation computed once, for mapping many points.
    pub fn frame(&self) -> Frame {
        let (sin, cos) = self.heading.sin_cos();
        Frame {
            origin: *self,
            sin,
            cos,
        }
    }

    /// The pose `other` as seen from this one: `(R(-θ_i)(p_j - p_i), wrap(θ_j - θ_i))`, the
    /// input of the relative pose encoding.
    pub fn relative(&self, other: &Pose) -> [f32; 3] {
        self.frame().relative(other)
    }

    /// Squared distance between the two positions.
    pub fn distance_squared(&self, other: &Pose) -> f64 {
        (self.x - other.x).powi(2) + (self.y - other.y).powi(2)
    }
}

/// A pose's frame, its heading's sine and cosine computed once ([`Pose::frame`]).
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    origin: Pose,
    sin: f64,
    cos: f64,
}

impl Frame {
    /// The pose whose frame this is.
    pub fn origin(&self) -> &Pose {
        &self.origin
    }

    /// A point of the scene frame in this frame.
    pub fn to_local(&self, x: f64, y: f64) -> [f64; 2] {
        let (s, c) = (self.sin, self.cos);
        let (dx, dy) = (x - self.origin.x, y - self.origin.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// [`Pose::relative`] from this frame's pose.
    pub fn relative(&self, other: &Pose) -> [f32; 3] {
        let [x, y] = self.to_local(other.x, other.y);
        [
            x as f32,
            y as f32,
            wrap_angle((other.heading - self.origin.heading) as f32),
        ]
    }

    /// A point of this frame in the scene frame.
    pub fn to_world(&self, x: f64, y: f64) -> [f64; 2] {
        let (s, c) = (self.sin, self.cos);
        [self.origin.x + c * x - s * y, self.origin.y + s * x + c * y]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_and_world_are_inverse() {
        let pose = Pose::new(1000.0, -2000.0, 2.5);
        let [lx, ly] = pose.to_local(1003.0, -1996.0);
        let [wx, wy] = pose.to_world(lx, ly);
        assert!((wx - 1003.0).abs() < 1e-9 && (wy + 1996.0).abs() < 1e-9);
        assert!((lx.hypot(ly) - 5.0).abs() < 1e-9);
    }

    #[test]
    fn relative_poses_ignore_a_common_motion() {
        let (a, b) = (Pose::new(3.0, 4.0, 0.3), Pose::new(-7.0, 1.0, -2.9));
        let motion = Pose::new(-800.0, 650.0, 1.1);
        let moved = |p: &Pose| {
            let [x, y] = motion.to_world(p.x, p.y);
            Pose::new(x, y, p.heading + motion.heading)
        };
        let (r, rm) = (a.relative(&b), moved(&a).relative(&moved(&b)));
        for (u, v) in r.iter().zip(&rm) {
            assert!((u - v).abs() < 1e-5, "{r:?} vs {rm:?}");
        }
        let [x, y, dh] =
            Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2).relative(&Pose::new(0.0, 2.0, 0.0));
        assert!((x - 2.0).abs() < 1e-6 && y.abs() < 1e-6);
        assert!((dh + std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    }
}
