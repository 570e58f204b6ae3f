//! Bootstrap intervals over scenes, on the kinematic baselines of 40 real-format SUMO scenarios:
//! the per-scenario scores rebuild the official report, an interval holds its estimate, a
//! submission paired with itself differs by exactly 0, and a real difference (constant turn
//! rate against constant velocity) is resolved.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use amp_test_kit::data;
use amp_train::evaluation::bootstrap::{
    Interval, Statistic, difference_of, interval_of, resampled, resamples,
};
use amp_womd::{
    baseline::Baseline,
    metrics::{MetricsConfig, compute_metrics, score_scenarios},
    read_scenarios,
};

const STATISTICS: [Statistic; 2] = [
    |r| r.mean_over_types(15, |b| b.map),
    |r| r.mean_over_types(15, |b| b.min_fde),
];

#[test]
fn percentiles_are_the_2_5th_and_97_5th() {
    let values = (0..=200).rev().map(f64::from).chain([f64::NAN]);
    assert_eq!(
        Interval::of(values),
        Some(Interval {
            low: 5.0,
            high: 195.0
        })
    );
    assert_eq!(Interval::of([f64::NAN]), None);
}

#[test]
fn intervals_hold_their_estimate_and_resolve_a_real_difference() {
    let config = MetricsConfig::challenge();
    let scenarios = read_scenarios(&data("womd/metrics/sumo40/scenarios.tfrecord")).unwrap();
    let [cv, ctr] = Baseline::all().map(|b| b.submission(&scenarios));
    let ctr_scores = score_scenarios(&config, &scenarios, &ctr).unwrap();
    let cv_scores = score_scenarios(&config, &scenarios, &cv).unwrap();
    assert_eq!(ctr_scores.len(), scenarios.len());
    let all: Vec<usize> = (0..ctr_scores.len()).collect();
    let whole = ctr_scores.report(&config, &all);
    assert_eq!(whole, compute_metrics(&config, &scenarios, &ctr).unwrap());
    let first = ctr_scores.report(&config, &[0]);
    assert_eq!(first.scenario_ids, [ctr_scores.ids()[0].clone()]);
    assert_ne!(first.metrics, whole.metrics, "one scene is not all of them");

    let draws = resamples(scenarios.len(), 300, 7);
    assert_eq!(draws, resamples(scenarios.len(), 300, 7), "seeded");
    assert!(draws.iter().all(|d| d.len() == scenarios.len()));
    let ctr_values = resampled(&ctr_scores, &config, &draws, &STATISTICS);
    let cv_values = resampled(&cv_scores, &config, &draws, &STATISTICS);
    for (s, statistic) in STATISTICS.iter().enumerate() {
        let estimate = statistic(&whole).unwrap();
        let interval = interval_of(&ctr_values, s).unwrap();
        assert!(
            interval.low < estimate && estimate < interval.high,
            "{estimate} outside {interval:?}"
        );
        assert_eq!(
            difference_of(&ctr_values, &ctr_values, s),
            Some(Interval {
                low: 0.0,
                high: 0.0
            })
        );
    }
    let fde = difference_of(&ctr_values, &cv_values, 1).unwrap();
    assert!(
        fde.high < 0.0,
        "constant turn rate ends nearer than constant velocity: {fde:?}"
    );
}
