//! `flatland bridge`, `flatland goal` and `flatland demo`: the rig side.

use std::time::Duration;

use clap::Args;
use flatland_bridge::{BridgeConfig, LoopReport, UdpRig, UdpRigConfig};
use flatland_core::DiskState;
use flatland_proto::{self as pb, BatterState, RigGoal, RigMode, RigStatus};
use flatland_scenarios::demo::{DemoEvent, DemoOptions, DemoRun, DemoTotals, REACH_GOAL};
use flatland_scenarios::rally::RallyScenario;
use flatland_sim::{SimConfig, SimRig};
use prost::Message;
use serde::{Deserialize, Serialize};

use crate::Failure;
use crate::zargs::{Role, ZenohArgs};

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
    /// The scenario's options from the flags.
    fn options(&self) -> DemoOptions {
        DemoOptions {
            juggle_bats: self.juggle_bats,
            reach_seconds: self.reach_seconds,
            seed: self.seed,
            seconds: self.seconds,
            record: self.record.clone(),
        }
    }
}

/// `flatland bench loop`: the demo's juggle for `seconds`, quietly, and the
/// bridge loop's timing.
pub fn bench_loop(seconds: f64, json: bool) -> Result<(), Failure> {
    let rt = crate::runtime()?;
    let s = rt
        .block_on(flatland_scenarios::demo::demo(
            &DemoOptions::juggle_only(seconds),
            |_| {},
        ))
        .map_err(Failure::scenario)?;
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
        let a = DemoOptions {
            seed,
            ..DemoOptions::default()
        };
        let s = rt
            .block_on(flatland_scenarios::demo::demo(&a, |_| {}))
            .map_err(Failure::scenario)?;
        let run = DemoRun::of(seed, &s);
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
    let t = DemoTotals::of(&all);
    if json {
        crate::print_json(&t)?;
    } else {
        let f = |v: Option<f64>| v.unwrap_or(f64::NAN);
        println!(
            "{} runs: reach met in {}; disks lost {}{}; reach time p50 {:.2} s max {:.2} s; juggle worst-of-last-5 p50 {:.2} cm max {:.2} cm; plans refused {:?}",
            t.runs,
            t.reached,
            t.lost.len(),
            if t.lost.is_empty() {
                String::new()
            } else {
                format!(" ({})", t.lost.join("; "))
            },
            f(t.reach_time_s.p50),
            f(t.reach_time_s.max),
            f(t.juggle_worst_last5_cm.p50),
            f(t.juggle_worst_last5_cm.max),
            t.refusals,
        );
    }
    Ok(())
}

/// Print one of the demo's events.
fn print_event(e: DemoEvent) {
    match e {
        DemoEvent::Juggling => {
            println!("juggle: disk dropped from rest at (15, 60) cm, apex goal (35, 35) cm");
        }
        DemoEvent::Apex {
            reaching,
            t,
            bats,
            apex: z,
            impact_error,
            tracking,
            faults,
        } => println!(
            "{} t {t:6.2} s  bat {bats:2}  apex ({:6.2}, {:6.2}) cm  {:5.2} cm from (35, 35)  phi {:+.2} phid {:+.2} rad/s  impact error {:.2} mrad  tracking {:.2} mrad{}",
            if reaching { "reach " } else { "juggle" },
            z.x,
            z.y,
            (z.x - 35.0).hypot(z.y - 35.0),
            flatland_core::wrap_angle(z.phi - REACH_GOAL[2]),
            z.phid,
            impact_error * 1e3,
            tracking * 1e3,
            if faults.is_empty() {
                String::new()
            } else {
                format!("  [{faults}]")
            }
        ),
        DemoEvent::Reaching => {
            println!("reach: three-bat to the Figure 9 goal (35, 35, 0, 0, 0, 2)");
        }
        DemoEvent::ReachMet { t } => println!("reach: goal met at t {t:.2} s"),
        DemoEvent::Recorded(what) => println!("{what}"),
    }
}

/// Run `flatland demo`.
pub fn run_demo(a: &DemoArgs) -> Result<(), Failure> {
    if a.rally {
        return run_rally(a);
    }
    let rt = crate::runtime()?;
    let talk = !a.json;
    let s = rt
        .block_on(flatland_scenarios::demo::demo(&a.options(), |e| {
            if talk {
                print_event(e);
            }
        }))
        .map_err(Failure::scenario)?;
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
pub fn rally_scenario(a: &DemoArgs) -> Result<RallyScenario, Failure> {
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
    let mut sc = RallyScenario {
        passes: a.passes,
        seed: a.seed,
        reception: [[x, y]; 2],
        max_time: a.seconds,
        ..RallyScenario::default()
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
    let rigs = sc.rigs.clone();
    let run = rt
        .block_on(flatland_scenarios::rally::rally_demo(&sc, |p| {
            println!(
                "pass {:2}  t {:6.2} s  {} -> {}  apex ({:6.2}, {:6.2}) cm  {:5.2} cm from the reception point",
                p.pass, p.time, rigs[p.from], rigs[p.to], p.apex[0], p.apex[1], p.error_cm
            );
        }))
        .map_err(Failure::scenario)?;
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
            &flatland_scenarios::rally::rally_figure(&sc, &run),
        )
        .map_err(|e| Failure::Other(e.into()))?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    if a.json {
        crate::print_json(&summary)?;
    } else {
        let sorted =
            flatland_core::stats::sorted(errs.iter().copied().filter(|e| e.is_finite()).collect());
        let at = |q| flatland_core::stats::percentile(&sorted, q).unwrap_or(f64::NAN);
        println!(
            "summary: {} passes, {} drops{}, {} wrong-batter hits, bats {:?}, apex error at the receiver p50 {:.2} cm max {:.2} cm; max torque {:.2}/{:.1} N m, max speed {:.2}/{:.1} rad/s",
            summary.passes,
            summary.drops,
            run.lost
                .as_ref()
                .map_or(String::new(), |w| format!(" ({w})")),
            summary.wrong_batter_hits,
            run.bats,
            at(0.5),
            at(1.0),
            run.max_torque_nm,
            run.torque_limit_nm,
            run.max_speed,
            run.speed_limit,
        );
    }
    Ok(())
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
    let lines = flatland_scenarios::record::read_lines(&a.file).map_err(Failure::scenario)?;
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
