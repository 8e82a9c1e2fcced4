//! `flatland bridge`, `flatland goal` and `flatland demo`: the rig side.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Args;
use flatland_bridge::{BridgeConfig, LoopReport, SimConfig, SimRig, UdpRig, UdpRigConfig};
use flatland_core::DiskState;
use flatland_proto::{self as pb, BatterState, RigGoal, RigMode, RigStatus};
use flatland_server::ServerConfig;
use prost::Message;
use serde::{Deserialize, Serialize};

use flatland_figures::record::Line;

use crate::Failure;
use crate::zargs::{Role, ZenohArgs, loopback};

/// Run a rig's bridge until Ctrl-C or SIGTERM.
#[derive(Debug, Args)]
pub struct BridgeArgs {
    /// Drive the simulated rig.
    #[arg(long, conflicts_with = "udp")]
    pub sim: bool,
    /// Drive a real rig through its vision and motor-driver processes over
    /// UDP (addresses in the [udp] table of --rig-config).
    #[arg(long)]
    pub udp: bool,
    /// TOML with optional [bridge], [sim] and [udp] tables.
    #[arg(long)]
    pub rig_config: Option<String>,
    /// The rig's name (overrides the file).
    #[arg(long)]
    pub rig: Option<String>,
    /// Simulated disk's start state x,y,phi,xd,yd,phid.
    #[arg(long, allow_hyphen_values = true)]
    pub state: Option<String>,
    /// Seed of the simulated rig.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The batter's pose on the table, "X,Y,FACING" (cm, cm, +1 or -1):
    /// camera frames are in the table's frame (overrides the file's
    /// [bridge] pose; the simulated rig's batter is put there too).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: Option<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// A pose from "X,Y,FACING".
fn pose_arg(s: &str, flag: &str) -> Result<flatland_core::table::TablePose, Failure> {
    let v = crate::args::numbers(s, flag).map_err(Failure::input)?;
    let [x, y, f] = v[..] else {
        return Err(Failure::Input(format!("{flag} takes X,Y,FACING")));
    };
    flatland_core::table::TablePose::new(x, y, f)
        .map_err(|e| Failure::Input(format!("{flag}: {e}")))
}

/// The bridge's config file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeFile {
    /// The bridge.
    #[serde(default)]
    pub bridge: BridgeConfig,
    /// The simulated rig.
    #[serde(default)]
    pub sim: SimConfig,
    /// The real rig's sockets.
    #[serde(default)]
    pub udp: UdpRigConfig,
}

/// Run `flatland bridge`.
pub fn run_bridge(a: &BridgeArgs) -> Result<(), Failure> {
    if !a.sim && !a.udp {
        return Err(Failure::Input("say --sim or --udp".into()));
    }
    let mut file: BridgeFile = crate::serve::load_toml(a.rig_config.as_deref())?;
    if let Some(r) = &a.rig {
        file.bridge.rig = r.clone();
    }
    if let Some(s) = &a.state {
        file.sim.initial = crate::args::state(s, "--state")
            .map_err(Failure::input)?
            .to_array();
    }
    if let Some(seed) = a.seed {
        file.sim.seed = seed;
    }
    if let Some(p) = &a.pose {
        file.bridge.pose = pose_arg(p, "--pose")?;
        file.sim.pose = file.bridge.pose;
    }
    file.bridge.validate().map_err(Failure::Input)?;
    let zc = a
        .zenoh
        .to_config(Role::Connect)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    let rt = crate::runtime()?;
    rt.block_on(async move {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        let report = if a.sim {
            let rig = SimRig::new(file.sim).map_err(Failure::input)?;
            flatland_bridge::run(
                session.clone(),
                file.bridge,
                rig,
                crate::serve::shutdown_signal(),
            )
            .await
        } else {
            let rig = UdpRig::bind(file.udp).map_err(|e| Failure::Other(e.into()))?;
            flatland_bridge::run(
                session.clone(),
                file.bridge,
                rig,
                crate::serve::shutdown_signal(),
            )
            .await
        }
        .map_err(|e| Failure::Other(e.into()))?;
        print_report(&report);
        let _ = session.close().await;
        Ok(())
    })
}

fn print_report(r: &LoopReport) {
    println!(
        "loop: {} ticks, jitter p50 {:.0} us p99 {:.0} us max {:.0} us; estimate -> plan arrival p50 {:.0} us p99 {:.0} us; estimate -> applied plan p50 {:.2} ms p99 {:.2} ms; plans applied {} refused {}; estimates {}; bad messages {}; dropped outgoing {}",
        r.ticks,
        r.tick_jitter_us.p50,
        r.tick_jitter_us.p99,
        r.tick_jitter_us.max,
        r.estimate_to_plan_arrival_us.p50,
        r.estimate_to_plan_arrival_us.p99,
        r.estimate_to_plan_ms.p50,
        r.estimate_to_plan_ms.p99,
        r.plans_applied,
        r.plans_refused,
        r.estimates,
        r.bad_messages,
        r.dropped_outgoing
    );
}

/// Set a rig's goal.
#[derive(Debug, Args)]
pub struct GoalArgs {
    /// The rig.
    #[arg(long, default_value = "sim")]
    pub rig: String,
    /// juggle, reach, rally or stop.
    #[arg(value_name = "MODE")]
    pub rig_mode: String,
    /// juggle: apex x,y; reach: x,y,phi,xd,yd,phid; rally: the rig's
    /// reception point x,y in its own frame.
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// rally: the partner rig's name.
    #[arg(long)]
    pub partner: Option<String>,
    /// rally: the partner's pose on the table, "X,Y,FACING".
    #[arg(long, allow_hyphen_values = true)]
    pub partner_pose: Option<String>,
    /// rally: where passes should peak, "X,Y" on the table (the partner's
    /// reception point).
    #[arg(long, allow_hyphen_values = true)]
    pub pass_to: Option<String>,
    /// Six weights (default: the mode's).
    #[arg(long)]
    pub weights: Option<String>,
    /// Key prefix.
    #[arg(long, default_value = "flatland")]
    pub prefix: String,
    /// Wait this long, s, for the rig's status to show the goal taken;
    /// 0: send and do not wait.
    #[arg(long, default_value_t = 2.0)]
    pub wait: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The goal message for a mode and numbers (`flatland_proto::rig::
/// goal_from_numbers`, and RALLY's mode here: its own fields come from
/// `rally_fields`).
pub fn goal_message(
    mode: &str,
    goal: Option<&str>,
    weights: Option<&str>,
    sequence: u64,
) -> Result<RigGoal, Failure> {
    let z = match goal {
        Some(g) => crate::args::numbers(g, "--goal").map_err(Failure::input)?,
        None => vec![],
    };
    let weights = match weights {
        Some(w) => crate::args::numbers(w, "--weights").map_err(Failure::input)?,
        None => vec![],
    };
    if mode == "rally" {
        let [x, y, ..] = z[..] else {
            return Err(Failure::Input("--goal needs 2 numbers for rally".into()));
        };
        return Ok(RigGoal {
            sequence,
            mode: RigMode::Rally as i32,
            goal: Some(pb::state_to_wire(&DiskState::from_array([
                x, y, 0.0, 0.0, 0.0, 0.0,
            ]))),
            weights,
            ..RigGoal::default()
        });
    }
    flatland_proto::rig::goal_from_numbers(mode, &z, &weights, sequence)
        .map_err(|e| Failure::Input(format!("--goal: {}", e.message)))
}

/// A rally goal's partner, its pose and the pass's place, from the flags.
fn rally_fields(a: &GoalArgs, mut m: RigGoal) -> Result<RigGoal, Failure> {
    if m.mode == RigMode::Rally as i32 {
        let need = |v: &Option<String>, flag: &str| {
            v.clone()
                .ok_or_else(|| Failure::Input(format!("rally needs {flag}")))
        };
        m.partner = need(&a.partner, "--partner")?;
        let pose = pose_arg(&need(&a.partner_pose, "--partner-pose")?, "--partner-pose")?;
        m.partner_pose = Some(flatland_proto::rig::pose_to_wire(&pose));
        let to = crate::args::numbers(&need(&a.pass_to, "--pass-to")?, "--pass-to")
            .map_err(Failure::input)?;
        let [x, y] = to[..] else {
            return Err(Failure::Input("--pass-to takes X,Y".into()));
        };
        m.pass_to = Some(pb::TablePlace { x, y });
    } else if a.partner.is_some() || a.partner_pose.is_some() || a.pass_to.is_some() {
        return Err(Failure::Input(
            "--partner, --partner-pose and --pass-to are for rally".into(),
        ));
    }
    flatland_proto::rig::validate_goal(&m).map_err(|e| Failure::Input(e.message))?;
    Ok(m)
}

/// Run `flatland goal`.
pub fn run_goal(a: &GoalArgs) -> Result<(), Failure> {
    let seq = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_millis() as u64);
    let msg = rally_fields(
        a,
        goal_message(&a.rig_mode, a.goal.as_deref(), a.weights.as_deref(), seq)?,
    )?;
    let zc = a
        .zenoh
        .to_config(Role::Connect)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    if !(a.wait.is_finite() && (0.0..=60.0).contains(&a.wait)) {
        return Err(Failure::Input("--wait must be 0..=60 s".into()));
    }
    let key = format!("{}/rig/{}/goal", a.prefix, a.rig);
    let status_key = format!("{}/rig/{}/status", a.prefix, a.rig);
    let rt = crate::runtime()?;
    rt.block_on(async move {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        // The bridge reports the sequence of the goal it holds in every
        // status (50 Hz): that is the acknowledgement.
        let (tx, mut rx) = tokio::sync::mpsc::channel::<RigStatus>(64);
        let sub = session
            .declare_subscriber(&status_key)
            .callback(move |sample| {
                if let Ok(st) = RigStatus::decode(&*sample.payload().to_bytes()) {
                    let _ = tx.try_send(st);
                }
            })
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("subscribe {status_key}: {e}")))?;
        let wait = Duration::from_secs_f64(a.wait);
        let end = tokio::time::Instant::now() + wait;
        let mut sent_at = tokio::time::Instant::now();
        let mut acked = None;
        let mut heard = false;
        session
            .put(&key, msg.encode_to_vec())
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("put {key}: {e}")))?;
        while a.wait > 0.0 && acked.is_none() {
            let Ok(Some(st)) = tokio::time::timeout_at(end, rx.recv()).await else {
                break;
            };
            heard = true;
            if st.goal_sequence == seq {
                acked = Some(st);
            } else if sent_at.elapsed() > Duration::from_millis(250) {
                // The bridge may have come up after the first put.
                sent_at = tokio::time::Instant::now();
                let _ = session.put(&key, msg.encode_to_vec()).await;
            }
        }
        if a.wait == 0.0 {
            // Give the put time to leave before the session closes.
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let _ = sub.undeclare().await;
        let _ = session.close().await;
        match (a.wait == 0.0, acked, heard) {
            (true, _, _) => {
                println!("goal {} sent to {key}", a.rig_mode);
                Ok(())
            }
            (false, Some(st), _) => {
                let phase = BatterState::try_from(st.batter)
                    .map_or("?".into(), |b| b.as_str_name().to_string());
                println!(
                    "goal {} taken by rig {} (batter {phase}, bats {})",
                    a.rig_mode, a.rig, st.bats
                );
                Ok(())
            }
            (false, None, true) => Err(Failure::Other(anyhow::anyhow!(
                "rig {} is running but did not take goal {seq} within {} s: access control denies this node goals for it",
                a.rig,
                a.wait
            ))),
            (false, None, false) => Err(Failure::Other(anyhow::anyhow!(
                "no status from rig {} within {} s: its bridge is not running, or access control denies this node its status (the goal may not have been taken)",
                a.rig,
                a.wait
            ))),
        }
    })
}

/// The planner and a simulated bridge in one process over zenoh: a drop,
/// a juggle, then the paper's Figure 9 goal.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Juggle this many bats before reaching.
    #[arg(long, default_value_t = 12)]
    pub juggle_bats: usize,
    /// Give up the reach after this many seconds (REACH plans a new
    /// three-bat after each one that missed).
    #[arg(long, default_value_t = 30.0)]
    pub reach_seconds: f64,
    /// Seed of the simulated rig (noise, drop-outs).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds in all.
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Record the run into this file: MCAP when it ends in `.mcap` (the
    /// rig's traffic with its protobuf schemas, as `flatland record` writes
    /// it, and the simulator's truth on sim/<rig>/{truth,bat,apex}), else
    /// JSON lines (docs/record.md); `flatland plot FILE` draws either.
    #[arg(long)]
    pub record: Option<String>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Two rigs on one table pass the disk to each other instead (each
    /// bridge on its own zenoh session, every plan from the planner).
    #[arg(long)]
    pub rally: bool,
    /// Rally: stop after this many passes.
    #[arg(long, default_value_t = 20)]
    pub passes: usize,
    /// Rally: the second pivot's distance from the first along x, cm (it
    /// faces the first).
    #[arg(long, default_value_t = 150.0)]
    pub spacing: f64,
    /// Rally: each rig's reception point in its own frame, "X,Y" cm.
    #[arg(long, default_value = "55,35")]
    pub reception: String,
    /// Rally: draw the run into this directory as
    /// rally-<spacing>cm-seed<N>.png and .svg.
    #[arg(long)]
    pub figure: Option<String>,
}

impl DemoArgs {
    /// The demo as a command would run it (no rally, no record): `juggle_bats`
    /// bats, then the reach for up to 30 s (none when `juggle_bats` is
    /// `usize::MAX`), `seconds` in all.
    fn juggle_and_reach(seed: u64, juggle_bats: usize, seconds: f64, json: bool) -> Self {
        Self {
            juggle_bats,
            reach_seconds: if juggle_bats == usize::MAX { 0.0 } else { 30.0 },
            seed,
            seconds,
            record: None,
            json,
            rally: false,
            passes: 0,
            spacing: 150.0,
            reception: String::new(),
            figure: None,
        }
    }
}

/// `flatland bench loop`: the demo's juggle for `seconds`, quietly, and the
/// bridge loop's timing.
pub fn bench_loop(seconds: f64, json: bool) -> Result<(), Failure> {
    let a = DemoArgs::juggle_and_reach(1, usize::MAX, seconds, json);
    let rt = crate::runtime()?;
    let s = rt.block_on(demo(&a, false)).map_err(Failure::Other)?;
    if json {
        crate::print_json(&s.loop_report)?;
    } else {
        println!(
            "juggle for {seconds} s, planner and simulated bridge over zenoh on loopback, {} bats",
            s.bats
        );
        print_report(&s.loop_report);
    }
    Ok(())
}

/// One run of `bench demo`.
#[derive(Debug, Serialize)]
pub struct DemoRun {
    /// The seed.
    pub seed: u64,
    /// The largest of the last five juggle apex errors, cm.
    pub juggle_worst_last5_cm: f64,
    /// The reach met.
    pub reached: bool,
    /// When, s after the reach goal.
    pub reach_time_s: Option<f64>,
    /// Why the disk was lost, if it was.
    pub lost: Option<String>,
    /// Plans refused by the bridge, by kind.
    pub refusals: std::collections::BTreeMap<String, u64>,
}

/// `flatland bench demo`: the demo `runs` times (seeds 1..=runs, one after
/// another), its outcome as a distribution: a line per run, then the
/// totals (with `--json`, one object per run and the totals last).
pub fn bench_demo(runs: u64, json: bool) -> Result<(), Failure> {
    if runs == 0 {
        return Err(Failure::Input("--runs must be >= 1".into()));
    }
    let rt = crate::runtime()?;
    let mut all = Vec::new();
    for seed in 1..=runs {
        let a = DemoArgs::juggle_and_reach(seed, 12, 120.0, json);
        let s = rt.block_on(demo(&a, false)).map_err(Failure::Other)?;
        let run = DemoRun {
            seed,
            juggle_worst_last5_cm: s.juggle_last_apexes_cm.iter().copied().fold(0.0, f64::max),
            reached: s.reached,
            reach_time_s: s.reach_time_s,
            lost: s.lost.clone(),
            refusals: s.loop_report.refusals.clone(),
        };
        if json {
            crate::print_json(&run)?;
        } else {
            println!(
                "seed {seed:3}: juggle worst of last 5 {:.2} cm; reach {}{}; refused {:?}",
                run.juggle_worst_last5_cm,
                if run.reached { "met" } else { "not met" },
                match (&run.reach_time_s, &run.lost) {
                    (_, Some(w)) => format!("; disk lost: {w}"),
                    (Some(t), None) => format!(" after {t:.2} s"),
                    (None, None) => String::new(),
                },
                run.refusals
            );
        }
        all.push(run);
    }
    let n = all.len();
    let met = all.iter().filter(|r| r.reached).count();
    let lost: Vec<String> = all
        .iter()
        .filter_map(|r| r.lost.as_ref().map(|w| format!("seed {}: {w}", r.seed)))
        .collect();
    let mut times: Vec<f64> = all.iter().filter_map(|r| r.reach_time_s).collect();
    times.sort_by(f64::total_cmp);
    let mut juggle: Vec<f64> = all.iter().map(|r| r.juggle_worst_last5_cm).collect();
    juggle.sort_by(f64::total_cmp);
    let mut refusals = std::collections::BTreeMap::<String, u64>::new();
    for r in &all {
        for (k, v) in &r.refusals {
            *refusals.entry(k.clone()).or_default() += v;
        }
    }
    let q = |v: &[f64], f: f64| v.get(((v.len().max(1) - 1) as f64 * f) as usize).copied();
    let totals = serde_json::json!({
        "runs": n,
        "reached": met,
        "lost": lost,
        "reach_time_s": {"p50": q(&times, 0.5), "max": times.last()},
        "juggle_worst_last5_cm": {"p50": q(&juggle, 0.5), "max": juggle.last()},
        "refusals": refusals,
    });
    if json {
        crate::print_json(&totals)?;
    } else {
        println!(
            "{n} runs: reach met in {met}; disks lost {}{}; reach time p50 {:.2} s max {:.2} s; juggle worst-of-last-5 p50 {:.2} cm max {:.2} cm; plans refused {refusals:?}",
            lost.len(),
            if lost.is_empty() {
                String::new()
            } else {
                format!(" ({})", lost.join("; "))
            },
            q(&times, 0.5).unwrap_or(f64::NAN),
            times.last().copied().unwrap_or(f64::NAN),
            q(&juggle, 0.5).unwrap_or(f64::NAN),
            juggle.last().copied().unwrap_or(f64::NAN),
        );
    }
    Ok(())
}

/// What the demo measured.
#[derive(Debug, Serialize)]
pub struct DemoSummary {
    /// Bats the simulator saw.
    pub bats: usize,
    /// Distance of the last five juggle apexes from (35, 35), cm.
    pub juggle_last_apexes_cm: Vec<f64>,
    /// Closest approach to the reach goal: position cm, velocity cm/s,
    /// phi rad, phid rad/s.
    pub reach_closest: Option<[f64; 4]>,
    /// Whether the reach met (1 cm, 2 cm/s, 0.1 rad, 0.5 rad/s).
    pub reached: bool,
    /// Table time from the reach goal to meeting it, s.
    pub reach_time_s: Option<f64>,
    /// Why the disk was lost, if it was.
    pub lost: Option<String>,
    /// Largest torque and speed against their limits.
    pub max_torque_nm: f64,
    /// N m.
    pub torque_limit_nm: f64,
    /// rad/s.
    pub max_speed: f64,
    /// rad/s.
    pub speed_limit: f64,
    /// The bridge loop's figures.
    pub loop_report: LoopReport,
}

/// Reach tolerance: position cm, velocity cm/s, phi rad, phid rad/s.
pub const REACH_TOLERANCE: [f64; 4] = [1.0, 2.0, 0.1, 0.5];

/// Run `flatland demo`.
pub fn run_demo(a: &DemoArgs) -> Result<(), Failure> {
    if a.rally {
        return run_rally(a);
    }
    let rt = crate::runtime()?;
    let s = rt.block_on(demo(a, !a.json)).map_err(Failure::Other)?;
    if a.json {
        crate::print_json(&s)?;
    } else {
        println!(
            "summary: {} bats; juggle apex errors {:.2?} cm; reach closest {} ({}); max torque {:.2}/{:.1} N m, max speed {:.2}/{:.1} rad/s{}",
            s.bats,
            s.juggle_last_apexes_cm,
            s.reach_closest.map_or("-".into(), |e| format!(
                "{:.2} cm, {:.2} cm/s, {:.3} rad, {:.2} rad/s",
                e[0], e[1], e[2], e[3]
            )),
            if s.reached { "reached" } else { "not reached" },
            s.max_torque_nm,
            s.torque_limit_nm,
            s.max_speed,
            s.speed_limit,
            s.lost
                .as_ref()
                .map_or(String::new(), |w| format!("; disk lost: {w}"))
        );
        print_report(&s.loop_report);
    }
    Ok(())
}

/// The rally scenario a `demo --rally` command line asks for.
pub fn rally_scenario(a: &DemoArgs) -> Result<flatland_bridge::RallyScenario, Failure> {
    let r = crate::args::numbers(&a.reception, "--reception").map_err(Failure::input)?;
    let [x, y] = r[..] else {
        return Err(Failure::Input("--reception takes X,Y".into()));
    };
    if !(a.spacing.is_finite() && a.spacing > 0.0) {
        return Err(Failure::Input("--spacing must be > 0 cm".into()));
    }
    if a.passes == 0 {
        return Err(Failure::Input("--passes must be >= 1".into()));
    }
    let mut sc = flatland_bridge::RallyScenario {
        passes: a.passes,
        seed: a.seed,
        reception: [[x, y]; 2],
        max_time: a.seconds,
        ..flatland_bridge::RallyScenario::default()
    };
    sc.poses[1].x = a.spacing;
    Ok(sc)
}

/// What `demo --rally --json` prints last.
#[derive(Debug, Serialize)]
pub struct RallySummary {
    /// Passes completed.
    pub passes: usize,
    /// Disks lost.
    pub drops: usize,
    /// Each pass's apex error at the receiver, cm.
    pub apex_errors_cm: Vec<f64>,
    /// Bats by the batter that did not own the disk.
    pub wrong_batter_hits: usize,
    /// Bats per rig.
    pub bats: [usize; 2],
    /// Why the disk was lost.
    pub lost: Option<String>,
    /// Pivot distance, cm.
    pub spacing: f64,
    /// Each rig's reception point in its own frame, cm.
    pub reception: [f64; 2],
    /// Largest torque and speed of either motor against their limits.
    pub max_torque_nm: f64,
    /// N m.
    pub torque_limit_nm: f64,
    /// rad/s.
    pub max_speed: f64,
    /// rad/s.
    pub speed_limit: f64,
    /// Table time, s.
    pub time: f64,
}

/// Run `flatland demo --rally`: a line per pass, then a summary.
fn run_rally(a: &DemoArgs) -> Result<(), Failure> {
    let sc = rally_scenario(a)?;
    let rt = crate::runtime()?;
    let run = rt.block_on(rally_demo(&sc, true)).map_err(Failure::Other)?;
    let errs = &run.apex_errors_cm;
    let summary = RallySummary {
        passes: run.passes.len(),
        drops: run.drops,
        apex_errors_cm: errs.clone(),
        wrong_batter_hits: run.wrong_batter_hits,
        bats: run.bats,
        lost: run.lost.clone(),
        spacing: a.spacing,
        reception: sc.reception[0],
        max_torque_nm: run.max_torque_nm,
        torque_limit_nm: run.torque_limit_nm,
        max_speed: run.max_speed,
        speed_limit: run.speed_limit,
        time: run.time,
    };
    if let Some(dir) = &a.figure {
        let name = format!("rally-{}cm-seed{}", a.spacing, a.seed);
        let files = flatland_figures::rally::write(
            std::path::Path::new(dir),
            &name,
            &rally_figure(&sc, &run),
        )
        .map_err(|e| Failure::Other(e.into()))?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    if a.json {
        crate::print_json(&summary)?;
    } else {
        let mut sorted: Vec<f64> = errs.iter().copied().filter(|e| e.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        let p50 = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "summary: {} passes, {} drops{}, {} wrong-batter hits, bats {:?}, apex error at the receiver p50 {:.2} cm max {:.2} cm; max torque {:.2}/{:.1} N m, max speed {:.2}/{:.1} rad/s",
            summary.passes,
            summary.drops,
            run.lost
                .as_ref()
                .map_or(String::new(), |w| format!(" ({w})")),
            summary.wrong_batter_hits,
            run.bats,
            p50,
            sorted.last().copied().unwrap_or(f64::NAN),
            run.max_torque_nm,
            run.torque_limit_nm,
            run.max_speed,
            run.speed_limit,
        );
    }
    Ok(())
}

/// The figure's data for a rally run.
pub fn rally_figure(
    sc: &flatland_bridge::RallyScenario,
    run: &flatland_bridge::RallyRun,
) -> flatland_figures::rally::RallyFigure {
    use flatland_figures::rally::{RallyBat, RallyFigure, RallyPass};
    let cfg = sc.table();
    let params = cfg
        .params
        .validate()
        .unwrap_or_else(|_| flatland_core::Params::paper());
    RallyFigure {
        title: format!(
            "Rally, pivots {} cm apart, seed {}: {} passes, {} drops (true path and both batters at each bat, table frame)",
            sc.poses[1].x - sc.poses[0].x,
            sc.seed,
            run.passes.len(),
            run.drops
        ),
        poses: run.poses,
        batter_length: cfg.motor.length,
        disk_radius: params.radius(),
        reception: [sc.reception_on_table(0), sc.reception_on_table(1)],
        path: run
            .log
            .samples
            .iter()
            .filter_map(|s| s.disk.map(|z| (z.x, z.y)))
            .collect(),
        bats: run
            .log
            .impacts
            .iter()
            .map(|i| RallyBat {
                batter: i.batter,
                theta: i.theta,
                disk: (i.pre.x, i.pre.y),
            })
            .collect(),
        passes: run
            .passes
            .iter()
            .map(|p| RallyPass {
                to: p.to,
                apex: (p.apex[0], p.apex[1]),
                error_cm: p.error_cm,
            })
            .collect(),
    }
}

/// The rally on an in-process planner, both bridges on sessions of their
/// own; a line per pass when `talk`.
pub async fn rally_demo(
    sc: &flatland_bridge::RallyScenario,
    talk: bool,
) -> anyhow::Result<flatland_bridge::RallyRun> {
    let local = LocalPlanner::start().await?;
    let second = local.connect().await?;
    let sessions = [local.robot_session.clone(), second.clone()];
    if talk {
        let (x, y) = sc.reception_on_table(1);
        println!(
            "rally: {} at ({}, {}) facing {:+}, {} at ({}, {}) facing {:+}; reception points ({:.0}, {:.0}) and ({x:.0}, {y:.0}) cm on the table",
            sc.rigs[0],
            sc.poses[0].x,
            sc.poses[0].y,
            sc.poses[0].facing,
            sc.rigs[1],
            sc.poses[1].x,
            sc.poses[1].y,
            sc.poses[1].facing,
            sc.reception_on_table(0).0,
            sc.reception_on_table(0).1,
        );
    }
    let rigs = sc.rigs.clone();
    let run = flatland_bridge::rally(sessions.clone(), sessions, sc, |p| {
        if talk {
            println!(
                "pass {:2}  t {:6.2} s  {} -> {}  apex ({:6.2}, {:6.2}) cm  {:5.2} cm from the reception point",
                p.pass, p.time, rigs[p.from], rigs[p.to], p.apex[0], p.apex[1], p.error_cm
            );
        }
    })
    .await;
    let _ = second.close().await;
    local.stop().await?;
    Ok(run?)
}

/// The demo itself; prints progress when `talk`.
/// A planner in this process on a free loopback port, and a second session
/// connected to it: what `demo` and `hop` run their robot on.
pub struct LocalPlanner {
    /// The planner's session.
    pub planner_session: zenoh::Session,
    /// The robot's session.
    pub robot_session: zenoh::Session,
    port: u16,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), flatland_server::ServerError>>,
}

impl LocalPlanner {
    /// Start one (one worker: the machine is shared with the robot's loop).
    pub async fn start() -> anyhow::Result<Self> {
        let port = std::net::TcpListener::bind("127.0.0.1:0")?
            .local_addr()?
            .port();
        let planner_session = zenoh::open(loopback(Some(port), None)?)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let robot_session = zenoh::open(loopback(None, Some(port))?)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let (stop, server_rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(flatland_server::run(
            planner_session.clone(),
            ServerConfig {
                workers: 1,
                ..ServerConfig::default()
            },
            async {
                let _ = server_rx.await;
            },
        ));
        Ok(Self {
            planner_session,
            robot_session,
            port,
            stop,
            task,
        })
    }

    /// Another session connected to the planner (the caller closes it).
    pub async fn connect(&self) -> anyhow::Result<zenoh::Session> {
        zenoh::open(loopback(None, Some(self.port))?)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// Stop the planner and close both sessions.
    pub async fn stop(self) -> anyhow::Result<()> {
        let _ = self.stop.send(());
        self.task.await??;
        let _ = self.robot_session.close().await;
        let _ = self.planner_session.close().await;
        Ok(())
    }
}

pub async fn demo(a: &DemoArgs, talk: bool) -> anyhow::Result<DemoSummary> {
    let local = LocalPlanner::start().await?;
    let (planner_session, bridge_session) =
        (local.planner_session.clone(), local.robot_session.clone());
    let sim = SimConfig {
        seed: a.seed,
        initial: [15.0, 60.0, 0.0, 0.0, 0.0, 0.0],
        ..SimConfig::default()
    };
    let (torque_limit, speed_limit) = (sim.motor.torque_max, sim.motor.speed_max);
    let rig = SimRig::new(sim)?;
    // The simulated clock reads 0 now (the MCAP truth's log times).
    let clock_zero = flatland_client::record::now_ns();
    let log = rig.log();
    let cfg = BridgeConfig::default();
    let goal_key = cfg.key("goal");
    let status: Arc<Mutex<Option<RigStatus>>> = Arc::default();
    let st = Arc::clone(&status);
    let _status_sub = planner_session
        .declare_subscriber(cfg.key("status"))
        .callback(move |s| {
            if let Ok(m) = flatland_proto::decode::<RigStatus>(&s.payload().to_bytes()) {
                if let Ok(mut l) = st.lock() {
                    *l = Some(m);
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let recorded: Arc<Mutex<Vec<Line>>> = Arc::default();
    let mut _recorders = Vec::new();
    let (stop_mcap, mcap_rx) = tokio::sync::oneshot::channel::<()>();
    let mut mcap = None;
    match &a.record {
        Some(path) if path.ends_with(".mcap") => {
            let file = flatland_client::record::McapFile::create(std::path::Path::new(path))?;
            let opts = flatland_client::record::RecordOptions {
                keys: vec![format!("{}/rig/{}/**", cfg.prefix, cfg.rig)],
                ..Default::default()
            };
            let s = planner_session.clone();
            mcap = Some(tokio::spawn(async move {
                flatland_client::record::record_into(
                    &s,
                    file,
                    &opts,
                    async {
                        let _ = mcap_rx.await;
                    },
                    |_| {},
                )
                .await
            }));
        }
        Some(_) => {
            _recorders =
                crate::recording::line_subscribers(&planner_session, &cfg, &recorded).await?;
        }
        None => {}
    }
    let (stop_bridge, bridge_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = tokio::spawn(flatland_bridge::run(
        bridge_session.clone(),
        cfg,
        rig,
        async {
            let _ = bridge_rx.await;
        },
    ));
    // The bridge subscribes before it runs; give the sessions a moment to meet.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let put = |m: RigGoal| {
        let (s, k) = (planner_session.clone(), goal_key.clone());
        async move {
            s.put(k, m.encode_to_vec())
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))
        }
    };
    let juggle =
        goal_message("juggle", Some("35,35"), None, 1).map_err(|_| anyhow::anyhow!("goal"))?;
    put(juggle).await?;
    let goal_line = |mode: &str, g: [f64; 6]| {
        let t = log.lock().map_or(0.0, |l| l.time);
        if let Ok(mut r) = recorded.lock() {
            r.push(Line::Goal {
                t,
                mode: mode.into(),
                goal: g,
            });
        }
    };
    goal_line("juggle", [35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
    if talk {
        println!("juggle: disk dropped from rest at (15, 60) cm, apex goal (35, 35) cm");
    }
    let fig9 = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
    let mut printed = 0;
    let mut reach_from: Option<f64> = None;
    let mut checked_to = 0.0;
    let mut met_at: Option<f64> = None;
    let started = tokio::time::Instant::now();
    loop {
        tokio::time::sleep(Duration::from_millis(20)).await;
        // Read what this tick needs under the lock; the log grows all run,
        // so it is not copied, and the reach check covers only the samples
        // since the last one.
        let (new_apexes, bats, apexes, lost, now, reached) = {
            let l = log
                .lock()
                .map_err(|_| anyhow::anyhow!("sim log poisoned"))?;
            let reached = reach_from.is_some_and(|t0| {
                l.closest_to(&fig9, t0.max(checked_to), REACH_TOLERANCE)
                    .is_some_and(|e| (0..4).all(|i| e[i] <= REACH_TOLERANCE[i]))
            });
            checked_to = l.time;
            (
                l.apexes[printed.min(l.apexes.len())..].to_vec(),
                l.impacts.len(),
                l.apexes.len(),
                l.lost_at.is_some(),
                l.time,
                reached,
            )
        };
        let s = status
            .lock()
            .map_err(|_| anyhow::anyhow!("status poisoned"))?
            .clone();
        for (t, z) in new_apexes {
            printed += 1;

            if talk {
                let (impact_err, track, faults) =
                    s.as_ref().map_or((0.0, 0.0, String::new()), |s| {
                        (s.last_impact_error, s.tracking_error, s.faults.join("; "))
                    });
                let phase = if reach_from.is_some() {
                    "reach "
                } else {
                    "juggle"
                };
                let full = (z.phi - fig9.phi, z.phid - fig9.phid);
                println!(
                    "{phase} t {t:6.2} s  bat {:2}  apex ({:6.2}, {:6.2}) cm  {:5.2} cm from (35, 35)  phi {:+.2} phid {:+.2} rad/s  impact error {:.2} mrad  tracking {:.2} mrad{}",
                    bats,
                    z.x,
                    z.y,
                    (z.x - 35.0).hypot(z.y - 35.0),
                    flatland_core::wrap_angle(full.0),
                    z.phid,
                    impact_err * 1e3,
                    track * 1e3,
                    if faults.is_empty() {
                        String::new()
                    } else {
                        format!("  [{faults}]")
                    }
                );
            }
        }
        if lost {
            break;
        }
        match reach_from {
            None if apexes >= a.juggle_bats => {
                let reach = goal_message("reach", Some("35,35,0,0,0,2"), None, 2)
                    .map_err(|_| anyhow::anyhow!("goal"))?;
                put(reach).await?;
                goal_line("reach", fig9.to_array());
                reach_from = Some(now);
                if talk {
                    println!("reach: three-bat to the Figure 9 goal (35, 35, 0, 0, 0, 2)");
                }
            }
            Some(t0) => {
                if reached && met_at.is_none() {
                    met_at = Some(now);
                    if talk {
                        println!("reach: goal met at t {now:.2} s");
                    }
                }
                // Run on half a second past the goal, to its apex.
                if met_at.is_some_and(|m| now > m + 0.5) || now - t0 > a.reach_seconds {
                    break;
                }
            }
            None => {}
        }
        if started.elapsed().as_secs_f64() > a.seconds {
            break;
        }
    }
    let _ = stop_bridge.send(());
    let report = bridge.await??;
    let l = log
        .lock()
        .map_err(|_| anyhow::anyhow!("sim log poisoned"))?
        .clone();
    let _ = stop_mcap.send(());
    if let Some(task) = mcap {
        let mut file = task.await??;
        crate::recording::write_truth(&mut file, "sim", &l, clock_zero)?;
        let s = file.finish()?;
        if talk {
            println!(
                "recorded {} messages on {} channels to {} ({} bytes)",
                s.messages,
                s.channels.len(),
                s.path,
                s.file_bytes
            );
        }
    } else if let Some(path) = &a.record {
        crate::recording::write_lines(path, &recorded, &l, talk)?;
    }
    let juggle_n = reach_from.map_or(l.apexes.len(), |_| a.juggle_bats.min(l.apexes.len()));
    let errs = l.apex_errors(35.0, 35.0);
    let last5 = errs[..juggle_n][juggle_n.saturating_sub(5)..].to_vec();
    let closest = reach_from.and_then(|t0| l.closest_to(&fig9, t0, REACH_TOLERANCE));
    let reached = closest.is_some_and(|e| (0..4).all(|i| e[i] <= REACH_TOLERANCE[i]));
    drop((planner_session, bridge_session));
    local.stop().await?;
    Ok(DemoSummary {
        bats: l.impacts.len(),
        juggle_last_apexes_cm: last5,
        reach_closest: closest,
        reached,
        reach_time_s: reach_from.and_then(|t0| met_at.map(|m| m - t0)),
        lost: l.lost_why.clone(),
        max_torque_nm: l.max_torque,
        torque_limit_nm: torque_limit,
        max_speed: l.max_speed,
        speed_limit,
        loop_report: report,
    })
}

/// Draw a recorded run.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A record written by `flatland demo --record` (MCAP or JSON lines).
    pub file: String,
    /// Output directory.
    #[arg(long, default_value = ".")]
    pub out: String,
}

/// Run `flatland plot`.
pub fn run_plot(a: &PlotArgs) -> Result<(), Failure> {
    let lines = crate::recording::read_lines(&a.file)?;
    if lines.is_empty() {
        return Err(Failure::Input(format!("{}: no records", a.file)));
    }
    let files = flatland_figures::record::plot(&lines, std::path::Path::new(&a.out))
        .map_err(|e| Failure::Other(e.into()))?;
    let d = flatland_figures::record::apex_distances(&lines);
    println!(
        "{} lines, {} apexes; last apex {:.3} cm from its goal",
        lines.len(),
        d.len(),
        d.last().map_or(f64::NAN, |x| x.1)
    );
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
