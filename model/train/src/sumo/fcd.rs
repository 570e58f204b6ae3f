//! SUMO floating-car data (`--fcd-output` as CSV): where every vehicle and person was at every
//! step.
//!
//! SUMO reports a vehicle's front bumper and an angle in degrees clockwise from north; the
//! scenarios want the box centre and a heading counter-clockwise from +x, so both are
//! converted here, with the box length of the object's class.

use std::collections::HashMap;

use super::{SumoError, demand::class_of};

/// One observed state, scenario conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcdState {
    /// Box centre, metres.
    pub x: f64,
    /// Box centre, metres.
    pub y: f64,
    /// Radians, counter-clockwise from +x.
    pub heading: f64,
    /// Metres per second along the heading.
    pub speed: f64,
}

/// One object's states by 0.1 s step.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// The vType id.
    pub class: String,
    /// States by step index.
    pub states: HashMap<usize, FcdState>,
}

/// Parses an FCD CSV (`;`-separated, plain column names) into `timelines`, keyed by
/// `prefix` + object id so vehicles and persons never collide.
pub fn read_fcd(
    text: &str,
    prefix: &str,
    step_seconds: f64,
    timelines: &mut HashMap<String, Timeline>,
) -> Result<(), SumoError> {
    let mut lines = text.lines();
    // No one on the move writes no rows; SUMO then leaves the file empty or one blank line.
    let Some(header) = lines.next().filter(|h| !h.trim().is_empty()) else {
        return Ok(());
    };
    let columns: Vec<&str> = header.split(';').collect();
    let column = |name: &str| {
        columns
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| SumoError::Parse(format!("FCD: no column {name:?} in {header:?}")))
    };
    let (time, id, x, y, angle, kind, speed) = (
        column("time")?,
        column("id")?,
        column("x")?,
        column("y")?,
        column("angle")?,
        column("type")?,
        column("speed")?,
    );
    for (n, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(';').collect();
        let get = |i: usize| fields.get(i).copied().unwrap_or("");
        let number = |i: usize| {
            get(i).parse::<f64>().map_err(|_| {
                SumoError::Parse(format!("FCD line {}: bad number {:?}", n + 2, get(i)))
            })
        };
        if get(id).is_empty() {
            continue;
        }
        let class = get(kind);
        let length = class_of(class).map_or(0.0, |c| c.length);
        let heading = (90.0 - number(angle)?).to_radians();
        let (sin, cos) = heading.sin_cos();
        let state = FcdState {
            x: number(x)? - cos * length / 2.0,
            y: number(y)? - sin * length / 2.0,
            heading,
            speed: number(speed)?,
        };
        let step = (number(time)? / step_seconds).round() as usize;
        timelines
            .entry(format!("{prefix}{}", get(id)))
            .or_insert_with(|| Timeline {
                class: class.to_owned(),
                states: HashMap::new(),
            })
            .states
            .insert(step, state);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_without_rows_has_no_timelines() {
        for text in ["", "\n", "  \n"] {
            let mut timelines = HashMap::new();
            read_fcd(text, "p:", 0.1, &mut timelines).unwrap();
            assert!(timelines.is_empty());
        }
    }

    #[test]
    fn front_bumpers_become_box_centres_and_angles_headings() {
        let text = "time;id;x;y;angle;type;speed;pos;lane;edge\n\
                    0.00;v1;10.0;20.0;90.0;car;5.0;1;a_0;\n\
                    0.10;v1;10.5;20.0;90.0;car;5.0;1;a_0;\n\
                    0.10;v2;0.0;0.0;0.0;bus;1.0;1;a_0;\n";
        let mut timelines = HashMap::new();
        read_fcd(text, "veh:", 0.1, &mut timelines).unwrap();
        let v1 = &timelines["veh:v1"];
        assert_eq!(v1.states.len(), 2);
        let s = v1.states[&1];
        assert!((s.x - (10.5 - 2.25)).abs() < 1e-9 && (s.y - 20.0).abs() < 1e-9);
        assert!(s.heading.abs() < 1e-12);
        let bus = timelines["veh:v2"].states[&1];
        assert!((bus.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(
            (bus.y + 6.0).abs() < 1e-9,
            "north-facing bus centre 6 m behind its front"
        );
        assert!(read_fcd("time;id\n0;v\n", "", 0.1, &mut timelines).is_err());
    }
}
