//! The network between the workstation and the rig, faulted: the rig's
//! zenoh session reaches the planner through a TCP proxy of our own
//! ([`proxy`]: delay, jitter, bandwidth, stalls, cuts), in real time.
//!
//! Every session is on 127.0.0.1 with multicast scouting off and the
//! product's link settings (500 ms lease, reconnection within a second),
//! every test takes its own free ports, and every await is under a timeout.
//! Run with `-- --nocapture` for the figures.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[macro_use]
#[allow(dead_code)]
#[path = "common.rs"]
mod common;
#[allow(dead_code)]
#[path = "proxy.rs"]
mod proxy;
#[allow(dead_code)]
#[path = "sim_bridge.rs"]
mod sim_bridge;

use std::time::{Duration, Instant};

use flatland_bridge::{BridgeConfig, LoopReport};
use flatland_core::DiskState;
use flatland_proto::{BatterState, RigMode, RigStatus};
use flatland_server::ServerConfig;
use flatland_sim::{SimConfig, SimLog};

use common::{Server, free_port, real_time_turn, zconfig};
use proxy::Proxy;
use sim_bridge::{Bridge, goal, juggle_goal, within_limits};

/// The simulation's seed: `default`, or `FLATLAND_FAULT_SEED` to measure
/// the same faults over other runs.
fn seed(default: u64) -> u64 {
    std::env::var("FLATLAND_FAULT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A session config with the product's link settings: `flatland`'s 500 ms
/// lease (4 keep-alives) and a reconnection retried every 250 ms to 1 s.
fn link_config(listen: &[u16], connect: &[u16]) -> zenoh::Config {
    let mut c = zconfig(listen, connect);
    c.insert_json5("transport/link/tx/lease", "500").unwrap();
    c.insert_json5("transport/link/tx/keep_alive", "4").unwrap();
    c.insert_json5(
        "connect/retry",
        "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }",
    )
    .unwrap();
    c
}

/// A planner, a proxy in front of it, and a simulated bridge that reaches
/// the planner only through the proxy.
struct Rig {
    server: Server,
    proxy: Proxy,
    bridge: Bridge,
}

impl Rig {
    async fn start(sim: SimConfig) -> Self {
        let port = free_port();
        let server = Server::start_on(link_config(&[port], &[]), ServerConfig::default()).await;
        let proxy = Proxy::start(port).await;
        let bridge = Bridge::start_on(
            link_config(&[], &[proxy.port]),
            sim,
            BridgeConfig::default(),
        )
        .await;
        Self {
            server,
            proxy,
            bridge,
        }
    }

    async fn stop(self) -> (LoopReport, Vec<(Instant, RigStatus)>) {
        let statuses = self.bridge.statuses_timed();
        let r = self.bridge.stop().await;
        self.server.stop().await;
        drop(self.proxy);
        (r, statuses)
    }
}

/// Statuses showing a hold for want of a plan.
fn holds(statuses: &[(Instant, RigStatus)]) -> Vec<Instant> {
    statuses
        .iter()
        .filter(|(_, s)| s.faults.iter().any(|f| f.contains("no plan")))
        .map(|(t, _)| *t)
        .collect()
}

/// Nothing stale: the plan each status shows the bridge running answered an
/// estimate no older than the one before.
fn in_order(statuses: &[(Instant, RigStatus)]) {
    let seq: Vec<u64> = statuses.iter().map(|(_, s)| s.plan_sequence).collect();
    assert!(
        seq.windows(2).all(|w| w[1] >= w[0]),
        "a plan older than the one before it was applied: {seq:?}"
    );
}

/// Mean and largest apex error (cm) over the apexes after the first five.
fn settled_errors(l: &SimLog) -> (f64, f64, usize) {
    let e = l.apex_errors(35.0, 35.0);
    let tail: Vec<f64> = e.iter().skip(5).copied().collect();
    if tail.is_empty() {
        return (f64::NAN, f64::NAN, 0);
    }
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    (mean, tail.iter().copied().fold(0.0, f64::max), tail.len())
}

/// The juggle from the drop with 0, 5, 20 and 50 ms one way, and 20 ms with
/// 10 ms of jitter: 15 apexes each. Up to 20 ms (with jitter too) it
/// settles as on loopback, with no hold once plans flow (and none at all
/// while the slowest round trip stays under the 60 ms watchdog); at 50 ms
/// it still juggles, and holds only at the start, waiting one round trip
/// for the first plan.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_juggle_under_delay_and_jitter() {
    let _turn = real_time_turn().await;
    let cases = [(0u64, 0u64), (5, 0), (20, 0), (20, 10), (50, 0)];
    let mut failures = Vec::new();
    for (delay, jitter) in cases {
        let rig = Rig::start(SimConfig {
            seed: seed(21),
            ..SimConfig::default()
        })
        .await;
        rig.proxy.set(|f| {
            f.delay = Duration::from_millis(delay);
            f.jitter = Duration::from_millis(jitter);
        });
        rig.bridge.goal(juggle_goal()).await;
        let l = rig.bridge.until(40.0, |l| l.apexes.len() >= 15).await;
        let (r, statuses) = rig.stop().await;
        let (mean, max, n) = settled_errors(&l);
        let held = holds(&statuses).len();
        // After the first plan was applied: the start waits one round trip
        // for it, and past 60 ms that is a hold before any plan.
        let first = statuses
            .iter()
            .find(|(_, s)| s.plans_applied > 0)
            .map(|(t, _)| *t);
        let held_after = first.map_or(held, |f| {
            holds(&statuses).iter().filter(|t| **t > f).count()
        });
        let e = l.apex_errors(35.0, 35.0);
        eprintln!(
            "delay {delay} ms jitter {jitter} ms: {} apexes, after the 5th mean {mean:.2} cm max {max:.2} cm over {n}; holds (statuses) {held}, after the first plan {held_after}; plans applied {}, refused {:?}; estimate to plan p50 {:.1} ms p99 {:.1} ms; longest silence {:.0} ms; lost {:?}",
            e.len(),
            r.plans_applied,
            r.refusals,
            r.estimate_to_plan_ms.p50,
            r.estimate_to_plan_ms.p99,
            r.longest_silence_ms,
            l.lost_why
        );
        in_order(&statuses);
        within_limits(&l);
        if l.lost_at.is_some() {
            failures.push(format!("{delay}+-{jitter} ms: lost ({:?})", l.lost_why));
        } else if held_after > 0 {
            failures.push(format!(
                "{delay}+-{jitter} ms: {held_after} holds after the first plan"
            ));
        } else if delay <= 20 {
            let settled = e.len() >= 15 && e[..15].windows(5).any(|w| w.iter().all(|d| *d < 1.5));
            // Before the first plan the bridge waits one round trip; when
            // the slowest round trip (both ways at delay + jitter, and a few
            // ms to plan) can pass the 60 ms watchdog, a hold there is the
            // watchdog doing its work, not a fault of the link (20 +- 10 ms:
            // up to 65 ms, held once in one run of three).
            let slowest_ms = 2 * (delay + jitter) + 5;
            let start_hold_allowed = slowest_ms > 60;
            if !settled || (held > 0 && !start_hold_allowed) {
                failures.push(format!("{delay}+-{jitter} ms: {e:.2?}, {held} holds"));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// The first status after `t` that satisfies `f`, as time after `t`.
fn first_after(
    statuses: &[(Instant, RigStatus)],
    t: Instant,
    f: impl Fn(&RigStatus) -> bool,
) -> Option<Duration> {
    statuses
        .iter()
        .find(|(at, s)| *at > t && f(s))
        .map(|(at, _)| at.duration_since(t))
}

fn holding(s: &RigStatus) -> bool {
    s.faults.iter().any(|f| f.contains("no plan"))
}

fn tracking(s: &RigStatus) -> bool {
    s.batter == BatterState::Tracking as i32 && !holding(s)
}

/// Wait up to `limit` for the bridge to track plans after `t`; how long
/// after `t` it did.
async fn tracking_again(bridge: &Bridge, t: Instant, limit: Duration) -> Option<Duration> {
    let t1 = tokio::time::Instant::now();
    loop {
        let back = first_after(&bridge.statuses_timed(), t, tracking);
        if back.is_some() || t1.elapsed() >= limit {
            return back;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Figure 9's reach from its start state with 0 and 20 ms one way.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_figure_9_reach_at_0_and_20_ms() {
    let _turn = real_time_turn().await;
    let g = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];
    let tol = [1.0, 2.0, 0.1, 0.5];
    let goal_state = DiskState::from_array(g);
    let reached = |l: &SimLog| {
        l.closest_to(&goal_state, 0.0, tol)
            .is_some_and(|e| (0..4).all(|i| e[i] <= tol[i]))
    };
    let mut failures = Vec::new();
    for delay in [0u64, 20] {
        let rig = Rig::start(SimConfig {
            seed: 12,
            initial: [40.0, 40.0, 0.0, 5.0, 20.0, 10.0],
            record_every: 0.002,
            ..SimConfig::default()
        })
        .await;
        rig.proxy.set(|f| f.delay = Duration::from_millis(delay));
        let t0 = Instant::now();
        rig.bridge.goal(goal(RigMode::Reach, g)).await;
        let l = rig.bridge.until(40.0, reached).await;
        let took = t0.elapsed();
        let (r, statuses) = rig.stop().await;
        let e = l.closest_to(&goal_state, 0.0, tol);
        eprintln!(
            "reach at {delay} ms: met {} after {:.1} s and {} bats, closest {e:.3?}; refused {:?}",
            reached(&l),
            took.as_secs_f64(),
            l.impacts.len(),
            r.refusals
        );
        in_order(&statuses);
        within_limits(&l);
        if !reached(&l) {
            failures.push(format!("{delay} ms: closest {e:?}, lost {:?}", l.lost_why));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// Stalls of 0.3 s and 2 s mid-juggle (bytes held, sockets open): the
/// bridge sees the planner silent within the watchdog's 60 ms plus an
/// estimate period, makes the bat in hand and holds if the stall outlasts
/// it, torque and speed stay within limits, and plans are tracked again
/// after each stall. A 2 s stall outlasts the 500 ms lease: zenoh drops the link
/// and connects again once the bytes flow.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn stalls_hold_the_batter_and_the_rig_recovers() {
    let _turn = real_time_turn().await;
    let rig = Rig::start(SimConfig {
        seed: seed(22),
        ..SimConfig::default()
    })
    .await;
    rig.bridge.goal(juggle_goal()).await;
    rig.bridge.until(30.0, |l| l.apexes.len() >= 6).await;
    let mut report = Vec::new();
    for stall in [0.3, 2.0] {
        // Start the stall just after a bat, so the disk is in the air.
        let n = rig.bridge.log().impacts.len();
        rig.bridge.until(5.0, |l| l.impacts.len() > n).await;
        let t0 = Instant::now();
        rig.proxy.set(|f| f.stalled = true);
        tokio::time::sleep(Duration::from_secs_f64(stall)).await;
        rig.proxy.set(|f| f.stalled = false);
        let ended = Instant::now();
        tracking_again(&rig.bridge, ended, Duration::from_secs(10)).await;
        let s = rig.bridge.statuses_timed();
        let hold = first_after(&s, t0, holding);
        let still = first_after(&s, t0, |s| s.batter == BatterState::Hold as i32);
        let back = first_after(&s, ended, tracking);
        report.push((stall, hold, back));
        eprintln!(
            "stall {stall} s: planner silent after {hold:?}, batter held after {still:?}, tracking again {back:?} after it ended"
        );
    }
    let l = rig.bridge.log();
    let (_, statuses) = rig.stop().await;
    in_order(&statuses);
    within_limits(&l);
    for (stall, hold, back) in report {
        assert!(
            // plan_timeout (60 ms) plus an estimate period, with room for
            // a loaded machine's scheduling.
            hold.is_some_and(|d| d < Duration::from_millis(200)),
            "stall {stall}: hold {hold:?}"
        );
        assert!(
            back.is_some_and(|d| d < Duration::from_secs(3)),
            "stall {stall}: tracking again {back:?}"
        );
    }
}

/// A cut of 5 s (both sockets closed, new connections closed at once):
/// a client querying through the same link gets a typed error within its
/// deadline; after the cut the bridge and the planner find each other
/// again without a restart, and plans are tracked again.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_cut_fails_queries_in_time_and_the_link_comes_back() {
    use flatland_client::{ClientConfig, ClientError, Planner};
    use flatland_proto as pb;
    let _turn = real_time_turn().await;
    let rig = Rig::start(SimConfig {
        seed: seed(23),
        ..SimConfig::default()
    })
    .await;
    let client_session = ztimeout!(zenoh::open(link_config(&[], &[rig.proxy.port]))).unwrap();
    let planner = Planner::connect(client_session.clone(), ClientConfig::default());
    let req = pb::PlanRequest {
        bats: 1,
        state: Some(pb::DiskState {
            x: 15.0,
            y: 60.0,
            ..Default::default()
        }),
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    };
    let deadline = Duration::from_millis(500);
    ztimeout!(planner.plan(&req, Duration::from_secs(5))).unwrap();
    rig.bridge.goal(juggle_goal()).await;
    rig.bridge.until(30.0, |l| l.apexes.len() >= 5).await;
    let cut_at = Instant::now();
    rig.proxy.cut(true);
    let mut during = Vec::new();
    while cut_at.elapsed() < Duration::from_millis(4500) {
        let t = Instant::now();
        let r = planner.plan(&req, deadline).await;
        during.push((t.elapsed(), r));
    }
    while cut_at.elapsed() < Duration::from_secs(5) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    rig.proxy.cut(false);
    let ended = Instant::now();
    let back = tracking_again(&rig.bridge, ended, Duration::from_secs(15)).await;
    let answered_after = planner.plan(&req, Duration::from_secs(5)).await.is_ok();
    // The juggle takes the disk up again from its bounces on the held
    // batter: five apexes in a row within 1.5 cm of the goal.
    let apexes_at = rig.bridge.log().apexes.len();
    let resettled = |l: &SimLog| {
        let e = l.apex_errors(35.0, 35.0);
        e.len() >= apexes_at + 5
            && e[apexes_at..]
                .windows(5)
                .any(|w| w.iter().all(|d| *d < 1.5))
    };
    let l = rig.bridge.until(30.0, resettled).await;
    let _ = client_session.close().await;
    let statuses = rig.bridge.statuses_timed();
    let hold = first_after(&statuses, cut_at, holding);
    let (_, statuses) = rig.stop().await;
    let slowest = during.iter().map(|(d, _)| *d).max();
    let kinds: std::collections::BTreeMap<String, usize> =
        during.iter().fold(Default::default(), |mut m, (_, r)| {
            let k = match r {
                Ok(_) => "answered".to_string(),
                Err(e) => format!("{e:?}")
                    .split(['(', ' ', '{'])
                    .next()
                    .unwrap()
                    .to_string(),
            };
            *m.entry(k).or_default() += 1;
            m
        });
    eprintln!(
        "cut 5 s: planner silent after {hold:?}; {} queries during it: {kinds:?}, slowest {slowest:?}; tracking again {back:?} after it; a query after it answered: {answered_after}; apex errors after it {:.2?}",
        during.len(),
        &l.apex_errors(35.0, 35.0)[apexes_at.min(l.apexes.len())..]
    );
    in_order(&statuses);
    within_limits(&l);
    assert!(!during.is_empty());
    for (took, r) in &during {
        assert!(
            matches!(r, Err(ClientError::Timeout | ClientError::NoPlanner(_))),
            "{r:?}"
        );
        assert!(*took < deadline + Duration::from_millis(50), "{took:?}");
    }
    assert!(
        hold.is_some_and(|d| d < Duration::from_millis(200)),
        "{hold:?}"
    );
    assert!(back.is_some_and(|d| d < Duration::from_secs(5)), "{back:?}");
    assert!(answered_after);
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(
        resettled(&l),
        "the juggle did not settle again: {:.2?}",
        &l.apex_errors(35.0, 35.0)[apexes_at..]
    );
}

/// The router the rig and the planner meet through, closed and opened
/// again on the same port while the rig juggles: plans flow again once
/// both have reconnected.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restarted_router_is_found_again() {
    let _turn = real_time_turn().await;
    if std::env::var_os("FLATLAND_DEBUG_FAULTS").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(
                "info,zenoh=warn,flatland_server=debug",
            ))
            .try_init();
    }
    let rport = free_port();
    let router_config = || {
        let mut c = link_config(&[rport], &[]);
        c.insert_json5("mode", "\"router\"").unwrap();
        c
    };
    // Nodes are zenoh clients of the router, as in deploy/ (peers behind
    // a router did not reach each other here at all).
    let client_config = || {
        let mut c = link_config(&[], &[rport]);
        c.insert_json5("mode", "\"client\"").unwrap();
        c
    };
    let router = ztimeout!(zenoh::open(router_config())).unwrap();
    let server = Server::start_on(client_config(), ServerConfig::default()).await;
    let bridge = Bridge::start_on(
        client_config(),
        SimConfig {
            seed: seed(24),
            ..SimConfig::default()
        },
        BridgeConfig::default(),
    )
    .await;
    bridge.goal(juggle_goal()).await;
    bridge.until(30.0, |l| l.apexes.len() >= 5).await;
    let down = Instant::now();
    ztimeout!(router.close()).unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let up = Instant::now();
    let router = ztimeout!(zenoh::open(router_config())).unwrap();
    let back = tracking_again(&bridge, up, Duration::from_secs(15)).await;
    let at = bridge.log().apexes.len();
    let l = bridge.until(15.0, |l| l.apexes.len() >= at + 3).await;
    let statuses = bridge.statuses_timed();
    let hold = first_after(&statuses, down, holding);
    let still = first_after(&statuses, down, |s| s.batter == BatterState::Hold as i32);
    bridge.stop().await;
    server.stop().await;
    let _ = router.close().await;
    eprintln!(
        "router down 0.5 s: planner silent after {hold:?}, batter held after {still:?}; tracking again {back:?} after it came back; apexes {at} -> {}",
        l.apexes.len()
    );
    if std::env::var_os("FLATLAND_DEBUG_FAULTS").is_some() {
        eprintln!("up {:?} after down", up.duration_since(down));
        for (t, s) in statuses.iter().filter(|(t, _)| *t > down) {
            eprintln!(
                "{:7.3} {:?} bats {} {:?}",
                t.duration_since(down).as_secs_f64(),
                s.batter,
                s.bats,
                s.faults
            );
        }
        eprintln!(
            "impacts {:?}",
            l.impacts.iter().map(|i| i.time).collect::<Vec<_>>()
        );
        eprintln!("apexes {:?}", l.apexes);
    }
    in_order(&statuses);
    within_limits(&l);
    assert!(back.is_some_and(|d| d < Duration::from_secs(5)), "{back:?}");
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(l.apexes.len() >= at + 3, "the juggle did not resume");
}
