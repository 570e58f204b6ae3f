//! `amp session`: a simulator's tick loop against the server. One scenario of a WOMD file is
//! opened as sessions (the caller driving the SDC, or the agents named, along their logged
//! future), ticked at a fixed rate, and each tick's latency is reported, those that decoded the
//! model's next 0.5 s apart. `--stateless` runs the same loop the way a simulator must without
//! sessions: every tick sends the whole scene (every agent's last 1.1 s and the map) as a
//! one-token rollout and takes its first state. `--server-pid` adds the server's CPU time per
//! tick, read from `/proc`, so the two can be compared back to back, and its resident memory
//! before, after the ticks and, with `--settle-s`, once abandoned sessions have expired.

use std::{
    path::PathBuf,
    time::{Duration, Instant},
};

use amp_client::{Client, Session};
use amp_proto::amp::v1 as api;
use amp_scene::{AgentState, PolylineChunking, Scene, moved_to, observed_only, slide_window};
use amp_womd::{pb, scenario_to_scene};
use anyhow::{Context, bail};
use serde::Serialize;

use crate::{calls::ScenarioArgs, load::report::Percentiles, out::outln};

#[derive(Debug, clap::Args)]
pub(crate) struct SessionArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// The agents the caller drives along their logged future (ids); the scenario's SDC when
    /// absent. The model drives every other drivable agent.
    #[arg(long, value_delimiter = ',')]
    drive: Vec<i32>,
    /// Ticks per session (0.1 s each): the log's future is 80 ticks; the driven agents hold
    /// their last logged state after it.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    ticks: u32,
    /// Sessions ticking at once, each its own simulator.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    sessions: u32,
    /// Ticks per second of each session (0: as fast as answered).
    #[arg(long, default_value_t = 10.0)]
    hz: f64,
    /// Spread the sessions' starts evenly over one 0.5 s token, as independent simulators'
    /// are; without it they tick in lockstep, every session's token boundary at once (the
    /// worst case for the batch).
    #[arg(long)]
    stagger: bool,
    /// Seed of the model agents' draws (session `s` takes this plus `s`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Tokens (0.5 s each) between the sessions' re-anchors, 1 to 15 (the server's default:
    /// 15).
    #[arg(long)]
    anchor_tokens: Option<u32>,
    /// Send the whole scene every tick (a one-token Rollout call) instead of a session.
    #[arg(long)]
    stateless: bool,
    /// Leave the sessions open at the end, for the server's idle timeout to close (how a
    /// crashed simulator leaves them).
    #[arg(long)]
    abandon: bool,
    /// The server's process id: reports its CPU time per tick and its resident memory.
    #[arg(long)]
    server_pid: Option<u32>,
    /// With --server-pid, how long to go on reading the server's resident memory after the
    /// ticks, seconds (past the idle timeout, for sessions left with --abandon).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=3600))]
    settle_s: u32,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// What `amp session` prints.
#[derive(Debug, Serialize)]
struct SessionReport {
    mode: &'static str,
    sessions: u32,
    ticks_per_session: u32,
    hz: f64,
    staggered: bool,
    /// Agents the model drives in each session.
    model_agents: usize,
    ticks_sent: usize,
    ticks_answered: usize,
    errors: usize,
    reopened: u32,
    /// Ticks that only read the decoded chunk.
    off_boundary_ms: Percentiles,
    /// Ticks that decoded the model's next 0.5 s (every 5th; every tick when stateless).
    on_boundary_ms: Percentiles,
    all_ms: Percentiles,
    elapsed_s: f64,
    /// The server's CPU seconds per answered tick, with --server-pid.
    server_cpu_ms_per_tick: Option<f64>,
    /// The server's resident memory, with --server-pid.
    server_rss_mib: Option<Resident>,
}

/// The server's resident memory (VmRSS), MiB.
#[derive(Debug, Clone, Copy, Serialize)]
struct Resident {
    /// Before the first session opened.
    before: f64,
    /// When every session had ticked its last.
    after_ticks: f64,
    /// `--settle-s` seconds later.
    settled: f64,
}

/// One session's ticks: (decoded, latency) per answered tick, errors, reopens.
#[derive(Debug, Default)]
struct Ticks {
    model_agents: usize,
    answered: Vec<(bool, Duration)>,
    errors: usize,
    reopened: u32,
}

/// The scene and who drives what.
#[derive(Debug, Clone)]
struct Simulation {
    scenario: pb::Scenario,
    scene: Scene,
    /// The caller's agents: (agent id, track index).
    drive: Vec<(i32, usize)>,
    /// The sessions' re-anchor period, tokens (`None`: the server's).
    anchor_tokens: Option<u32>,
}

impl Simulation {
    fn new(scenario: pb::Scenario, drive: &[i32]) -> anyhow::Result<Self> {
        let mut scene = scenario_to_scene(&scenario, &PolylineChunking::default())?;
        scene.focal.clear();
        let ids: Vec<i32> = if drive.is_empty() {
            let sdc = usize::try_from(scenario.sdc_track_index())
                .ok()
                .and_then(|i| scenario.tracks.get(i))
                .context("the scenario names no SDC track: give --drive")?;
            vec![sdc.id()]
        } else {
            drive.to_vec()
        };
        let drive = ids
            .iter()
            .map(|&id| {
                let track = scenario
                    .tracks
                    .iter()
                    .position(|t| t.id() == id)
                    .with_context(|| format!("--drive {id}: no track of the scenario has it"))?;
                Ok((id, track))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(Self {
            scenario,
            scene,
            drive,
            anchor_tokens: None,
        })
    }

    fn open_request(&self, seed: u64) -> api::OpenSessionRequest {
        api::OpenSessionRequest {
            scene: Some(self.scene.to_proto()),
            caller_agent_ids: self.drive.iter().map(|&(id, _)| id).collect(),
            options: Some(api::SessionOptions {
                seed,
                temperature: None,
                anchor_tokens: self.anchor_tokens,
            }),
        }
    }

    /// The caller's agents' logged states at tick `tick` (the last valid one past the log).
    fn driven(&self, tick: u32) -> Vec<api::TickState> {
        let now = self.scenario.current_time_index() as usize;
        self.drive
            .iter()
            .filter_map(|&(id, track)| {
                let states = &self.scenario.tracks[track].states;
                let wanted = (now + tick as usize).min(states.len().saturating_sub(1));
                let state = states[..=wanted].iter().rev().find(|s| s.valid())?;
                Some(api::TickState {
                    agent_id: id,
                    x: state.center_x(),
                    y: state.center_y(),
                    heading: state.heading(),
                })
            })
            .collect()
    }
}

pub(crate) async fn run(client: &Client, args: &SessionArgs) -> anyhow::Result<()> {
    if !(args.hz == 0.0 || (args.hz.is_finite() && (0.01..=1000.0).contains(&args.hz))) {
        bail!(
            "--hz must be 0 (as fast as answered) or in 0.01..=1000, got {}",
            args.hz
        );
    }
    let simulation = Simulation {
        anchor_tokens: args.anchor_tokens,
        ..Simulation::new(args.scenario.read()?, &args.drive)?
    };
    let cpu_before = args.server_pid.map(cpu_seconds).transpose()?;
    let rss_before = args.server_pid.map(resident_mib).transpose()?;
    let started = Instant::now();
    let tasks: Vec<_> = (0..args.sessions)
        .map(|s| {
            let (client, simulation) = (client.clone(), simulation.clone());
            let (ticks, hz, stateless, abandon) =
                (args.ticks, args.hz, args.stateless, args.abandon);
            let seed = args.seed + u64::from(s);
            let delay = if args.stagger {
                Duration::from_secs_f64(TOKEN_SECONDS * f64::from(s) / f64::from(args.sessions))
            } else {
                Duration::ZERO
            };
            tokio::spawn(async move {
                tokio::time::sleep(delay).await;
                if stateless {
                    stateless_loop(&client, &simulation, seed, ticks, hz).await
                } else {
                    session_loop(&client, &simulation, (seed, ticks, hz), abandon).await
                }
            })
        })
        .collect();
    let mut all = Ticks::default();
    for task in tasks {
        let ticks = task.await.context("a session task")??;
        all.model_agents = ticks.model_agents;
        all.answered.extend(ticks.answered);
        all.errors += ticks.errors;
        all.reopened += ticks.reopened;
    }
    let elapsed = started.elapsed();
    let cpu = match (args.server_pid, cpu_before) {
        (Some(pid), Some(before)) => Some(cpu_seconds(pid)? - before),
        _ => None,
    };
    let rss = match (args.server_pid, rss_before) {
        (Some(pid), Some(before)) => {
            let after_ticks = resident_mib(pid)?;
            tokio::time::sleep(Duration::from_secs(args.settle_s.into())).await;
            Some(Resident {
                before,
                after_ticks,
                settled: resident_mib(pid)?,
            })
        }
        _ => None,
    };
    let pick = |decoded: Option<bool>| -> Vec<Duration> {
        all.answered
            .iter()
            .filter(|(d, _)| decoded.is_none_or(|want| *d == want))
            .map(|&(_, t)| t)
            .collect()
    };
    let report = SessionReport {
        mode: if args.stateless {
            "stateless"
        } else {
            "session"
        },
        sessions: args.sessions,
        ticks_per_session: args.ticks,
        hz: args.hz,
        staggered: args.stagger,
        model_agents: all.model_agents,
        ticks_sent: args.sessions as usize * args.ticks as usize,
        ticks_answered: all.answered.len(),
        errors: all.errors,
        reopened: all.reopened,
        off_boundary_ms: Percentiles::of(&pick(Some(false))),
        on_boundary_ms: Percentiles::of(&pick(Some(true))),
        all_ms: Percentiles::of(&pick(None)),
        elapsed_s: elapsed.as_secs_f64(),
        server_cpu_ms_per_tick: cpu.map(|c| c * 1e3 / all.answered.len().max(1) as f64),
        server_rss_mib: rss,
    };
    if args.json {
        outln!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    outln!(
        "{} x {} ticks at {} Hz ({}{}, {} model agents): {} of {} answered, {} errors, {} reopened, {:.1} s",
        report.sessions,
        report.ticks_per_session,
        report.hz,
        report.mode,
        if report.staggered { ", staggered" } else { "" },
        report.model_agents,
        report.ticks_answered,
        report.ticks_sent,
        report.errors,
        report.reopened,
        report.elapsed_s
    );
    for (what, p) in [
        ("off a token boundary", report.off_boundary_ms),
        ("on a token boundary", report.on_boundary_ms),
        ("every tick", report.all_ms),
    ] {
        outln!(
            "  {what:<22} n={:<7} p50 {:>8.2} ms  p90 {:>8.2} ms  p99 {:>8.2} ms",
            p.count,
            p.p50,
            p.p90,
            p.p99
        );
    }
    if let Some(ms) = report.server_cpu_ms_per_tick {
        outln!("  server CPU per tick   {ms:.2} ms");
    }
    if let Some(rss) = report.server_rss_mib {
        outln!(
            "  server RSS            {:.1} MiB before, {:.1} after the ticks, {:.1} {} s later",
            rss.before,
            rss.after_ticks,
            rss.settled,
            args.settle_s
        );
    }
    Ok(())
}

/// Seconds of one model token: the period of the sessions' decoding ticks.
const TOKEN_SECONDS: f64 = 0.5;

/// Waits for tick `tick`'s time at `hz` (none at 0).
async fn pace(started: Instant, tick: u32, hz: f64) {
    if hz > 0.0 {
        let due = started + Duration::from_secs_f64(f64::from(tick) / hz);
        tokio::time::sleep_until(due.into()).await;
    }
}

async fn session_loop(
    client: &Client,
    simulation: &Simulation,
    (seed, ticks, hz): (u64, u32, f64),
    abandon: bool,
) -> anyhow::Result<Ticks> {
    let mut session: Session = client.open_session(simulation.open_request(seed)).await?;
    let mut out = Ticks {
        model_agents: session.model_agent_ids().len(),
        ..Ticks::default()
    };
    let started = Instant::now();
    for pacing in 0..ticks {
        pace(started, pacing, hz).await;
        let sent = Instant::now();
        // The session's own next tick: one the server refused is sent again, not skipped.
        let tick = session.last_tick() + 1;
        match session.tick(simulation.driven(tick)).await {
            Ok(answer) => out.answered.push((answer.decoded, sent.elapsed())),
            Err(error) => {
                out.errors += 1;
                if !error.is_transient() {
                    return Err(error.into());
                }
            }
        }
    }
    out.reopened = session.reopened();
    if !abandon {
        session.close().await?;
    }
    Ok(out)
}

/// The loop without sessions: the whole window sent every tick, the model agents moved to
/// the first state of their one-token rollout.
async fn stateless_loop(
    client: &Client,
    simulation: &Simulation,
    seed: u64,
    ticks: u32,
    hz: f64,
) -> anyhow::Result<Ticks> {
    let mut window = simulation.scene.clone();
    let callers: Vec<i32> = simulation.drive.iter().map(|&(id, _)| id).collect();
    // The driven agents, the caller's first, as a session orders them.
    let model: Vec<usize> = (0..window.agents.len())
        .filter(|&a| window.agents[a].is_drivable() && !callers.contains(&window.agents[a].id))
        .collect();
    let own: Vec<usize> = callers
        .iter()
        .filter_map(|id| window.agents.iter().position(|a| a.id == *id))
        .collect();
    window.focal = own.iter().chain(&model).copied().collect();
    let map = window.map.to_proto();
    let mut out = Ticks {
        model_agents: model.len(),
        ..Ticks::default()
    };
    let started = Instant::now();
    for tick in 1..=ticks {
        pace(started, tick - 1, hz).await;
        let mut scene = observed_only(&window).to_proto();
        scene.map_source = Some(api::scene::MapSource::Map(map.clone()));
        scene.focal_agent_ids = model.iter().map(|&a| window.agents[a].id).collect();
        let request = api::RolloutRequest {
            scene: Some(scene),
            options: Some(api::RolloutOptions {
                rollouts: Some(1),
                horizon_tokens: Some(1),
                seed,
                temperature: None,
            }),
        };
        let sent = Instant::now();
        let result = match client.rollout(request).await {
            Ok(result) => result,
            Err(error) => {
                out.errors += 1;
                if !error.is_transient() {
                    return Err(error.into());
                }
                continue;
            }
        };
        out.answered.push((true, sent.elapsed()));
        let reported = simulation.driven(tick);
        let rolled = result
            .rollouts
            .first()
            .map(|r| &r.agents[..])
            .unwrap_or(&[]);
        let driven: Vec<AgentState> = window
            .focal_agents()
            .map(|agent| {
                let now = agent.current();
                let caller = reported.iter().find(|s| s.agent_id == agent.id);
                let model = rolled
                    .iter()
                    .find(|r| r.agent_id == agent.id)
                    .and_then(|r| r.states.first());
                match (caller, model) {
                    (Some(s), _) => moved_to(now, s.x, s.y, s.heading),
                    (None, Some(s)) => moved_to(now, s.x, s.y, s.heading),
                    (None, None) => *now,
                }
            })
            .collect();
        slide_window(&mut window, &driven);
    }
    Ok(out)
}

/// The unit of `/proc`'s CPU times: the kernel's user-space ABI fixes it at 100 per second on
/// the architectures Linux runs this on, whatever the kernel's own tick rate.
const USER_HZ: f64 = 100.0;

/// `/proc/PID/{file}` of the server.
fn proc_file(pid: u32, file: &str) -> anyhow::Result<(PathBuf, String)> {
    let path = PathBuf::from(format!("/proc/{pid}/{file}"));
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("--server-pid {pid}: reading {}", path.display()))?;
    Ok((path, text))
}

/// The resident memory of process `pid`, MiB, from `VmRSS` in `/proc/PID/status`.
fn resident_mib(pid: u32) -> anyhow::Result<f64> {
    let (path, status) = proc_file(pid, "status")?;
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmRSS:"))
        .and_then(|rest| {
            rest.trim()
                .trim_end_matches("kB")
                .trim()
                .parse::<f64>()
                .ok()
        })
        .map(|kib| kib / 1024.0)
        .with_context(|| format!("{}: no VmRSS line", path.display()))
}

/// The CPU seconds (user and system) process `pid` has used, from `/proc/PID/stat`.
fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let (path, stat) = proc_file(pid, "stat")?;
    // The command name (field 2) may hold spaces: fields are counted after its closing ')'.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest.split_whitespace().collect())
        .unwrap_or_default();
    let ticks = |i: usize| -> anyhow::Result<f64> {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .with_context(|| format!("{}: no CPU time field", path.display()))
    };
    // utime and stime: fields 14 and 15, the 12th and 13th after the name.
    Ok((ticks(11)? + ticks(12)?) / USER_HZ)
}
