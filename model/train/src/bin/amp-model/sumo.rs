//! `amp-model sumo --out DIR --train-networks N --val-networks M --seed S`.

use std::{
    collections::BTreeMap,
    path::PathBuf,
    sync::{
        Mutex, PoisonError,
        atomic::{AtomicUsize, Ordering},
    },
};

use amp_train::sumo::{
    NetworkScenes, SumoOptions, map::CentreLines, pairs, scenes::Cutting, simulate_network,
    write_city,
};
use amp_womd::{
    metrics::{MetricsConfig, trajectory_label},
    pb, tfrecord,
};
use anyhow::Context;
use prost::Message;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Output directory: `train.tfrecord`, `val.tfrecord`, their interactive splits
    /// `train-interactive.tfrecord` and `val-interactive.tfrecord` (the scenes with an
    /// interacting pair, which is their only tracks to predict), and `manifest.json`.
    #[arg(long)]
    out: PathBuf,
    /// Random networks simulated for the training split.
    #[arg(long, default_value_t = 8)]
    train_networks: usize,
    /// Random networks (never seen in training) for the validation split.
    #[arg(long, default_value_t = 2)]
    val_networks: usize,
    /// Seed of everything.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    traffic: Traffic,
    /// Seconds between two window starts.
    #[arg(long, default_value_t = 3.0)]
    stride: f64,
    /// Scenes (ego vehicles at least 60 m apart) per window.
    #[arg(long, default_value_t = 2)]
    egos_per_window: usize,
    /// Networks simulated at once (each SUMO run is one thread; default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
}

/// How much traffic, and where SUMO is.
#[derive(Debug, clap::Args)]
struct Traffic {
    /// Simulated seconds per network.
    #[arg(long, default_value_t = 300.0)]
    duration: f64,
    /// Vehicle and bicycle departures per simulated minute.
    #[arg(long, default_value_t = 90.0)]
    vehicles_per_minute: f64,
    /// Pedestrian departures per simulated minute.
    #[arg(long, default_value_t = 45.0)]
    persons_per_minute: f64,
    /// Each network draws its layout (random, grid, spider web), speed limit (30-70 km/h),
    /// junction control and traffic level (0.5-1.5x the vehicles, 0.5-3x the pedestrians),
    /// and pedestrians their walking speeds; without it every network is a random layout at
    /// 50 km/h with the traffic given.
    #[arg(long)]
    varied: bool,
    /// How a road's reverse direction is found, which makes its left boundary a double yellow
    /// centre line or a kerb: `by-junctions` (an edge between the same junctions the other way
    /// round; the shipped model's data, which misses most two-way roads because turn lanes
    /// split their directions at different nodes) or `alongside` (a lane of another road
    /// running the other way along it).
    #[arg(long, value_enum, default_value_t = CentreLines::ByJunctions)]
    centre_lines: CentreLines,
    /// Directory of the SUMO binaries (default: `$SUMO_HOME/bin`, else the `PATH`).
    #[arg(long, env = "AMP_SUMO_BIN")]
    sumo_bin: Option<PathBuf>,
}

impl Traffic {
    fn options(&self, seed: u64, split: &str, cutting: Cutting) -> SumoOptions {
        SumoOptions {
            seed,
            split: split.to_owned(),
            duration: self.duration,
            demand_per_minute: (self.vehicles_per_minute, self.persons_per_minute),
            varied: self.varied,
            centre_lines: self.centre_lines,
            cutting,
            bin_dir: self.sumo_bin.clone(),
        }
    }
}

/// `amp-model sumo-city --out DIR [--seed S] [--index I]`: one city for a simulator in the loop.
#[derive(Debug, clap::Args)]
pub(crate) struct CityArgs {
    /// Output directory: `net.net.xml`, `types.add.xml`, `routes.rou.xml`, `map.json`.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the city (network `--index` of the `city` split).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Which network of the split.
    #[arg(long, default_value_t = 0)]
    index: usize,
    #[command(flatten)]
    traffic: Traffic,
}

pub(crate) fn run_city(args: &CityArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let options = args.traffic.options(args.seed, "city", Cutting::default());
    let seed = write_city(&options, args.index, &args.out)?;
    eprintln!(
        "city {} (network seed {seed}) written to {}",
        args.index,
        args.out.display()
    );
    Ok(())
}

#[derive(Serialize)]
struct NetworkEntry {
    split: String,
    index: usize,
    network_seed: u64,
    netgenerate: Vec<String>,
    scenes: usize,
}

#[derive(Serialize, Default)]
struct SplitSummary {
    scenes: usize,
    tracks: usize,
    tracks_to_predict: BTreeMap<String, usize>,
    labels: BTreeMap<String, usize>,
    /// Scenes with an interacting pair (those of the interactive split).
    interactive_scenes: usize,
}

/// The interacting pair of one scenario and why it was chosen.
#[derive(Serialize)]
struct PairEntry {
    /// Track ids: the scenario's `objects_of_interest`.
    agents: Vec<i32>,
    reason: String,
}

#[derive(Serialize)]
struct Manifest {
    seed: u64,
    duration_seconds: f64,
    vehicles_per_minute: f64,
    persons_per_minute: f64,
    varied: bool,
    /// Written only for `--centre-lines alongside`, so that manifests of the default rule stay
    /// as they were.
    #[serde(skip_serializing_if = "Option::is_none")]
    centre_lines: Option<CentreLines>,
    networks: Vec<NetworkEntry>,
    splits: BTreeMap<String, SplitSummary>,
    /// Per scenario: the label of each track to predict, by track id.
    labels: BTreeMap<String, BTreeMap<i32, String>>,
    /// Per scenario with one: its interacting pair.
    interactions: BTreeMap<String, PairEntry>,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let cutting = Cutting {
        stride_steps: (args.stride * 10.0).round().max(1.0) as usize,
        egos_per_window: args.egos_per_window,
        ..Cutting::default()
    };
    let metrics = MetricsConfig::challenge();
    let mut manifest = Manifest {
        seed: args.seed,
        duration_seconds: args.traffic.duration,
        vehicles_per_minute: args.traffic.vehicles_per_minute,
        persons_per_minute: args.traffic.persons_per_minute,
        varied: args.traffic.varied,
        centre_lines: (args.traffic.centre_lines != CentreLines::ByJunctions)
            .then_some(args.traffic.centre_lines),
        networks: Vec::new(),
        splits: BTreeMap::new(),
        labels: BTreeMap::new(),
        interactions: BTreeMap::new(),
    };
    for (split, networks) in [("train", args.train_networks), ("val", args.val_networks)] {
        let options = args.traffic.options(args.seed, split, cutting);
        let (mut records, mut interactive) = (Vec::new(), Vec::new());
        let summary = manifest.splits.entry(split.to_owned()).or_default();
        let jobs = args.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        });
        for (index, result) in simulate_all(&options, networks, jobs)?
            .into_iter()
            .enumerate()
        {
            for scenario in &result.scenarios {
                summary.scenes += 1;
                summary.tracks += scenario.tracks.len();
                let mut labels = BTreeMap::new();
                for required in &scenario.tracks_to_predict {
                    let track = &scenario.tracks[required.track_index() as usize];
                    let kind = track.object_type().as_str_name().to_owned();
                    *summary.tracks_to_predict.entry(kind).or_default() += 1;
                    let label = trajectory_label(&metrics, track).unwrap_or("unknown");
                    *summary.labels.entry(label.to_owned()).or_default() += 1;
                    labels.insert(track.id(), label.to_owned());
                }
                manifest
                    .labels
                    .insert(scenario.scenario_id().to_owned(), labels);
                records.push(scenario.encode_to_vec());
                if let Some((pair, only)) = interactive_split(scenario) {
                    summary.interactive_scenes += 1;
                    manifest
                        .interactions
                        .insert(scenario.scenario_id().to_owned(), pair);
                    interactive.push(only.encode_to_vec());
                }
            }
            manifest.networks.push(NetworkEntry {
                split: split.to_owned(),
                index,
                network_seed: result.network_seed,
                netgenerate: result.netgenerate,
                scenes: result.scenarios.len(),
            });
        }
        for (name, records) in [
            (split.to_owned(), records),
            (format!("{split}-interactive"), interactive),
        ] {
            let path = args.out.join(format!("{name}.tfrecord"));
            tfrecord::write_file(&path, records.iter().map(Vec::as_slice))
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!(
                "{name}: {} scenes written to {}",
                records.len(),
                path.display()
            );
        }
    }
    let path = args.out.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Hands out no further networks once dropped with its network not done: a failure and a
/// panic alike stop the other workers at their current network.
struct StopUnlessDone<'a> {
    next: &'a AtomicUsize,
    networks: usize,
    done: bool,
}

impl Drop for StopUnlessDone<'_> {
    fn drop(&mut self) {
        if !self.done {
            self.next.store(self.networks, Ordering::Relaxed);
        }
    }
}

/// Simulates networks `0..networks` of a split, `jobs` at a time; their results in order, or the
/// first failure.
fn simulate_all(
    options: &SumoOptions,
    networks: usize,
    jobs: usize,
) -> anyhow::Result<Vec<NetworkScenes>> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new((0..networks).map(|_| None).collect::<Vec<_>>());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, networks.max(1)) {
            scope.spawn(|| {
                loop {
                    let index = next.fetch_add(1, Ordering::Relaxed);
                    if index >= networks {
                        break;
                    }
                    let mut stop = StopUnlessDone {
                        next: &next,
                        networks,
                        done: false,
                    };
                    let started = std::time::Instant::now();
                    let result = simulate_network(options, index);
                    stop.done = result.is_ok();
                    if let Ok(scenes) = &result {
                        eprintln!(
                            "{} network {index}: {} scenes in {:.1} s",
                            options.split,
                            scenes.scenarios.len(),
                            started.elapsed().as_secs_f64()
                        );
                    }
                    results.lock().unwrap_or_else(PoisonError::into_inner)[index] = Some(result);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(PoisonError::into_inner)
        .into_iter()
        .enumerate()
        .map(|(index, result)| {
            result
                .with_context(|| format!("{} network {index} was not simulated", options.split))?
                .with_context(|| format!("simulating {} network {index}", options.split))
        })
        .collect()
}

/// A scenario with an interacting pair as the interactive split holds it: the pair is its only
/// tracks to predict. `None` without a pair.
fn interactive_split(scenario: &pb::Scenario) -> Option<(PairEntry, pb::Scenario)> {
    let index = |id: i32| scenario.tracks.iter().position(|t| t.id() == id);
    let [a, b] = scenario.objects_of_interest[..] else {
        return None;
    };
    let (a, b) = (index(a)?, index(b)?);
    let reason = pairs::interaction(scenario, a, b)?.reason(scenario);
    let only = pb::Scenario {
        tracks_to_predict: scenario
            .tracks_to_predict
            .iter()
            .filter(|r| [a, b].contains(&(r.track_index() as usize)))
            .cloned()
            .collect(),
        ..scenario.clone()
    };
    let entry = PairEntry {
        agents: scenario.objects_of_interest.clone(),
        reason,
    };
    Some((entry, only))
}
