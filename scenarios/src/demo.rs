//! The demo (`flatland demo`, `bench demo`, `bench loop`): the planner and
//! a simulated rig's bridge in one process over zenoh on loopback; the disk
//! dropped from rest at (15, 60) cm, juggled to the apex (35, 35), then
//! reached to the paper's Figure 9 goal (35, 35, 0, 0, 0, 2) by three-bats.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use flatland_bridge::{BridgeConfig, LoopReport};
use flatland_core::DiskState;
use flatland_core::stats::{percentile, sorted};
use flatland_figures::record::Line;
use flatland_proto::{self as pb, RigGoal, RigStatus};
use flatland_sim::{SimConfig, SimRig};
use prost::Message;
use serde::Serialize;

use crate::ScenarioError;
use crate::harness::{LocalPlanner, await_bridge};

/// Reach tolerance: position cm, velocity cm/s, phi rad, phid rad/s.
pub const REACH_TOLERANCE: [f64; 4] = [1.0, 2.0, 0.1, 0.5];

/// The juggle's apex goal, cm.
pub const JUGGLE_AT: [f64; 2] = [35.0, 35.0];

/// The reach goal: the paper's Figure 9 final state.
pub const REACH_GOAL: [f64; 6] = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];

/// Where the disk is dropped from rest, cm.
pub const DROP_AT: [f64; 2] = [15.0, 60.0];

/// How to run the demo.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// Juggle this many bats before reaching (`usize::MAX`: juggle only).
    pub juggle_bats: usize,
    /// Give up the reach after this many seconds.
    pub reach_seconds: f64,
    /// Seed of the simulated rig (noise, drop-outs).
    pub seed: u64,
    /// Stop after this many seconds in all.
    pub seconds: f64,
    /// Record into this file: MCAP when it ends in `.mcap`, else JSON lines.
    pub record: Option<String>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            juggle_bats: 12,
            reach_seconds: 30.0,
            seed: 1,
            seconds: 120.0,
            record: None,
        }
    }
}

impl DemoOptions {
    /// The juggle alone for `seconds` (`bench loop`).
    pub fn juggle_only(seconds: f64) -> Self {
        Self {
            juggle_bats: usize::MAX,
            reach_seconds: 0.0,
            seconds,
            ..Self::default()
        }
    }
}

/// What the demo tells as it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum DemoEvent {
    /// The juggle goal was given.
    Juggling,
    /// An apex of the true flight.
    Apex {
        /// In the reach (else the juggle).
        reaching: bool,
        /// Table time, s.
        t: f64,
        /// Bats so far.
        bats: usize,
        /// The true state at the apex.
        apex: DiskState,
        /// The bridge's last impact error, rad.
        impact_error: f64,
        /// The bridge's tracking error, rad.
        tracking: f64,
        /// The bridge's faults, joined.
        faults: String,
    },
    /// The reach goal was given.
    Reaching,
    /// The reach goal was met at table time `t`.
    ReachMet {
        /// s.
        t: f64,
    },
    /// The recording was written.
    Recorded(String),
}

/// What the demo measured.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    /// Bats the simulator saw.
    pub bats: usize,
    /// Distance of the last five juggle apexes from (35, 35), cm.
    pub juggle_last_apexes_cm: Vec<f64>,
    /// Closest approach to the reach goal: position cm, velocity cm/s,
    /// phi rad, phid rad/s.
    pub reach_closest: Option<[f64; 4]>,
    /// Whether the reach met ([`REACH_TOLERANCE`]).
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

fn goal(mode: &str, z: &[f64], sequence: u64) -> Result<RigGoal, ScenarioError> {
    pb::rig::goal_from_numbers(mode, z, &[], sequence)
        .map_err(|e| ScenarioError::Input(format!("goal: {}", e.message)))
}

/// Run the demo; `on_event` sees its progress.
pub async fn demo(
    a: &DemoOptions,
    mut on_event: impl FnMut(DemoEvent),
) -> Result<DemoSummary, ScenarioError> {
    let local = LocalPlanner::start().await?;
    let (planner_session, bridge_session) =
        (local.planner_session().clone(), local.robot_session.clone());
    let sim = SimConfig {
        seed: a.seed,
        initial: [DROP_AT[0], DROP_AT[1], 0.0, 0.0, 0.0, 0.0],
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
            if let Ok(m) = pb::decode::<RigStatus>(&s.payload().to_bytes()) {
                if let Ok(mut l) = st.lock() {
                    *l = Some(m);
                }
            }
        })
        .await
        .map_err(ScenarioError::Zenoh)?;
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
            _recorders = crate::record::line_subscribers(&planner_session, &cfg, &recorded).await?;
        }
        None => {}
    }
    let (stop_bridge, bridge_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = tokio::spawn(flatland_bridge::run(
        bridge_session.clone(),
        cfg.clone(),
        rig,
        async {
            let _ = bridge_rx.await;
        },
    ));
    await_bridge(&planner_session, &cfg.key("alive")).await;
    let put = |m: RigGoal| {
        let (s, k) = (planner_session.clone(), goal_key.clone());
        async move {
            s.put(k, m.encode_to_vec())
                .await
                .map_err(ScenarioError::Zenoh)
        }
    };
    put(goal("juggle", &JUGGLE_AT, 1)?).await?;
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
    goal_line("juggle", [JUGGLE_AT[0], JUGGLE_AT[1], 0.0, 0.0, 0.0, 0.0]);
    on_event(DemoEvent::Juggling);
    let fig9 = DiskState::from_array(REACH_GOAL);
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
                .map_err(|_| ScenarioError::Poisoned("the simulator's log"))?;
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
            .map_err(|_| ScenarioError::Poisoned("the rig's status"))?
            .clone();
        for (t, z) in new_apexes {
            printed += 1;
            let (impact_error, tracking, faults) =
                s.as_ref().map_or((0.0, 0.0, String::new()), |s| {
                    (s.last_impact_error, s.tracking_error, s.faults.join("; "))
                });
            on_event(DemoEvent::Apex {
                reaching: reach_from.is_some(),
                t,
                bats,
                apex: z,
                impact_error,
                tracking,
                faults,
            });
        }
        if lost {
            break;
        }
        match reach_from {
            None if apexes >= a.juggle_bats => {
                put(goal("reach", &REACH_GOAL, 2)?).await?;
                goal_line("reach", fig9.to_array());
                reach_from = Some(now);
                on_event(DemoEvent::Reaching);
            }
            Some(t0) => {
                if reached && met_at.is_none() {
                    met_at = Some(now);
                    on_event(DemoEvent::ReachMet { t: now });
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
        .map_err(|_| ScenarioError::Poisoned("the simulator's log"))?
        .clone();
    let _ = stop_mcap.send(());
    if let Some(task) = mcap {
        let mut file = task.await??;
        crate::record::write_truth(&mut file, "sim", &l, clock_zero)?;
        let s = file.finish()?;
        on_event(DemoEvent::Recorded(format!(
            "recorded {} messages on {} channels to {} ({} bytes)",
            s.messages,
            s.channels.len(),
            s.path,
            s.file_bytes
        )));
    } else if let Some(path) = &a.record {
        let n = crate::record::write_lines(path, &recorded, &l)?;
        on_event(DemoEvent::Recorded(format!("recorded {n} lines to {path}")));
    }
    let juggle_n = reach_from.map_or(l.apexes.len(), |_| a.juggle_bats.min(l.apexes.len()));
    let errs = l.apex_errors(JUGGLE_AT[0], JUGGLE_AT[1]);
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

/// One run of `bench demo`.
#[derive(Debug, Clone, Serialize)]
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
    pub refusals: BTreeMap<String, u64>,
}

impl DemoRun {
    /// A run's line from its summary.
    pub fn of(seed: u64, s: &DemoSummary) -> Self {
        Self {
            seed,
            juggle_worst_last5_cm: s.juggle_last_apexes_cm.iter().copied().fold(0.0, f64::max),
            reached: s.reached,
            reach_time_s: s.reach_time_s,
            lost: s.lost.clone(),
            refusals: s.loop_report.refusals.clone(),
        }
    }
}

/// A median and a largest value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Median {
    /// Median (`None`: no values).
    pub p50: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
}

impl Median {
    /// Of `v`.
    pub fn of(v: Vec<f64>) -> Self {
        let v = sorted(v);
        Self {
            p50: percentile(&v, 0.5),
            max: v.last().copied(),
        }
    }
}

/// The demo's outcome over many runs (`bench demo`'s totals).
#[derive(Debug, Clone, Serialize)]
pub struct DemoTotals {
    /// Runs.
    pub runs: usize,
    /// Runs whose reach met.
    pub reached: usize,
    /// Each lost disk: "seed N: why".
    pub lost: Vec<String>,
    /// Time to meet the reach, over the runs that met it, s.
    pub reach_time_s: Median,
    /// Worst of the last five juggle apexes, cm.
    pub juggle_worst_last5_cm: Median,
    /// Plans refused by the bridges, by kind, summed.
    pub refusals: BTreeMap<String, u64>,
}

impl DemoTotals {
    /// Over `runs`.
    pub fn of(runs: &[DemoRun]) -> Self {
        let mut refusals = BTreeMap::<String, u64>::new();
        for r in runs {
            for (k, v) in &r.refusals {
                *refusals.entry(k.clone()).or_default() += v;
            }
        }
        Self {
            runs: runs.len(),
            reached: runs.iter().filter(|r| r.reached).count(),
            lost: runs
                .iter()
                .filter_map(|r| r.lost.as_ref().map(|w| format!("seed {}: {w}", r.seed)))
                .collect(),
            reach_time_s: Median::of(runs.iter().filter_map(|r| r.reach_time_s).collect()),
            juggle_worst_last5_cm: Median::of(
                runs.iter().map(|r| r.juggle_worst_last5_cm).collect(),
            ),
            refusals,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, worst: f64, reach: Option<f64>, lost: Option<&str>) -> DemoRun {
        DemoRun {
            seed,
            juggle_worst_last5_cm: worst,
            reached: reach.is_some(),
            reach_time_s: reach,
            lost: lost.map(String::from),
            refusals: BTreeMap::from([("late".to_string(), seed)]),
        }
    }

    #[test]
    fn totals_count_the_runs_and_their_failures() {
        let t = DemoTotals::of(&[
            run(1, 0.2, Some(4.0), None),
            run(2, 0.3, None, Some("off the table")),
            run(3, 0.1, Some(9.0), None),
        ]);
        assert_eq!((t.runs, t.reached), (3, 2));
        assert_eq!(t.lost, vec!["seed 2: off the table".to_string()]);
        assert_eq!(t.reach_time_s.max, Some(9.0));
        assert_eq!(t.juggle_worst_last5_cm.p50, Some(0.2));
        assert_eq!(t.refusals["late"], 6);
        let none = DemoTotals::of(&[]);
        assert_eq!((none.reach_time_s.p50, none.reach_time_s.max), (None, None));
    }
}
