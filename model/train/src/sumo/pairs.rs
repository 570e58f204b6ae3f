//! The interacting pair of a scene, as WOMD's interactive split marks one: two agents whose
//! futures cross (one passes where the other was, or will be, a few seconds apart: one yields or
//! both squeeze through a conflict point at a junction or crossing) or close in on each other
//! to within a few metres at the same time (not merely walking or queueing side by side all
//! along). A crossing is the stronger interaction and wins; among pairs
//! of one kind the tighter wins.

use amp_womd::pb;

/// Two paths cross where they come this close, metres.
const CROSSING_METRES: f64 = 1.5;
/// ... at most this many steps apart in time (4 s).
const CROSSING_STEPS: usize = 40;
/// ... with headings at least this far apart, radians (not one following the other).
const CROSSING_HEADINGS: f32 = 0.6;
/// Two boxes are close when the clearance between them gets this small, metres.
const CLOSE_METRES: f64 = 2.0;
/// ... after closing in by at least this much since the current step, metres.
const APPROACH_METRES: f64 = 1.0;
/// An agent of the pair moves at least this far over the future, metres.
const MOVED_METRES: f64 = 3.0;

/// How two agents interact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Interaction {
    /// Their paths cross.
    Crossing {
        /// Track index of the agent that passes the conflict point first.
        first: usize,
        /// Track index of the agent that passes it later (the one that yields, or is behind).
        second: usize,
        /// How far apart the paths are at the conflict point.
        metres: f64,
        /// How much later `second` passes it.
        seconds: f64,
        /// How far apart their headings are there, radians.
        headings: f32,
    },
    /// Their boxes come close at the same time.
    Close {
        /// The two track indices.
        tracks: [usize; 2],
        /// The smallest clearance between the boxes (as circles), metres.
        metres: f64,
        /// When, after the current step.
        seconds: f64,
    },
}

impl Interaction {
    /// The pair's track indices, the one that passes first first for a crossing.
    pub fn tracks(&self) -> [usize; 2] {
        match *self {
            Self::Crossing { first, second, .. } => [first, second],
            Self::Close { tracks, .. } => tracks,
        }
    }

    /// Why the pair was chosen, in words, naming the tracks by id.
    pub fn reason(&self, scenario: &pb::Scenario) -> String {
        let id = |t: usize| scenario.tracks[t].id();
        match *self {
            Self::Crossing {
                first,
                second,
                metres,
                seconds,
                headings,
            } => format!(
                "paths cross: {} passes {metres:.1} m from where {} passes {seconds:.1} s \
                 later, headings {headings:.2} rad apart",
                id(first),
                id(second)
            ),
            Self::Close {
                tracks,
                metres,
                seconds,
            } => format!(
                "close: {} and {} come within {metres:.1} m of each other (box to box) at \
                 {seconds:.1} s",
                id(tracks[0]),
                id(tracks[1])
            ),
        }
    }

    /// Smaller is a stronger interaction: crossings first, then the tighter.
    fn rank(&self) -> (u8, f64) {
        match *self {
            Self::Crossing {
                metres, seconds, ..
            } => (0, seconds + metres),
            Self::Close { metres, .. } => (1, metres),
        }
    }
}

/// A track's future from the current step on: centre, heading and box radius.
struct Future {
    points: Vec<([f64; 2], f32)>,
    radius: f64,
}

impl Future {
    /// `None` unless the track is valid at every step from `current` on.
    fn of(track: &pb::Track, current: usize) -> Option<Self> {
        let states = track.states.get(current..)?;
        let points = states
            .iter()
            .map(|s| {
                s.valid()
                    .then(|| ([s.center_x(), s.center_y()], s.heading()))
            })
            .collect::<Option<Vec<_>>>()?;
        let now = states.first()?;
        let radius = f64::from(now.length().max(now.width())) / 2.0;
        Some(Self { points, radius })
    }

    fn moved(&self) -> f64 {
        match (self.points.first(), self.points.last()) {
            (Some((a, _)), Some((b, _))) => distance(*a, *b),
            _ => 0.0,
        }
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// How tracks `a` and `b` of `scenario` interact over the future, if they do.
pub fn interaction(scenario: &pb::Scenario, a: usize, b: usize) -> Option<Interaction> {
    let current = usize::try_from(scenario.current_time_index()).ok()?;
    let fa = Future::of(scenario.tracks.get(a)?, current)?;
    let fb = Future::of(scenario.tracks.get(b)?, current)?;
    let (moved_a, moved_b) = (fa.moved(), fb.moved());
    let seconds = |steps: usize| steps as f64 * 0.1;
    if moved_a >= MOVED_METRES && moved_b >= MOVED_METRES {
        let mut best: Option<Interaction> = None;
        for (i, &(pa, ha)) in fa.points.iter().enumerate() {
            let from = i.saturating_sub(CROSSING_STEPS);
            let to = (i + CROSSING_STEPS + 1).min(fb.points.len());
            for (j, &(pb_, hb)) in fb.points.iter().enumerate().take(to).skip(from) {
                let metres = distance(pa, pb_);
                let headings = amp_scene::wrap_angle(ha - hb).abs();
                if metres > CROSSING_METRES || headings < CROSSING_HEADINGS {
                    continue;
                }
                let (first, second) = if i <= j { (a, b) } else { (b, a) };
                let found = Interaction::Crossing {
                    first,
                    second,
                    metres,
                    seconds: seconds(i.abs_diff(j)),
                    headings,
                };
                if best.is_none_or(|b| found.rank() < b.rank()) {
                    best = Some(found);
                }
            }
        }
        if best.is_some() {
            return best;
        }
    }
    if moved_a.max(moved_b) < MOVED_METRES {
        return None;
    }
    let clearances: Vec<f64> = fa
        .points
        .iter()
        .zip(&fb.points)
        .map(|((pa, _), (pb_, _))| distance(*pa, *pb_) - fa.radius - fb.radius)
        .collect();
    let (step, clearance) = clearances
        .iter()
        .copied()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(&y.1))?;
    let approached = clearances.first()? - clearance >= APPROACH_METRES;
    (clearance <= CLOSE_METRES && approached).then_some(Interaction::Close {
        tracks: [a, b],
        metres: clearance.max(0.0),
        seconds: seconds(step),
    })
}

/// The most strongly interacting pair among `candidates` (track indices), if any pair interacts.
pub fn interacting_pair(scenario: &pb::Scenario, candidates: &[usize]) -> Option<Interaction> {
    let mut best: Option<Interaction> = None;
    for (k, &a) in candidates.iter().enumerate() {
        for &b in &candidates[k + 1..] {
            if let Some(found) = interaction(scenario, a, b)
                && best.is_none_or(|b| found.rank() < b.rank())
            {
                best = Some(found);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A track moving from `start` by `velocity` per step, heading along it (valid from step 0).
    fn track(id: i32, start: [f64; 2], velocity: [f64; 2]) -> pb::Track {
        let heading = velocity[1].atan2(velocity[0]) as f32;
        pb::Track {
            id: Some(id),
            object_type: Some(pb::track::ObjectType::TypeVehicle as i32),
            states: (0..91)
                .map(|s| pb::ObjectState {
                    center_x: Some(start[0] + velocity[0] * s as f64),
                    center_y: Some(start[1] + velocity[1] * s as f64),
                    length: Some(4.0),
                    width: Some(2.0),
                    heading: Some(heading),
                    valid: Some(true),
                    ..Default::default()
                })
                .collect(),
        }
    }

    fn scenario(tracks: Vec<pb::Track>) -> pb::Scenario {
        pb::Scenario {
            current_time_index: Some(10),
            tracks,
            ..Default::default()
        }
    }

    #[test]
    fn crossing_paths_beat_driving_close_and_the_earlier_agent_comes_first() {
        // 0 drives east along y = 0 at 10 m/s (at x = 40 at step 40); 1 drives north along
        // x = 40 and is at y = 0 at step 60: a crossing 2 s apart, 0 first. 2 drives beside 0,
        // 6 m to its left and drifting closer: close (0.65 m between the boxes at 8 s, 1.85 m
        // now), and its crossing with 1 is 2.5 s apart, looser than 0's. 3 is far away.
        let s = scenario(vec![
            track(10, [0.0, 0.0], [1.0, 0.0]),
            track(11, [40.0, -60.0], [0.0, 1.0]),
            track(12, [0.0, 6.0], [1.0, -0.015]),
            track(13, [500.0, 500.0], [1.0, 0.0]),
        ]);
        let Some(Interaction::Crossing {
            first,
            second,
            seconds,
            headings,
            ..
        }) = interaction(&s, 1, 0)
        else {
            panic!("0 and 1 cross")
        };
        assert_eq!((first, second), (0, 1));
        assert!((seconds - 2.0).abs() < 1e-9, "{seconds}");
        assert!((headings - std::f32::consts::FRAC_PI_2).abs() < 1e-3);
        let Some(Interaction::Close {
            metres, seconds, ..
        }) = interaction(&s, 0, 2)
        else {
            panic!("2 closes in on 0")
        };
        assert!(
            (metres - 0.65).abs() < 1e-6 && (seconds - 8.0).abs() < 1e-9,
            "{metres}"
        );
        assert_eq!(interaction(&s, 0, 3), None);
        let best = interacting_pair(&s, &[0, 1, 2, 3]).unwrap();
        assert_eq!(best.tracks(), [0, 1]);
        assert!(
            best.reason(&s).starts_with("paths cross: 10 passes"),
            "{}",
            best.reason(&s)
        );
    }

    #[test]
    fn agents_side_by_side_all_along_or_standing_still_or_leaving_do_not_interact() {
        let mut gone = track(21, [0.0, 3.0], [0.1, 0.0]);
        gone.states[50].valid = Some(false);
        let s = scenario(vec![
            track(20, [0.0, 0.0], [0.1, 0.0]),
            gone,
            track(22, [9.0, 3.0], [0.0, 0.0]),
            track(23, [14.0, 3.0], [0.0, 0.0]),
            track(24, [0.0, 4.5], [0.1, 0.0]),
        ]);
        assert_eq!(
            interaction(&s, 0, 1),
            None,
            "1 is not valid over the whole future"
        );
        assert!(
            interaction(&s, 0, 2).is_some(),
            "0 drives up to 2, which stands: one moving is enough"
        );
        assert_eq!(interaction(&s, 2, 3), None, "neither moves");
        assert_eq!(
            interaction(&s, 0, 4),
            None,
            "0.5 m apart all along: no approach"
        );
    }
}
