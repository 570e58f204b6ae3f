//! What one network is built from: the `netgenerate` arguments of its layout and the traffic
//! it carries, drawn from the network's seed.
//!
//! Plain cities are the first data's: `netgenerate --rand` layouts at 50 km/h under the run's
//! demand. Varied cities (`SumoOptions::varied`) also draw the layout's kind (random, grid or
//! spider web), the speed limit, the junctions' control, and how busy the streets and the
//! sidewalks are, so that a model trained on them meets more than one kind of road; the plain
//! recipe stays as it was, so a validation split made before keeps its scenes.

use amp_support::seeded::mix;

/// One network's recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct CityPlan {
    /// `netgenerate` arguments, without the output file.
    pub netgenerate: Vec<String>,
    /// Factors on the run's vehicle and pedestrian departures per minute.
    pub demand_factors: (f64, f64),
    /// Whether pedestrians draw their own walking speeds (a spread around 1.4 m/s from
    /// strollers to runners) instead of all walking alike.
    pub pedestrian_speed_spread: bool,
}

/// Speed limits a varied city draws from, m/s (30 to 70 km/h).
const SPEED_LIMITS: [f64; 5] = [8.33, 11.11, 13.89, 16.67, 19.44];

/// Junction controls a varied city draws from (`None`: lights where `netgenerate` guesses
/// them, as in plain cities).
const JUNCTIONS: [Option<&str>; 4] = [
    None,
    Some("priority"),
    Some("right_before_left"),
    Some("allway_stop"),
];

/// Vehicle and pedestrian demand factors a varied city draws from.
const VEHICLE_FACTORS: [f64; 3] = [0.5, 1.0, 1.5];
const PEDESTRIAN_FACTORS: [f64; 4] = [0.5, 1.0, 2.0, 3.0];

/// The recipe of the network with seed `network_seed`.
pub fn plan(network_seed: u64, varied: bool) -> CityPlan {
    let pick = |salt: u64, n: u64| mix(network_seed ^ salt) % n;
    let choose = |salt: u64, n: usize| pick(salt, n as u64) as usize;
    let layout = if varied { pick(10, 4) } else { 0 };
    let mut args = match layout {
        2 => vec![
            "--grid".to_owned(),
            format!("--grid.x-number={}", 3 + pick(11, 4)),
            format!("--grid.y-number={}", 3 + pick(12, 4)),
            format!("--grid.x-length={}", 70 + 10 * pick(13, 9)),
            format!("--grid.y-length={}", 70 + 10 * pick(14, 9)),
        ],
        3 => vec![
            "--spider".to_owned(),
            format!("--spider.arm-number={}", 4 + pick(11, 4)),
            format!("--spider.circle-number={}", 3 + pick(12, 3)),
            format!("--spider.space-radius={}", 60 + 10 * pick(13, 5)),
            "--spider.omit-center".to_owned(),
        ],
        _ => vec![
            "--rand".to_owned(),
            format!("--rand.iterations={}", 25 + pick(1, 25)),
            "--rand.min-distance=50".to_owned(),
            format!("--rand.max-distance={}", 90 + pick(2, 40)),
        ],
    };
    args.insert(1, super::seed_arg(network_seed));
    let speed = if varied {
        SPEED_LIMITS[choose(15, SPEED_LIMITS.len())]
    } else {
        13.89
    };
    args.extend([
        format!("--default.lanenumber={}", 1 + pick(3, 3)),
        "--random-lanenumber".to_owned(),
        format!("--default.speed={speed}"),
        "--turn-lanes=1".to_owned(),
        "--turn-lanes.length=30".to_owned(),
    ]);
    match varied
        .then(|| JUNCTIONS[choose(16, JUNCTIONS.len())])
        .flatten()
    {
        Some(kind) => args.push(format!("--default.junctions.type={kind}")),
        None => args.extend([
            "--tls.guess".to_owned(),
            "--tls.guess.threshold=30".to_owned(),
        ]),
    }
    args.push("--sidewalks.guess".to_owned());
    if varied {
        // netgenerate guesses sidewalks only on streets up to 50 km/h by default: a faster
        // city would have no pedestrians at all.
        args.push("--sidewalks.guess.max-speed=20".to_owned());
    }
    args.extend([
        "--crossings.guess".to_owned(),
        "--no-turnarounds.except-deadend=true".to_owned(),
        "--no-warnings".to_owned(),
    ]);
    let demand_factors = if varied {
        (
            VEHICLE_FACTORS[choose(17, VEHICLE_FACTORS.len())],
            PEDESTRIAN_FACTORS[choose(18, PEDESTRIAN_FACTORS.len())],
        )
    } else {
        (1.0, 1.0)
    };
    CityPlan {
        netgenerate: args,
        demand_factors,
        pedestrian_speed_spread: varied,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_cities_keep_the_first_recipe() {
        let plan = plan(123_456_789, false);
        assert_eq!(plan.netgenerate[..2], ["--rand", "--seed=456789"]);
        assert!(
            plan.netgenerate
                .contains(&"--default.speed=13.89".to_owned())
        );
        assert!(plan.netgenerate.contains(&"--tls.guess".to_owned()));
        assert_eq!(plan.demand_factors, (1.0, 1.0));
        assert!(!plan.pedestrian_speed_spread);
    }

    #[test]
    fn varied_cities_draw_every_kind_of_layout_speed_and_demand() {
        let plans: Vec<CityPlan> = (0..64).map(|seed| plan(mix(seed), true)).collect();
        for layout in ["--rand", "--grid", "--spider"] {
            assert!(
                plans.iter().any(|p| p.netgenerate[0] == layout),
                "{layout} drawn"
            );
        }
        for speed in SPEED_LIMITS {
            let arg = format!("--default.speed={speed}");
            assert!(plans.iter().any(|p| p.netgenerate.contains(&arg)), "{arg}");
        }
        assert!(
            plans
                .iter()
                .any(|p| p.netgenerate.contains(&"--tls.guess".to_owned()))
        );
        assert!(plans.iter().any(|p| {
            p.netgenerate
                .contains(&"--default.junctions.type=allway_stop".to_owned())
        }));
        assert!(plans.iter().any(|p| p.demand_factors.1 == 3.0));
        assert!(plans.iter().any(|p| p.demand_factors.0 == 0.5));
        assert_eq!(plan(mix(5), true), plan(mix(5), true), "seeded");
    }
}
