//! Driving data made here: Eclipse SUMO simulates city traffic and the simulation is cut into
//! WOMD `Scenario`s (`../shared/DESIGN.md` section 3 has the recipe this follows).
//!
//! Per network: `netgenerate --rand` builds a random city (1-3 lanes, turn pockets, traffic
//! lights, sidewalks, crossings; varied cities are also grids and spider webs with other speed
//! limits, junction controls and traffic levels: [`layout`]), seeded random trips for cars, vans, trucks, buses, cyclists
//! and pedestrians are routed by `duarouter`, `sumo` simulates at 0.1 s and writes floating-car
//! data, and [`scenes::cut_scenes`] cuts 9.1 s windows around ego vehicles. Everything derives
//! from the seed, the split name and the network index, so train and validation networks never
//! coincide and a rerun writes the same scenarios.
//!
//! - [`layout`]: what a network is built from. - [`net`]: the network file. - [`map`]: its WOMD map features. - [`demand`]: road users and
//!   trips. - [`fcd`]: the simulation output. - [`scenes`]: windows into scenarios.

pub mod demand;
pub mod fcd;
pub mod layout;
pub mod map;
pub mod net;
pub mod pairs;
pub mod scenes;

use std::{
    collections::HashMap,
    path::{Path, PathBuf},
    process::Command,
};

use amp_scene::PolylineChunking;
use amp_support::seeded::mix;
use amp_womd::{map_from_features, pb};
use demand::{Demand, trips_xml, types_xml};
use scenes::Cutting;

/// A simulation that could not be run or read.
#[derive(Debug, thiserror::Error)]
pub enum SumoError {
    /// A SUMO tool failed or could not be started.
    #[error("{tool} failed: {message}")]
    Tool {
        /// The tool.
        tool: String,
        /// Its exit status and the end of its error output.
        message: String,
    },
    /// A file SUMO wrote does not parse.
    #[error("{0}")]
    Parse(String),
    /// A working file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

/// How much to simulate and how to cut it.
#[derive(Debug, Clone, PartialEq)]
pub struct SumoOptions {
    /// Run seed.
    pub seed: u64,
    /// Names the split; part of every network's seed.
    pub split: String,
    /// Simulated seconds per network.
    pub duration: f64,
    /// Traffic: vehicle and pedestrian departures per simulated minute.
    pub demand_per_minute: (f64, f64),
    /// Whether each network draws its layout's kind, speed limit, junction control and traffic
    /// level ([`layout::plan`]) instead of being a random layout at 50 km/h under
    /// `demand_per_minute`.
    pub varied: bool,
    /// How a road's reverse direction is found (centre line or kerb on its left).
    pub centre_lines: map::CentreLines,
    /// Scene cutting.
    pub cutting: Cutting,
    /// Where the SUMO binaries are (`None`: `$SUMO_HOME/bin`, else the `PATH`).
    pub bin_dir: Option<PathBuf>,
}

/// What one network gave.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkScenes {
    /// The network's seed.
    pub network_seed: u64,
    /// Its `netgenerate` arguments.
    pub netgenerate: Vec<String>,
    /// The scenarios cut from it.
    pub scenarios: Vec<pb::Scenario>,
}

/// Step length of the simulation, seconds.
const STEP_SECONDS: f64 = 0.1;

/// A network with its routed traffic, written into a working directory: `net.net.xml`,
/// `types.add.xml`, `routes.rou.xml`.
struct City {
    network_seed: u64,
    netgenerate: Vec<String>,
    network: net::Network,
}

/// The seed of network `index` of the split: everything about the network derives from it.
pub fn network_seed(options: &SumoOptions, index: usize) -> u64 {
    let split_key = options
        .split
        .bytes()
        .fold(0u64, |h, b| mix(h ^ u64::from(b)));
    mix(options.seed ^ mix(split_key ^ index as u64))
}

/// Builds network `index` of the split and routes its traffic, into `dir`.
fn build_city(options: &SumoOptions, index: usize, dir: &Path) -> Result<City, SumoError> {
    let network_seed = network_seed(options, index);
    let path = |name: &str| dir.join(name);
    let plan = layout::plan(network_seed, options.varied);
    let netgenerate = plan.netgenerate;
    let mut args = netgenerate.clone();
    args.push(format!("--output-file={}", path("net.net.xml").display()));
    run(options, "netgenerate", &args)?;
    let network = net::Network::parse(&read(&path("net.net.xml"))?)?;
    let demand = Demand {
        vehicles_per_minute: options.demand_per_minute.0 * plan.demand_factors.0,
        persons_per_minute: options.demand_per_minute.1 * plan.demand_factors.1,
        until: (options.duration - 20.0).max(1.0),
    };
    write(
        &path("types.add.xml"),
        &types_xml(plan.pedestrian_speed_spread),
    )?;
    write(
        &path("trips.xml"),
        &trips_xml(&network, &demand, network_seed),
    )?;
    run(
        options,
        "duarouter",
        &[
            format!("--net-file={}", path("net.net.xml").display()),
            format!("--additional-files={}", path("types.add.xml").display()),
            format!("--route-files={}", path("trips.xml").display()),
            format!("--output-file={}", path("routes.rou.xml").display()),
            format!("--vtype-output={}", path("vtypes.xml").display()),
            "--ignore-errors".to_owned(),
            "--no-step-log".to_owned(),
            "--no-warnings".to_owned(),
            seed_arg(network_seed),
        ],
    )?;
    Ok(City {
        network_seed,
        netgenerate,
        network,
    })
}

/// The seed argument of every SUMO tool for one network.
fn seed_arg(network_seed: u64) -> String {
    format!("--seed={}", network_seed % 1_000_000)
}

/// Writes network `index` of the split as a city for a simulator in the loop: the SUMO files
/// (`net.net.xml`, `types.add.xml`, `routes.rou.xml`) and `map.json`, the whole network's map
/// as an `amp.v1.Map` in proto3 JSON, made exactly as the training scenes' maps are. Returns
/// the network seed.
pub fn write_city(options: &SumoOptions, index: usize, dir: &Path) -> Result<u64, SumoError> {
    let city = build_city(options, index, dir)?;
    let features = map::crop(
        &map::map_elements(&city.network, options.centre_lines),
        [0.0, 0.0],
        f64::INFINITY,
    );
    let map = map_from_features(&features, &PolylineChunking::default()).to_proto();
    let path = dir.join("map.json");
    let json = serde_json::to_string(&map).map_err(|e| SumoError::Io {
        path: path.clone(),
        source: std::io::Error::other(e),
    })?;
    write(&path, &json)?;
    Ok(city.network_seed)
}

/// Simulates network `index` of the split and cuts it into scenarios.
pub fn simulate_network(options: &SumoOptions, index: usize) -> Result<NetworkScenes, SumoError> {
    let dir = tempfile::tempdir().map_err(|source| SumoError::Io {
        path: std::env::temp_dir(),
        source,
    })?;
    let path = |name: &str| dir.path().join(name);
    let City {
        network_seed,
        netgenerate,
        network,
    } = build_city(options, index, dir.path())?;
    run(
        options,
        "sumo",
        &[
            format!("--net-file={}", path("net.net.xml").display()),
            format!("--route-files={}", path("routes.rou.xml").display()),
            format!("--additional-files={}", path("types.add.xml").display()),
            format!("--step-length={STEP_SECONDS}"),
            "--begin=0".to_owned(),
            format!("--end={}", options.duration),
            format!("--fcd-output={}", path("vehicles.csv").display()),
            format!("--person-fcd-output={}", path("persons.csv").display()),
            "--fcd-output.skip-empty".to_owned(),
            "--fcd-output.attributes=x,y,angle,type,speed".to_owned(),
            "--output.column-header=plain".to_owned(),
            "--time-to-teleport=120".to_owned(),
            // duarouter routes every walk; a few of them cross a junction whose walking areas
            // SUMO then finds disconnected, and without this the whole run quits for it.
            "--ignore-route-errors".to_owned(),
            "--no-step-log".to_owned(),
            "--no-warnings".to_owned(),
            "--duration-log.disable".to_owned(),
            seed_arg(network_seed),
        ],
    )?;
    let mut timelines = HashMap::new();
    fcd::read_fcd(
        &read(&path("vehicles.csv"))?,
        "v:",
        STEP_SECONDS,
        &mut timelines,
    )?;
    fcd::read_fcd(
        &read(&path("persons.csv"))?,
        "p:",
        STEP_SECONDS,
        &mut timelines,
    )?;
    let elements = map::map_elements(&network, options.centre_lines);
    let steps = (options.duration / STEP_SECONDS).round() as usize;
    let prefix = format!("sumo-{}-{index:03}", options.split);
    let scenarios = scenes::cut_scenes(
        &timelines,
        steps,
        &elements,
        &options.cutting,
        &prefix,
        network_seed,
    );
    Ok(NetworkScenes {
        network_seed,
        netgenerate,
        scenarios,
    })
}

fn read(path: &Path) -> Result<String, SumoError> {
    std::fs::read_to_string(path).map_err(|source| SumoError::Io {
        path: path.to_owned(),
        source,
    })
}

fn write(path: &Path, text: &str) -> Result<(), SumoError> {
    std::fs::write(path, text).map_err(|source| SumoError::Io {
        path: path.to_owned(),
        source,
    })
}

/// `--sumo-bin`, else `$SUMO_HOME/bin`, else where the `eclipse-sumo` Python package put its
/// binaries (pip may install them off the `PATH`), else the `PATH`.
fn tool_path(options: &SumoOptions, tool: &str) -> PathBuf {
    let python_home = || {
        let output = Command::new("python3")
            .args(["-c", "import sumo; print(sumo.SUMO_HOME)"])
            .output()
            .ok()?;
        let home = String::from_utf8(output.stdout).ok()?;
        Some(PathBuf::from(home.trim()).join("bin"))
    };
    options
        .bin_dir
        .clone()
        .or_else(|| std::env::var_os("SUMO_HOME").map(|home| PathBuf::from(home).join("bin")))
        .or_else(python_home)
        .map(|dir| dir.join(tool))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from(tool))
}

fn run(options: &SumoOptions, tool: &str, args: &[String]) -> Result<(), SumoError> {
    let output = Command::new(tool_path(options, tool))
        .args(args)
        .output()
        .map_err(|e| SumoError::Tool {
            tool: tool.to_owned(),
            message: format!("{e} (install it with `pip install eclipse-sumo`)"),
        })?;
    if output.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    let tail: String = stderr
        .lines()
        .rev()
        .take(5)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join("\n");
    Err(SumoError::Tool {
        tool: tool.to_owned(),
        message: format!("{}: {tail}", output.status),
    })
}
