//! The hopper controller on zenoh.
//!
//! [`run_hopper`] drives any [`HopperRobot`] (`flatland_sim::HopperSim`,
//! or a lab's own robot through the same five calls) from a 1 kHz loop on a
//! thread of its own; plan requests go to `<prefix>/planner/plan` from
//! tokio tasks, so a slow planner never holds the loop, and answers come
//! back through a channel the loop drains every tick. The controller
//! publishes `<prefix>/hopper/<id>/estimate` (every estimate) and
//! `.../status` (each touchdown, each change, and at 10 Hz), both with
//! congestion control `Drop`.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use flatland_client::{ClientConfig, Planner};
use flatland_core::hopper::Terrain;
use flatland_proto as pb;
use prost::Message;
use serde::Serialize;
use zenoh::Session;
use zenoh::qos::CongestionControl;

use flatland_bridge::{Out, Spread, realtime, spawn_publishing};

use crate::controller::{Aim, HopController, HopControllerConfig, HopGoal};
use crate::{BodyEstimate, HopperError};

/// What a hopper gives its controller.
pub trait HopperRobot: Send + 'static {
    /// Its clock, s.
    fn now(&self) -> f64;
    /// Block until its clock reads `t` (a real robot: sleep; the
    /// simulator: integrate).
    fn wait_until(&mut self, t: f64);
    /// The leg's measured angle, rad.
    fn leg_angle(&self) -> f64;
    /// Command the leg's angle and the cocking for the next touchdown.
    fn command(&mut self, alpha: f64, restitution: f64);
    /// The next state estimate delivered, if any.
    fn next_estimate(&mut self) -> Option<BodyEstimate>;
    /// The next foot-switch closing (a touchdown's time), if any.
    fn next_contact(&mut self) -> Option<f64>;
    /// The loop thread's `SCHED_FIFO` priority when the config names none:
    /// 50 for a robot (its physics does not wait for the loop); the
    /// simulator says 0, as the batter's simulated rigs do
    /// ([`flatland_bridge::Rig::default_realtime_priority`]).
    fn default_realtime_priority(&self) -> u8 {
        50
    }
}

/// The node's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct HopperNodeConfig {
    /// Key prefix, as the planner's.
    pub prefix: String,
    /// This hopper's id in its keys.
    pub id: String,
    /// The controller.
    pub controller: HopControllerConfig,
    /// Loop rate, Hz.
    pub tick_hz: f64,
    /// The loop thread's `SCHED_FIFO` priority (0: normal; none: the
    /// robot's, [`HopperRobot::default_realtime_priority`]), as the
    /// batter's [`flatland_bridge::BridgeConfig::realtime_priority`].
    pub realtime_priority: Option<u8>,
}

impl Default for HopperNodeConfig {
    fn default() -> Self {
        Self {
            prefix: "flatland".into(),
            id: "hopper1".into(),
            controller: HopControllerConfig::default(),
            tick_hz: 1000.0,
            realtime_priority: None,
        }
    }
}

/// What the controller did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct HopperNodeReport {
    /// Touchdowns seen by the foot switch.
    pub touchdowns: u64,
    /// Flights flown on a plan.
    pub plans: u64,
    /// Flights flown on the fallback.
    pub fallbacks: u64,
    /// From the estimate a request was made from (a retry: the flight's
    /// first request's) to the plan in hand,
    /// hopper time, ms (plans taken only).
    pub estimate_to_plan_ms: Spread,
    /// Answers that came after their flight had its commands.
    pub late: u64,
    /// Refused requests asked again with a stop first.
    pub retries: u64,
    /// Requests that failed (timeouts, refusals): how many of each.
    pub errors: std::collections::BTreeMap<String, u64>,
    /// For each flight, the stone the course wanted (None: not a course).
    pub wanted_stones: Vec<(u64, Option<usize>)>,
    /// Where each flight was to put the foot, from its plan or fallback.
    pub aims: Vec<Aim>,
    /// Whether the controller believed the course finished.
    pub finished: bool,
}

type Answer = (u64, f64, Result<pb::Plan, String>);

/// Run the controller on `robot` until `shutdown` completes.
pub async fn run_hopper<R: HopperRobot>(
    session: Session,
    cfg: HopperNodeConfig,
    mut robot: R,
    terrain: Terrain,
    params: flatland_core::hopper::HopperParams,
    goal: HopGoal,
    shutdown: impl Future<Output = ()>,
) -> Result<HopperNodeReport, HopperError> {
    if !(cfg.tick_hz.is_finite() && cfg.tick_hz > 0.0) || cfg.id.is_empty() {
        return Err(HopperError::Config(
            "tick_hz must be > 0 and the id not empty".into(),
        ));
    }
    realtime::check_priority(cfg.realtime_priority).map_err(HopperError::Config)?;
    let zerr = HopperError::Zenoh;
    let key = |what: &str| format!("{}/hopper/{}/{what}", cfg.prefix, cfg.id);
    let estimate_pub = session
        .declare_publisher(key("estimate"))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(zerr)?;
    let status_pub = session
        .declare_publisher(key("status"))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(zerr)?;
    let planner = Arc::new(Planner::connect(
        session.clone(),
        ClientConfig {
            prefix: cfg.prefix.clone(),
            ..ClientConfig::default()
        },
    ));
    // Presence for viewers, as the rig bridge's (`node::run`).
    let token = session
        .liveliness()
        .declare_token(key("alive"))
        .await
        .map_err(|e| tracing::warn!("no liveliness token {}: {e}", key("alive")))
        .ok();
    let (out_tx, sender) = spawn_publishing(estimate_pub, status_pub);
    let (ask_tx, mut ask_rx) = tokio::sync::mpsc::channel::<(u64, f64, pb::PlanRequest, f64)>(16);
    let (answer_tx, answer_rx) = mpsc::channel::<Answer>();
    let asker = tokio::spawn(async move {
        while let Some((flight, stamp, req, deadline)) = ask_rx.recv().await {
            let (p, tx) = (Arc::clone(&planner), answer_tx.clone());
            tokio::spawn(async move {
                let wait = Duration::from_secs_f64(deadline.max(0.002));
                let r = p.plan(&req, wait).await.map_err(|e| e.to_string());
                let _ = tx.send((flight, stamp, r));
            });
        }
    });
    let ctrl = HopController::new(
        cfg.controller.clone(),
        params,
        terrain,
        goal,
        robot.leg_angle(),
    );
    let stop = Arc::new(AtomicBool::new(false));
    let stop_loop = Arc::clone(&stop);
    let period = 1.0 / cfg.tick_hz;
    let priority = cfg
        .realtime_priority
        .unwrap_or_else(|| robot.default_realtime_priority());
    let name = format!("flatland-hop-{}", cfg.id);
    let handle = std::thread::Builder::new()
        .name(name.clone())
        .spawn(move || {
            realtime::raise_current_thread_logged(priority, &name);
            hop_loop(
                &mut robot, ctrl, period, &ask_tx, &answer_rx, &out_tx, &stop_loop,
            )
        })
        .map_err(HopperError::Thread)?;
    shutdown.await;
    stop.store(true, Ordering::Relaxed);
    let report = tokio::task::spawn_blocking(move || handle.join())
        .await
        .ok()
        .and_then(Result::ok)
        .unwrap_or_default();
    asker.abort();
    if let Some(t) = token {
        let _ = t.undeclare().await;
    }
    let _ = sender.await;
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn hop_loop<R: HopperRobot>(
    robot: &mut R,
    mut ctrl: HopController,
    period: f64,
    asks: &tokio::sync::mpsc::Sender<(u64, f64, pb::PlanRequest, f64)>,
    answers: &mpsc::Receiver<Answer>,
    out: &tokio::sync::mpsc::Sender<Out>,
    stop: &AtomicBool,
) -> HopperNodeReport {
    let mut report = HopperNodeReport::default();
    let mut latency = Vec::new();
    let mut t = robot.now();
    let (mut est_seq, mut status_seq) = (0u64, 0u64);
    let mut last_status = f64::NEG_INFINITY;
    let mut shown = None;
    while !stop.load(Ordering::Relaxed) {
        t += period;
        robot.wait_until(t);
        let now = robot.now();
        let mut changed = false;
        while let Some(tc) = robot.next_contact() {
            ctrl.on_contact(tc);
            changed = true;
        }
        while let Some(est) = robot.next_estimate() {
            est_seq += 1;
            let msg = pb::HopperEstimate {
                sequence: est_seq,
                stamp: est.stamp,
                state: Some(pb::state_to_wire(&est.state)),
                leg_angle: robot.leg_angle(),
                touchdowns: ctrl.flight(),
            };
            let _ = out.try_send(Out::Estimate(msg.encode_to_vec()));
            if let Some(ask) = ctrl.on_estimate(est, now) {
                if asks
                    .try_send((ask.flight, est.stamp, ask.request, ask.deadline))
                    .is_err()
                {
                    *report
                        .errors
                        .entry("request queue full".into())
                        .or_default() += 1;
                }
            }
        }
        while let Ok((flight, stamp, r)) = answers.try_recv() {
            match r {
                Ok(plan) => {
                    if ctrl.on_plan(flight, &plan) {
                        latency.push((now - stamp) * 1e3);
                        changed = true;
                    } else {
                        report.late += 1;
                    }
                }
                Err(e) => {
                    *report.errors.entry(e).or_default() += 1;
                    if let Some(ask) = ctrl.on_refused(flight, now) {
                        if asks
                            .try_send((ask.flight, stamp, ask.request, ask.deadline))
                            .is_err()
                        {
                            *report
                                .errors
                                .entry("request queue full".into())
                                .or_default() += 1;
                        } else {
                            report.retries += 1;
                        }
                    }
                }
            }
        }
        let c = ctrl.tick(now, robot.leg_angle());
        robot.command(c.alpha, c.restitution);
        let counts = ctrl.counts();
        if shown != Some(counts) {
            shown = Some(counts);
            changed = true;
        }
        if changed || now - last_status >= 0.1 {
            last_status = now;
            status_seq += 1;
            let s = ctrl.status(now, status_seq, false);
            let _ = out.try_send(Out::Status(s.encode_to_vec()));
        }
    }
    let (plans, fallbacks) = ctrl.counts();
    report.touchdowns = ctrl.flight();
    report.plans = plans;
    report.fallbacks = fallbacks;
    report.estimate_to_plan_ms = Spread::of(latency);
    report.wanted_stones = ctrl.wanted_stones().to_vec();
    report.aims = ctrl.aims().to_vec();
    report.finished = ctrl.finished();
    report
}
