//! A simulated bridge in this process for the real-time tests (the
//! integration binary's and the fault tests'), and what they check of it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use flatland_bridge::{BridgeConfig, LoopReport};
use flatland_proto::{self as pb, RigGoal, RigMode, RigStatus};
use flatland_server::ServerConfig;
use flatland_sim::{SimConfig, SimLog, SimRig};
use prost::Message;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

use crate::common::{Server, free_port, zconfig};

/// A rig goal of `mode` at the state `z`.
pub fn goal(mode: RigMode, z: [f64; 6]) -> RigGoal {
    RigGoal {
        sequence: 1,
        mode: mode as i32,
        goal: Some(pb::DiskState {
            x: z[0],
            y: z[1],
            phi: z[2],
            xd: z[3],
            yd: z[4],
            phid: z[5],
        }),
        weights: vec![],
        ..RigGoal::default()
    }
}

/// A simulated bridge running in this process.
pub struct Bridge {
    stop: oneshot::Sender<()>,
    task: JoinHandle<LoopReport>,
    pub session: zenoh::Session,
    log: Arc<Mutex<SimLog>>,
    pub statuses: Arc<Mutex<Vec<RigStatus>>>,
    /// When each status arrived.
    arrived: Arc<Mutex<Vec<std::time::Instant>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl Bridge {
    pub async fn start(connect: &[u16], sim: SimConfig) -> Self {
        Self::start_on(zconfig(&[], connect), sim, BridgeConfig::default()).await
    }

    /// On a session of `config`, with the bridge's `cfg`.
    pub async fn start_on(config: zenoh::Config, sim: SimConfig, cfg: BridgeConfig) -> Self {
        let session = ztimeout!(zenoh::open(config)).unwrap();
        let rig = SimRig::new(sim).unwrap();
        let log = rig.log();
        let statuses: Arc<Mutex<Vec<RigStatus>>> = Arc::default();
        let st = Arc::clone(&statuses);
        let arrived: Arc<Mutex<Vec<std::time::Instant>>> = Arc::default();
        let at = Arc::clone(&arrived);
        let sub = ztimeout!(
            session
                .declare_subscriber(cfg.key("status"))
                .callback(move |s| {
                    if let Ok(m) = RigStatus::decode(&*s.payload().to_bytes()) {
                        let mut st = st.lock().unwrap();
                        st.push(m);
                        at.lock().unwrap().push(std::time::Instant::now());
                    }
                })
        )
        .unwrap();
        let (stop, rx) = oneshot::channel::<()>();
        let s = session.clone();
        let task = tokio::spawn(async move {
            flatland_bridge::run(s, cfg, rig, async {
                let _ = rx.await;
            })
            .await
            .unwrap()
        });
        // Let the subscribers meet the planner before the first estimate.
        tokio::time::sleep(Duration::from_millis(300)).await;
        Self {
            stop,
            task,
            session,
            log,
            statuses,
            arrived,
            _sub: sub,
        }
    }

    /// The statuses so far with when each arrived.
    pub fn statuses_timed(&self) -> Vec<(std::time::Instant, RigStatus)> {
        let st = self.statuses.lock().unwrap();
        let at = self.arrived.lock().unwrap();
        at.iter().copied().zip(st.iter().cloned()).collect()
    }

    pub async fn goal(&self, g: RigGoal) {
        ztimeout!(self.session.put("flatland/rig/sim/goal", g.encode_to_vec())).unwrap();
    }

    pub fn log(&self) -> SimLog {
        self.log.lock().unwrap().clone()
    }

    /// Wait (rig time runs at wall-clock speed) until `done` holds of the log.
    pub async fn until(&self, seconds: f64, done: impl Fn(&SimLog) -> bool) -> SimLog {
        let t0 = tokio::time::Instant::now();
        loop {
            {
                // Judge under the lock; copy the log only once, at the end.
                let l = self.log.lock().unwrap();
                if done(&l) || l.lost_at.is_some() || t0.elapsed().as_secs_f64() > seconds {
                    return l.clone();
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    pub async fn stop(self) -> LoopReport {
        let _ = self.stop.send(());
        let r = ztimeout!(self.task).unwrap();
        let _ = self.session.close().await;
        r
    }
}

/// A planner on a free port and a simulated bridge connected to it.
pub async fn planner_and_bridge(sim: SimConfig) -> (u16, Server, Bridge) {
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let bridge = Bridge::start(&[port], sim).await;
    (port, server, bridge)
}

pub fn within_limits(l: &SimLog) {
    let m = SimConfig::default().motor;
    assert!(
        l.max_torque_asked <= m.torque_max,
        "asked {} N m",
        l.max_torque_asked
    );
    assert!(
        l.max_speed < m.speed_max && l.max_theta < m.theta_max,
        "{l:?}"
    );
    assert_eq!(l.limit_hits, 0);
}

/// No status showed a hold for want of a plan.
pub fn never_starved(statuses: &[RigStatus]) {
    let starved: Vec<f64> = statuses
        .iter()
        .filter(|s| s.faults.iter().any(|f| f.contains("no plan")))
        .map(|s| s.stamp)
        .collect();
    assert!(
        starved.is_empty(),
        "the bridge held for want of a plan: statuses at {starved:.3?} s (goal at {:.3} s)",
        statuses.first().map_or(f64::NAN, |s| s.stamp)
    );
}

pub fn juggle_goal() -> RigGoal {
    goal(RigMode::Juggle, [35.0, 35.0, 0.0, 0.0, 0.0, 0.0])
}
