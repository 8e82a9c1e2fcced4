//! The bridge on zenoh: the 1 kHz loop on its own thread, fed by
//! subscriber callbacks through bounded channels it only polls, and
//! publishing through a channel it only `try_send`s into. Nothing in the
//! loop waits on the network.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::Instant;

use flatland_proto::rig::{ValidGoal, ValidRigPlan, decode_goal, decode_rig_plan};
use flatland_proto::{RigGoal, RigMode};
use prost::Message;
use zenoh::Session;
use zenoh::qos::CongestionControl;

use crate::bridge::{BridgeConfig, BridgeCore};
use crate::rig::{Frame, Rig};

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BridgeError {
    /// A configuration value is out of range.
    #[error("invalid bridge config: {0}")]
    Config(String),
    /// zenoh refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
}

pub use flatland_core::stats::Spread;

/// What the loop measured, returned when the bridge stops.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LoopReport {
    /// Ticks run.
    pub ticks: u64,
    /// How the loop's thread was scheduled (`BridgeConfig::realtime_priority`).
    pub scheduling: crate::Scheduling,
    /// |wall-clock interval between ticks - the tick period|, us.
    pub tick_jitter_us: Spread,
    /// Rig time from publishing an estimate to the tick that applied the
    /// plan answering it (network both ways, planning, queueing), ms.
    pub estimate_to_plan_ms: Spread,
    /// Wall time from handing an estimate to the publisher to its plan's
    /// arrival in the subscriber callback (network both ways and the
    /// planner), us.
    pub estimate_to_plan_arrival_us: Spread,
    /// Plans applied.
    pub plans_applied: u64,
    /// Plans refused (older, past, beyond the motor, stopped).
    pub plans_refused: u64,
    /// The refusals by kind ("not newer", "past", "motor", "early
    /// contact", "stopped", "other epoch").
    pub refusals: std::collections::BTreeMap<String, u64>,
    /// Messages that did not decode or validate.
    pub bad_messages: u64,
    /// Estimates published.
    pub estimates: u64,
    /// Outgoing messages dropped because the publisher lagged.
    pub dropped_outgoing: u64,
    /// The longest the planner was silent while plans were wanted, as the
    /// watchdog counts it (loop time), ms; it holds past `plan_timeout`.
    pub longest_silence_ms: f64,
}

/// What a 1 kHz loop hands to its publishing task (encoded messages).
#[derive(Debug)]
pub enum Out {
    /// For the estimate publisher.
    Estimate(Vec<u8>),
    /// For the status publisher.
    Status(Vec<u8>),
}

/// A task that publishes what the loop hands it on `estimate` and
/// `status`, so the loop never waits on zenoh; it ends when the sender is
/// dropped.
pub fn spawn_publishing(
    estimate: zenoh::pubsub::Publisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
) -> (tokio::sync::mpsc::Sender<Out>, tokio::task::JoinHandle<()>) {
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Out>(256);
    let task = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            let r = match m {
                Out::Estimate(b) => estimate.put(b).await,
                Out::Status(b) => status.put(b).await,
            };
            if let Err(e) = r {
                tracing::warn!("publish failed: {e}");
            }
        }
    });
    (tx, task)
}

/// Run the bridge for `rig` on `session` until `shutdown` completes; then
/// brake the batter to rest, release it, and return the loop's figures.
pub async fn run<R: Rig + 'static>(
    session: Session,
    cfg: BridgeConfig,
    mut rig: R,
    shutdown: impl Future<Output = ()>,
) -> Result<LoopReport, BridgeError> {
    cfg.validate().map_err(BridgeError::Config)?;
    let bad = Arc::new(AtomicU64::new(0));
    let (plan_tx, plan_rx) = sync_channel::<(ValidRigPlan, Instant)>(64);
    let (goal_tx, goal_rx) = sync_channel::<ValidGoal>(16);
    let zerr = BridgeError::Zenoh;
    let bad_plan = Arc::clone(&bad);
    let plans = session
        .declare_subscriber(cfg.key("plan"))
        .callback(move |s| match decode_rig_plan(&s.payload().to_bytes()) {
            Ok(p) => {
                if plan_tx.try_send((p, Instant::now())).is_err() {
                    tracing::warn!("plan queue full: plan dropped");
                }
            }
            Err(e) => {
                bad_plan.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("bad plan: {e}");
            }
        })
        .await
        .map_err(zerr)?;
    let bad_goal = Arc::clone(&bad);
    let goals = session
        .declare_subscriber(cfg.key("goal"))
        .callback(move |s| match decode_goal(&s.payload().to_bytes()) {
            Ok(g) => {
                let _ = goal_tx.try_send(g);
            }
            Err(e) => {
                bad_goal.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("bad goal: {e}");
            }
        })
        .await
        .map_err(zerr)?;
    let estimate_pub = session
        .declare_publisher(cfg.key("estimate"))
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .await
        .map_err(zerr)?;
    let status_pub = session
        .declare_publisher(cfg.key("status"))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(zerr)?;
    // Presence for viewers (`flatland view`'s rig selector): up while the
    // bridge runs, gone when it stops or its link is lost. Access control
    // may refuse it; the bridge runs without it.
    let token = session
        .liveliness()
        .declare_token(cfg.key("alive"))
        .await
        .map_err(|e| tracing::warn!("no liveliness token {}: {e}", cfg.key("alive")))
        .ok();
    let (out_tx, sender) = spawn_publishing(estimate_pub, status_pub);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_loop = Arc::clone(&stop);
    let now = rig.now();
    let joint = rig.joint().unwrap_or_default();
    let core = BridgeCore::new(cfg.clone(), now, joint).map_err(BridgeError::Config)?;
    tracing::info!(rig = %cfg.rig, estimate = %cfg.key("estimate"), plan = %cfg.key("plan"), "bridge running");
    let priority = cfg
        .realtime_priority
        .unwrap_or_else(|| rig.default_realtime_priority());
    let name = format!("flatland-bridge-{}", cfg.rig);
    let handle = std::thread::Builder::new()
        .name(name.clone())
        .spawn(move || {
            let scheduling = crate::realtime::raise_current_thread_logged(priority, &name);
            let report = control_loop(&mut rig, core, &plan_rx, &goal_rx, &out_tx, &stop_loop);
            LoopReport {
                scheduling,
                ..report
            }
        })
        .map_err(|e| BridgeError::Config(format!("cannot start the loop thread: {e}")))?;
    shutdown.await;
    stop.store(true, Ordering::Relaxed);
    let mut report = tokio::task::spawn_blocking(move || handle.join())
        .await
        .ok()
        .and_then(Result::ok)
        .unwrap_or_default();
    report.bad_messages = bad.load(Ordering::Relaxed);
    let _ = plans.undeclare().await;
    let _ = goals.undeclare().await;
    if let Some(t) = token {
        let _ = t.undeclare().await;
    }
    let _ = sender.await;
    tracing::info!(rig = %cfg.rig, "bridge stopped");
    Ok(report)
}

/// The 1 kHz loop. Returns when `stop` is set, after braking to rest.
fn control_loop<R: Rig>(
    rig: &mut R,
    mut core: BridgeCore,
    plans: &Receiver<(ValidRigPlan, Instant)>,
    goals: &Receiver<ValidGoal>,
    out: &tokio::sync::mpsc::Sender<Out>,
    stop: &AtomicBool,
) -> LoopReport {
    let period = 1.0 / core.config().tick_hz;
    let mut t = rig.now();
    let mut frames: Vec<Frame> = Vec::with_capacity(8);
    let mut jitter = Vec::with_capacity(1 << 16);
    let mut latency = Vec::with_capacity(1 << 12);
    let mut arrival = Vec::with_capacity(1 << 12);
    let mut published: Vec<(u64, Instant)> = vec![(0, Instant::now()); 128];
    let mut report = LoopReport::default();
    let mut last_wall: Option<Instant> = None;
    let mut stopping_since: Option<f64> = None;
    loop {
        t += period;
        rig.wait_until(t);
        let wall = Instant::now();
        if let Some(w) = last_wall {
            let dt = wall.duration_since(w).as_secs_f64();
            core.wall_elapsed(dt);
            if jitter.len() < 1 << 22 {
                jitter.push((dt - period).abs() * 1e6);
            }
        }
        last_wall = Some(wall);
        let now = rig.now();
        if stop.load(Ordering::Relaxed) && stopping_since.is_none() {
            stopping_since = Some(now);
            let hold = flatland_proto::rig::validate_goal(&RigGoal {
                mode: RigMode::Stop as i32,
                ..RigGoal::default()
            });
            if let Ok(g) = hold {
                core.set_goal(g, now);
            }
        }
        while let Ok(g) = goals.try_recv() {
            if stopping_since.is_none() {
                core.set_goal(g, now);
            }
        }
        while let Ok((p, received)) = plans.try_recv() {
            let (seq, at) = published[(p.estimate_sequence as usize) % published.len()];
            if seq == p.estimate_sequence && arrival.len() < 1 << 20 {
                arrival.push(received.saturating_duration_since(at).as_secs_f64() * 1e6);
            }
            if core.offer_plan(&p, now).is_ok() && latency.len() < 1 << 20 {
                if let Some(sent) = core.estimate_stamp(p.estimate_sequence) {
                    latency.push((now - sent) * 1e3);
                }
            }
        }
        frames.clear();
        while let Some(f) = rig.next_frame() {
            frames.push(f);
        }
        let joint = rig.joint();
        let speed = joint.as_ref().map_or(0.0, |j| j.theta_dot.abs());
        let tick = core.tick(now, joint, frames.drain(..));
        rig.command(tick.torque);
        report.ticks += 1;
        if let Some(e) = tick.estimate {
            report.estimates += 1;
            let n = published.len();
            published[(e.sequence as usize) % n] = (e.sequence, Instant::now());
            if out.try_send(Out::Estimate(e.encode_to_vec())).is_err() {
                report.dropped_outgoing += 1;
            }
        }
        if let Some(s) = tick.status {
            if out.try_send(Out::Status(s.encode_to_vec())).is_err() {
                report.dropped_outgoing += 1;
            }
        }
        if let Some(since) = stopping_since {
            if speed < 0.01 || now - since > 1.0 {
                rig.command(0.0);
                let mut last = core.status(now, None);
                last.faults.push("bridge stopped".into());
                let _ = out.try_send(Out::Status(last.encode_to_vec()));
                break;
            }
        }
    }
    let (applied, refused) = core.counts();
    report.plans_applied = applied;
    report.plans_refused = refused;
    report.refusals = core
        .refusals()
        .iter()
        .map(|(k, v)| ((*k).to_string(), *v))
        .collect();
    report.longest_silence_ms = core.longest_silence() * 1e3;
    report.tick_jitter_us = Spread::of(jitter);
    report.estimate_to_plan_ms = Spread::of(latency);
    report.estimate_to_plan_arrival_us = Spread::of(arrival);
    report
}
