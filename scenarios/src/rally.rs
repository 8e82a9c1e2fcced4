//! Two rigs rallying on one simulated table (DESIGN.md, "Two batters on
//! one table"): the shared table ([`SimTable`]), one bridge per batter,
//! each on its own zenoh session and its own 1 kHz thread, RALLY goals, and
//! the passes read from the table's truth. `flatland demo --rally` and the
//! tests run this one scenario.
//!
//! What counts (decided here):
//! - a pass: a bat by one batter whose next bat is by the other; it counts
//!   once the receiver has batted it, and its error is the distance of the
//!   apex between the two bats from the receiver's reception point;
//! - a wrong-batter hit: a bat by the batter that did not own the disk
//!   (by [`owner`] on the true state at contact): a parked batter hit, or a
//!   pass that fell short onto the passer;
//! - a drop: the disk lost (off the table, or through a batter). The rally
//!   ends there.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use flatland_core::TableBounds;
use flatland_core::plan::{DEFAULT_POSES, DEFAULT_RECEPTION};
use flatland_core::table::{TablePose, owner};
use flatland_core::{DiskState, Params};
use flatland_proto::rig::pose_to_wire;
use flatland_proto::{self as pb, RigGoal, RigMode};
use prost::Message;
use serde::Serialize;
use zenoh::Session;

use flatland_bridge::{BridgeConfig, LoopReport, run};
use flatland_sim::{CameraModel, PartnerBatter, SimConfig, SimLog, SimTable};

use crate::ScenarioError;
use crate::harness::{LocalPlanner, await_bridge};

/// A bridge restarted mid-rally.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Restart {
    /// The rig whose bridge is stopped (0 or 1).
    pub rig: usize,
    /// Stopped once this many passes are made and the other rig owns the
    /// disk.
    pub after_passes: usize,
    /// Down for this long, s; then a new bridge starts on the same batter.
    pub down: f64,
}

/// The rally to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RallyScenario {
    /// Stop after this many passes.
    pub passes: usize,
    /// Seed of the table's camera and encoders.
    pub seed: u64,
    /// The rigs' names.
    pub rigs: [String; 2],
    /// Their batters on the table.
    pub poses: [TablePose; 2],
    /// Each rig's reception point in its own frame, cm.
    pub reception: [[f64; 2]; 2],
    /// Camera noise, drop-outs and latency as the simulator's default
    /// camera (else a perfect camera, still 60 Hz and 20 ms late).
    pub noisy: bool,
    /// Give up after this much table time, s.
    pub max_time: f64,
    /// Restart one rig's bridge mid-rally.
    pub restart: Option<Restart>,
    /// Key-expression prefix.
    pub prefix: String,
}

impl Default for RallyScenario {
    fn default() -> Self {
        Self {
            passes: 20,
            seed: 1,
            rigs: ["left".into(), "right".into()],
            poses: DEFAULT_POSES,
            reception: [DEFAULT_RECEPTION; 2],
            noisy: true,
            max_time: 240.0,
            restart: None,
            prefix: "flatland".into(),
        }
    }
}

impl RallyScenario {
    /// Rig `i`'s reception point on the table.
    pub fn reception_on_table(&self, i: usize) -> (f64, f64) {
        let [x, y] = self.reception[i];
        self.poses[i].point_to_table((x, y))
    }

    /// The shared table: both batters, the disk at rest 25 cm above rig
    /// 0's reception point, the table's x span 30 cm past each pivot.
    pub fn table(&self) -> SimConfig {
        let (x0, y0) = self.reception_on_table(0);
        SimConfig {
            seed: self.seed,
            initial: [x0, y0 + 25.0, 0.0, 0.0, 0.0, 0.0],
            pose: self.poses[0],
            partner: Some(PartnerBatter {
                pose: self.poses[1],
                theta0: 0.0,
            }),
            camera: if self.noisy {
                CameraModel::default()
            } else {
                CameraModel {
                    position_noise: 0.0,
                    angle_noise: 0.0,
                    dropout: 0.0,
                    ..CameraModel::default()
                }
            },
            table: self.bounds(),
            ..SimConfig::default()
        }
    }

    /// The shared table's bounds: 30 cm beyond either pivot, the
    /// simulated table's height.
    pub fn bounds(&self) -> TableBounds {
        let xs = [self.poses[0].x, self.poses[1].x];
        TableBounds {
            x_min: xs[0].min(xs[1]) - 30.0,
            x_max: xs[0].max(xs[1]) + 30.0,
            ..TableBounds::SIMULATED
        }
    }

    /// Rig `i`'s bridge, on the shared table.
    pub fn bridge(&self, i: usize) -> BridgeConfig {
        BridgeConfig {
            rig: self.rigs[i].clone(),
            prefix: self.prefix.clone(),
            pose: self.poses[i],
            table: self.bounds(),
            ..BridgeConfig::default()
        }
    }

    /// Rig `i`'s RALLY goal.
    pub fn goal(&self, i: usize, sequence: u64) -> RigGoal {
        let j = 1 - i;
        let [x, y] = self.reception[i];
        let (px, py) = self.reception_on_table(j);
        RigGoal {
            sequence,
            mode: RigMode::Rally as i32,
            goal: Some(pb::state_to_wire(&DiskState {
                x,
                y,
                ..DiskState::default()
            })),
            partner: self.rigs[j].clone(),
            partner_pose: Some(pose_to_wire(&self.poses[j])),
            pass_to: Some(pb::TablePlace { x: px, y: py }),
            ..RigGoal::default()
        }
    }
}

/// One pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pass {
    /// From 1.
    pub pass: usize,
    /// The passer (0 or 1).
    pub from: usize,
    /// The receiver.
    pub to: usize,
    /// The pass's bat, table time, s.
    pub time: f64,
    /// The apex between the pass and the receiver's bat, table frame, cm
    /// (NaN when the receiver batted before the apex).
    pub apex: [f64; 2],
    /// Its distance from the receiver's reception point, cm.
    pub error_cm: f64,
}

/// Passes and wrong-batter hits in a table's log.
pub fn passes_of(
    log: &SimLog,
    params: &Params,
    poses: &[TablePose; 2],
    reception: &[(f64, f64); 2],
) -> (Vec<Pass>, usize) {
    let mut passes = Vec::new();
    let wrong = log
        .impacts
        .iter()
        .filter(|i| owner(params, &i.pre, &poses[0], &poses[1]) != i.batter)
        .count();
    for w in log.impacts.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a.batter == b.batter {
            continue;
        }
        let (rx, ry) = reception[b.batter];
        let apex = log
            .apexes
            .iter()
            .find(|(t, _)| *t > a.time && *t < b.time)
            .map_or([f64::NAN; 2], |(_, z)| [z.x, z.y]);
        passes.push(Pass {
            pass: passes.len() + 1,
            from: a.batter,
            to: b.batter,
            time: a.time,
            apex,
            error_cm: (apex[0] - rx).hypot(apex[1] - ry),
        });
    }
    (passes, wrong)
}

/// What a restart did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RestartReport {
    /// The rig restarted.
    pub rig: usize,
    /// Its bridge stopped, table time, s.
    pub stopped_at: f64,
    /// Its new bridge started, s.
    pub started_at: f64,
    /// Bats by the other rig while it was down.
    pub bats_while_down: usize,
    /// Passes made while it was down.
    pub passes_while_down: usize,
    /// Passes after it was back.
    pub passes_after: usize,
}

/// A rally's result.
#[derive(Debug, Clone, Serialize)]
pub struct RallyRun {
    /// Passes made (completed: the receiver batted).
    pub passes: Vec<Pass>,
    /// 0, or 1 when the disk was lost (the rally ends there).
    pub drops: usize,
    /// Why the disk was lost.
    pub lost: Option<String>,
    /// Bats by the batter that did not own the disk.
    pub wrong_batter_hits: usize,
    /// Bats per batter.
    pub bats: [usize; 2],
    /// Each pass's apex error at the receiver, cm.
    pub apex_errors_cm: Vec<f64>,
    /// The restart, if one was asked for and made.
    pub restart: Option<RestartReport>,
    /// Largest torque and speed of either motor, and their limits.
    pub max_torque_nm: f64,
    /// N m.
    pub torque_limit_nm: f64,
    /// rad/s.
    pub max_speed: f64,
    /// rad/s.
    pub speed_limit: f64,
    /// Table time run, s.
    pub time: f64,
    /// Each bridge's loop figures (the restarted rig's last run).
    pub loops: Vec<LoopReport>,
    /// The table's truth (for figures).
    #[serde(skip)]
    pub log: SimLog,
    /// The batters' poses (for figures).
    #[serde(skip)]
    pub poses: [TablePose; 2],
}

type BridgeTask = (
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<LoopReport, flatland_bridge::BridgeError>>,
);

fn start_bridge(
    session: &Session,
    sc: &RallyScenario,
    table: &SimTable,
    i: usize,
) -> Result<BridgeTask, ScenarioError> {
    let rig = table
        .rig(i)
        .ok_or_else(|| ScenarioError::Input(format!("the table has no batter {i}")))?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(run(session.clone(), sc.bridge(i), rig, async {
        let _ = rx.await;
    }));
    Ok((tx, task))
}

async fn stop_bridge(b: BridgeTask) -> Result<LoopReport, ScenarioError> {
    let _ = b.0.send(());
    Ok(b.1.await??)
}

/// Run the rally: the table in this process, rig `i`'s bridge on
/// `bridges[i]` and its goal put from `goals[i]` (the bridge's own session
/// will do; an operator's session must reach the bridge). Each bridge's
/// session must reach a planner with per-rig loops. `on_pass` sees each
/// pass as it completes.
pub async fn rally(
    bridges: [Session; 2],
    goals: [Session; 2],
    sc: &RallyScenario,
    mut on_pass: impl FnMut(&Pass),
) -> Result<RallyRun, ScenarioError> {
    let cfg = sc.table();
    let (torque_limit, speed_limit) = (cfg.motor.torque_max, cfg.motor.speed_max);
    let table = SimTable::new(cfg)?;
    let params = *table.params();
    let log: Arc<Mutex<SimLog>> = table.log();
    let reception = [sc.reception_on_table(0), sc.reception_on_table(1)];
    let mut running: [Option<BridgeTask>; 2] = [
        Some(start_bridge(&bridges[0], sc, &table, 0)?),
        Some(start_bridge(&bridges[1], sc, &table, 1)?),
    ];
    let zerr = ScenarioError::Zenoh;
    let put = |i: usize, sequence: u64| {
        let key = format!("{}/rig/{}/goal", sc.prefix, sc.rigs[i]);
        let bytes = sc.goal(i, sequence).encode_to_vec();
        let s = goals[i].clone();
        async move { s.put(key, bytes).await }
    };
    // Each bridge declares its liveliness token after its subscribers: once
    // the goal's session sees it, the goal reaches the bridge.
    for (i, s) in goals.iter().enumerate() {
        await_bridge(s, &sc.bridge(i).key("alive")).await;
    }
    put(0, 1).await.map_err(zerr)?;
    put(1, 1).await.map_err(zerr)?;
    let mut shown = 0;
    let mut loops: Vec<LoopReport> = Vec::new();
    let mut restart: Option<RestartReport> = None;
    let mut down_until: Option<f64> = None;
    loop {
        tokio::time::sleep(Duration::from_millis(20)).await;
        let (passes, now, lost, bats, disk) = {
            let l = log
                .lock()
                .map_err(|_| ScenarioError::Poisoned("the table's log"))?;
            let (p, _) = passes_of(&l, &params, &sc.poses, &reception);
            (p, l.time, l.lost_at.is_some(), l.impacts.len(), l.disk)
        };
        for p in &passes[shown.min(passes.len())..] {
            on_pass(p);
        }
        shown = passes.len();
        if lost || passes.len() >= sc.passes || now > sc.max_time {
            break;
        }
        if let Some(r) = &sc.restart {
            let other_owns =
                disk.is_some_and(|z| owner(&params, &z, &sc.poses[0], &sc.poses[1]) != r.rig);
            if restart.is_none() && passes.len() >= r.after_passes && other_owns {
                if let Some(b) = running[r.rig].take() {
                    loops.push(stop_bridge(b).await?);
                }
                let at = log.lock().map_or(now, |l| l.time);
                tracing::info!(rig = r.rig, at, "rally: bridge stopped");
                restart = Some(RestartReport {
                    rig: r.rig,
                    stopped_at: at,
                    bats_while_down: bats,
                    passes_while_down: passes.len(),
                    ..RestartReport::default()
                });
                down_until = Some(at + r.down);
            }
            if let (Some(until), Some(rep)) = (down_until, restart.as_mut()) {
                if now >= until {
                    running[r.rig] = Some(start_bridge(&bridges[r.rig], sc, &table, r.rig)?);
                    await_bridge(&goals[r.rig], &sc.bridge(r.rig).key("alive")).await;
                    put(r.rig, 2).await.map_err(zerr)?;
                    rep.started_at = log.lock().map_or(now, |l| l.time);
                    rep.bats_while_down = bats - rep.bats_while_down;
                    rep.passes_while_down = passes.len() - rep.passes_while_down;
                    rep.passes_after = passes.len();
                    tracing::info!(rig = r.rig, "rally: bridge restarted");
                    down_until = None;
                }
            }
        }
    }
    for b in running.iter_mut().filter_map(Option::take) {
        loops.push(stop_bridge(b).await?);
    }
    drop(table);
    let l = log
        .lock()
        .map_err(|_| ScenarioError::Poisoned("the table's log"))?
        .clone();
    let (passes, wrong) = passes_of(&l, &params, &sc.poses, &reception);
    if let Some(rep) = restart.as_mut() {
        if rep.started_at > 0.0 {
            rep.passes_after = passes.len() - rep.passes_after;
        } else {
            // Still down at the end.
            rep.bats_while_down = l.impacts.len() - rep.bats_while_down;
            rep.passes_while_down = passes.len() - rep.passes_while_down;
        }
    }
    let bats = [0, 1].map(|i| l.impacts.iter().filter(|m| m.batter == i).count());
    Ok(RallyRun {
        apex_errors_cm: passes.iter().map(|p| p.error_cm).collect(),
        passes,
        drops: usize::from(l.lost_at.is_some()),
        lost: l.lost_why.clone(),
        wrong_batter_hits: wrong,
        bats,
        restart,
        max_torque_nm: l.max_torque,
        torque_limit_nm: torque_limit,
        max_speed: l.max_speed,
        speed_limit,
        time: l.time,
        loops,
        poses: sc.poses,
        log: l,
    })
}

/// The rally on an in-process planner, both bridges on sessions of their
/// own (`flatland demo --rally`); `on_pass` sees each pass.
pub async fn rally_demo(
    sc: &RallyScenario,
    on_pass: impl FnMut(&Pass),
) -> Result<RallyRun, ScenarioError> {
    let local = LocalPlanner::start().await?;
    let second = local.connect().await?;
    let sessions = [local.robot_session.clone(), second.clone()];
    let run = rally(sessions.clone(), sessions, sc, on_pass).await;
    let _ = second.close().await;
    local.stop().await?;
    run
}

/// The figure's data for a rally run (`flatland demo --rally --figure`).
pub fn rally_figure(sc: &RallyScenario, run: &RallyRun) -> flatland_figures::rally::RallyFigure {
    use flatland_figures::rally::{RallyBat, RallyFigure, RallyPass};
    let cfg = sc.table();
    let params = cfg.params.validate().unwrap_or_else(|_| Params::paper());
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use flatland_sim::SimImpact;

    fn hit(time: f64, batter: usize, pre: [f64; 6]) -> SimImpact {
        let pre = DiskState::from_array(pre);
        SimImpact {
            time,
            batter,
            theta: 0.0,
            theta_dot: 0.0,
            along: 0.0,
            pre,
            post: pre,
            mode: "stick",
        }
    }

    #[test]
    fn passes_are_bats_answered_by_the_other_batter_and_wrong_hits_are_counted() {
        let sc = RallyScenario::default();
        let reception = [sc.reception_on_table(0), sc.reception_on_table(1)];
        assert_eq!(reception[1], (95.0, 35.0));
        let log = SimLog {
            impacts: vec![
                // Left bats a disk falling on its side; right receives and
                // juggles; then passes back; then right bats a disk whose
                // flight peaked over the left half: a wrong-batter hit.
                hit(1.0, 0, [55.0, 6.0, 0.0, 0.0, -60.0, 0.0]),
                hit(3.0, 1, [95.0, 6.0, 0.0, 1.0, -60.0, 0.0]),
                hit(4.0, 1, [95.0, 6.0, 0.0, 0.0, -60.0, 0.0]),
                hit(6.0, 0, [55.0, 6.0, 0.0, 0.0, -60.0, 0.0]),
                hit(7.0, 1, [70.0, 6.0, 0.0, 30.0, -60.0, 0.0]),
            ],
            apexes: vec![
                (2.0, DiskState::from_array([95.3, 35.4, 0.0, 1.0, 0.0, 0.0])),
                (3.5, DiskState::from_array([95.0, 35.0, 0.0, 0.0, 0.0, 0.0])),
                (5.0, DiskState::from_array([55.0, 34.0, 0.0, 0.0, 0.0, 0.0])),
            ],
            ..SimLog::default()
        };
        let (passes, wrong) = passes_of(&log, &Params::paper(), &sc.poses, &reception);
        assert_eq!(passes.len(), 3);
        assert_eq!((passes[0].from, passes[0].to, passes[0].time), (0, 1, 1.0));
        assert!((passes[0].error_cm - 0.5).abs() < 1e-9);
        assert_eq!((passes[1].from, passes[1].to, passes[1].time), (1, 0, 4.0));
        assert!((passes[1].error_cm - 1.0).abs() < 1e-9);
        // Batted before its apex: no apex, no error figure.
        assert!(passes[2].error_cm.is_nan());
        assert_eq!(wrong, 1);
        // The scenario's goals name the partner and the place to pass to.
        let g = flatland_proto::rig::validate_goal(&sc.goal(1, 1)).unwrap();
        let r = g.rally.unwrap();
        assert_eq!(r.partner, "left");
        assert_eq!(r.pass_to, (55.0, 35.0));
        assert_eq!(r.partner_pose, TablePose::ORIGIN);
    }
}
