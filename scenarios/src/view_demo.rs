//! `flatland view --demo`: the planner, simulated rigs (and optionally a
//! hopper on a course) and the view in one process, over zenoh on
//! loopback, so one command shows a newcomer the whole thing moving.
//!
//! - The planner runs on the hub session, which listens on
//!   `tcp/127.0.0.1:<port>`; each rig's bridge has a session of its own
//!   that connects there, as a rig PC would. The view runs on the hub
//!   session too.
//! - Each rig drops its disk from rest at (15, 60) cm and juggles it to
//!   (35, 35) until the page (or `flatland goal`) says otherwise. A disk
//!   that is lost (off the table, or batted while held) is put back after
//!   [`DemoConfig::redrop_after`]: the bridge is started again on a new
//!   seed and given the rig's last goal.
//! - The simulator's truth goes out on `<prefix>/sim/<rig>/truth` at
//!   50 Hz (`SimTruth`): a real rig has no truth, the page draws it beside
//!   the estimate when it is there.
//! - The page's planner switch stops and starts the planner (the server
//!   task; the hub session stays), to show the bridges' watchdog hold.

use std::sync::Arc;
use std::time::Duration;

use flatland_bridge::BridgeConfig;
use flatland_hopper::{Course, HopperNodeConfig};
use flatland_proto as pb;
use flatland_server::ServerConfig;
use flatland_sim::{SimConfig, SimRig};
use flatland_view::{ViewConfig, ViewStats};
use prost::Message;
use tokio::sync::watch;
use zenoh::Session;

use crate::ScenarioError;
use crate::course::{CourseOptions, fly_course};
use crate::demo::{DROP_AT, JUGGLE_AT};
use crate::harness::{await_bridge, loopback, open};

/// The demo's settings.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    /// Simulated rigs (1..=8): `sim`, then `sim2`, `sim3`, ...
    pub rigs: usize,
    /// Seed of the first rig's simulation (noise, drop-outs); rig k adds k.
    pub seed: u64,
    /// The hub's zenoh port on 127.0.0.1 (other tools connect here).
    pub zenoh_port: u16,
    /// Put a lost disk back after this long.
    pub redrop_after: Duration,
    /// Also fly a hopper (`hop1`) across the easy course, again and again.
    pub hopper: Option<Course>,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            rigs: 1,
            seed: 1,
            zenoh_port: 7447,
            redrop_after: Duration::from_millis(1500),
            hopper: None,
        }
    }
}

/// The name of the demo's rig `k` (0-based).
pub fn rig_name(k: usize) -> String {
    if k == 0 {
        "sim".into()
    } else {
        format!("sim{}", k + 1)
    }
}

/// Run the demo and its view until `shutdown`; the view's figures.
pub async fn run(
    demo: DemoConfig,
    mut view: ViewConfig,
    bound: Option<flatland_view::Bound>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<ViewStats, ScenarioError> {
    if !(1..=8).contains(&demo.rigs) {
        return Err(ScenarioError::Input("the demo runs 1 to 8 rigs".into()));
    }
    view.control = true;
    let hub = open(loopback(&[demo.zenoh_port], &[])?).await?;
    let (switch_tx, switch_rx) = watch::channel(true);
    let (closing_tx, closing) = watch::channel(false);
    let mut tasks = vec![tokio::spawn(planner(
        hub.clone(),
        switch_rx,
        closing.clone(),
    ))];
    let mut sessions = Vec::new();
    for k in 0..demo.rigs {
        let s = open(loopback(&[], &[demo.zenoh_port])?).await?;
        sessions.push(s.clone());
        tasks.push(tokio::spawn(rig(
            k,
            s,
            hub.clone(),
            view.prefix.clone(),
            demo.clone(),
            closing.clone(),
        )));
    }
    if let Some(course) = demo.hopper.clone() {
        let s = open(loopback(&[], &[demo.zenoh_port])?).await?;
        sessions.push(s.clone());
        tasks.push(tokio::spawn(hopper(
            s,
            course,
            view.prefix.clone(),
            demo.seed,
            closing.clone(),
        )));
    }
    tracing::info!(
        "demo: {} rig(s), zenoh on tcp/127.0.0.1:{}",
        demo.rigs,
        demo.zenoh_port
    );
    let r = flatland_view::run(hub.clone(), view, Some(switch_tx), bound, async move {
        shutdown.await;
        let _ = closing_tx.send(true);
    })
    .await;
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
    }
    for s in sessions {
        let _ = s.close().await;
    }
    let _ = hub.close().await;
    Ok(r?)
}

/// The planner, while the switch is on.
async fn planner(
    hub: Session,
    mut switch: watch::Receiver<bool>,
    mut closing: watch::Receiver<bool>,
) {
    loop {
        if *closing.borrow() {
            return;
        }
        let on = *switch.borrow_and_update();
        if on {
            let mut off = switch.clone();
            let mut close = closing.clone();
            let r = flatland_server::run(
                hub.clone(),
                ServerConfig {
                    workers: 1,
                    planner_id: "demo".into(),
                    ..ServerConfig::default()
                },
                async move {
                    tokio::select! {
                        _ = off.wait_for(|on| !*on) => {}
                        _ = close.wait_for(|c| *c) => {}
                    }
                },
            )
            .await;
            match r {
                Ok(()) => tracing::info!("demo planner stopped"),
                Err(e) => {
                    tracing::error!("demo planner: {e}");
                    // Do not spin on a planner that cannot start.
                    tokio::time::sleep(Duration::from_secs(1)).await;
                }
            }
        } else {
            tokio::select! {
                _ = switch.changed() => {}
                _ = closing.changed() => {}
            }
        }
    }
}

/// One simulated rig: its bridge, its truth, a new disk when one is lost.
async fn rig(
    k: usize,
    session: Session,
    hub: Session,
    prefix: String,
    demo: DemoConfig,
    mut closing: watch::Receiver<bool>,
) {
    let name = rig_name(k);
    let cfg = BridgeConfig {
        rig: name.clone(),
        prefix: prefix.clone(),
        ..BridgeConfig::default()
    };
    let goal_key = cfg.key("goal");
    let truth_key = format!("{prefix}/sim/{name}/truth");
    // The last goal anyone set for the rig, for the next disk.
    let juggle = pb::rig::goal_from_numbers("juggle", &JUGGLE_AT, &[], 1).unwrap_or_default();
    let last_goal = Arc::new(std::sync::Mutex::new(juggle));
    let lg = Arc::clone(&last_goal);
    let _goals = hub
        .declare_subscriber(&goal_key)
        .callback(move |s| {
            if let Ok(g) = pb::rig::decode_goal(&s.payload().to_bytes()) {
                if let Ok(mut l) = lg.lock() {
                    *l = g.wire;
                }
            }
        })
        .await;
    let mut sequence = flatland_view::goal_epoch();
    for drop_number in 0u64.. {
        if *closing.borrow() {
            return;
        }
        let sim = SimConfig {
            seed: demo.seed + k as u64 + 1000 * drop_number,
            initial: [DROP_AT[0], DROP_AT[1], 0.0, 0.0, 0.0, 0.0],
            // The view needs the truth now, not its history: no samples.
            record_every: 0.0,
            ..SimConfig::default()
        };
        let rig = match SimRig::new(sim) {
            Ok(r) => r,
            Err(e) => {
                tracing::error!("demo rig {name}: {e}");
                return;
            }
        };
        let log = rig.log();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let bridge = tokio::spawn(flatland_bridge::run(
            session.clone(),
            cfg.clone(),
            rig,
            async {
                let _ = stop_rx.await;
            },
        ));
        // Once the hub sees the bridge, give it the goal.
        await_bridge(&hub, &cfg.key("alive")).await;
        sequence += 1;
        let mut goal = last_goal.lock().map(|g| g.clone()).unwrap_or_default();
        goal.sequence = sequence;
        let _ = hub.put(&goal_key, goal.encode_to_vec()).await;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        let mut lost_at = None;
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = closing.changed() => break,
            }
            let (t, disk, theta, lost) = match log.lock() {
                Ok(l) => (l.time, l.disk, l.theta, l.lost_at.is_some()),
                Err(_) => break,
            };
            let truth = pb::SimTruth {
                t,
                disk: disk.as_ref().map(pb::state_to_wire),
                theta,
            };
            let _ = session.put(&truth_key, truth.encode_to_vec()).await;
            if lost {
                let at = *lost_at.get_or_insert_with(tokio::time::Instant::now);
                if at.elapsed() >= demo.redrop_after {
                    tracing::info!("demo rig {name}: disk lost, dropping a new one");
                    break;
                }
            }
        }
        let _ = stop_tx.send(());
        let _ = bridge.await;
    }
}

/// A hopper across `course`, again and again.
async fn hopper(
    session: Session,
    course: Course,
    prefix: String,
    seed: u64,
    closing: watch::Receiver<bool>,
) {
    let opts = CourseOptions {
        seed,
        noisy: false,
        max_time: 40.0,
        node: HopperNodeConfig {
            id: "hop1".into(),
            prefix: prefix.clone(),
            ..HopperNodeConfig::default()
        },
    };
    // The hopper plans from the hub's planner: wait until it is up.
    if let Err(e) = crate::harness::wait_alive(
        &session,
        &format!("{prefix}/planner/alive/*"),
        crate::harness::BRIDGE_WAIT,
    )
    .await
    {
        tracing::warn!("demo hopper: {e}; flying anyway");
    }
    while !*closing.borrow() {
        let mut c = closing.clone();
        tokio::select! {
            r = fly_course(session.clone(), &course, &opts) => {
                if let Err(e) = r {
                    tracing::error!("demo hopper: {e}");
                    return;
                }
            }
            _ = c.wait_for(|c| *c) => return,
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}
