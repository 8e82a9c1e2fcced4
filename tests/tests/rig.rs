//! The whole loop over zenoh on loopback: an in-process planner, an
//! in-process simulated bridge (camera noise and drop-outs on), goals and
//! status over real sessions, in real time.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use flatland_bridge::BridgeConfig;
use flatland_core::DiskState;
use flatland_proto::{BatterState, RigMode};
use flatland_server::ServerConfig;
use flatland_sim::{SimConfig, SimLog, SimRig};
use prost::Message;
use tokio::sync::oneshot;

use crate::common::{Server, free_port, real_time_turn, zconfig};
use crate::sim_bridge::{
    Bridge, goal, juggle_goal, never_starved, planner_and_bridge, within_limits,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_drop_settles_into_a_juggle_within_20_bats() {
    let _turn = real_time_turn().await;
    let (_, server, bridge) = planner_and_bridge(SimConfig {
        seed: 11,
        ..SimConfig::default()
    })
    .await;
    bridge.goal(juggle_goal()).await;
    let l = bridge.until(60.0, |l| l.apexes.len() >= 20).await;
    let report = bridge.stop().await;
    server.stop().await;
    let e = l.apex_errors(35.0, 35.0);
    eprintln!("apex errors {e:.3?}; loop {report:?}");
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(e.len() >= 20, "{} apexes", e.len());
    // Settled: five apexes in a row within 1.5 cm, within the first 20 bats.
    let settled = e[..20].windows(5).position(|w| w.iter().all(|d| *d < 1.5));
    assert!(settled.is_some(), "{e:?}");
    within_limits(&l);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn from_figure_9_start_the_disk_reaches_the_goal() {
    let _turn = real_time_turn().await;
    let sim = SimConfig {
        seed: 12,
        initial: [40.0, 40.0, 0.0, 5.0, 20.0, 10.0],
        record_every: 0.002,
        ..SimConfig::default()
    };
    let (_, server, bridge) = planner_and_bridge(sim).await;
    let g = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];
    bridge.goal(goal(RigMode::Reach, g)).await;
    let tol = [1.0, 2.0, 0.1, 0.5];
    let goal_state = DiskState::from_array(g);
    let reached = |l: &SimLog| {
        l.closest_to(&goal_state, 0.0, tol)
            .is_some_and(|e| (0..4).all(|i| e[i] <= tol[i]))
    };
    let l = bridge.until(40.0, reached).await;
    bridge.stop().await;
    server.stop().await;
    let e = l.closest_to(&goal_state, 0.0, tol);
    eprintln!("closest {e:.3?} after {} bats", l.impacts.len());
    assert!(reached(&l), "closest {e:?}, lost {:?}", l.lost_why);
    within_limits(&l);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn planner_loss_is_seen_within_100_ms_the_bat_in_hand_made_and_a_new_planner_resumes() {
    let _turn = real_time_turn().await;
    let (port, server, bridge) = planner_and_bridge(SimConfig {
        seed: 13,
        ..SimConfig::default()
    })
    .await;
    bridge.goal(juggle_goal()).await;
    bridge.until(30.0, |l| l.impacts.len() >= 3).await;
    // Stop the planner mid-flight.
    let before = bridge.log();
    assert!(before.lost_at.is_none(), "{:?}", before.lost_why);
    let stopped_at = before.time;
    server.stop().await;
    let l = bridge.until(2.5, |_| false).await;
    let statuses = bridge.statuses.lock().unwrap().clone();
    let silent = |s: &&flatland_proto::RigStatus| {
        s.stamp > stopped_at && s.faults.iter().any(|f| f.contains("no plan"))
    };
    let fault = statuses
        .iter()
        .find(silent)
        .unwrap_or_else(|| panic!("no fault after {stopped_at}: {:?}", statuses.last()));
    // The batter makes the bat in hand (valid to there), then holds.
    let hold = statuses
        .iter()
        .find(|s| silent(s) && s.batter == BatterState::Hold as i32)
        .unwrap_or_else(|| panic!("no hold after {stopped_at}: {:?}", statuses.last()));
    let bats_after = l.impacts.iter().filter(|i| i.time > stopped_at).count();
    eprintln!(
        "planner silent {:.0} ms after it stopped ({:?}); held {:.0} ms after, {bats_after} bat(s) made meanwhile",
        (fault.stamp - stopped_at) * 1e3,
        fault.faults,
        (hold.stamp - stopped_at) * 1e3,
    );
    assert!(
        fault.stamp - stopped_at <= 0.1,
        "silence seen after {} s",
        fault.stamp - stopped_at
    );
    assert!(
        hold.stamp - stopped_at <= 2.5,
        "held after {} s",
        hold.stamp - stopped_at
    );
    within_limits(&l);
    // The disk drops past the held batter or lands on it; either way a new
    // planner must take over the juggle. Start one and wait for new bats.
    let bats_then = l.impacts.len();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let l = bridge
        .until(40.0, |l| l.impacts.len() >= bats_then + 9)
        .await;
    let statuses = bridge.statuses.lock().unwrap().clone();
    bridge.stop().await;
    server.stop().await;
    eprintln!(
        "after the restart: {} bats (from {bats_then}), lost {:?}, apex errors {:.2?}",
        l.impacts.len(),
        l.lost_why,
        l.apex_errors(35.0, 35.0)
    );
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(l.impacts.len() >= bats_then + 9, "no juggle after restart");
    // Back in the juggle: the last three apexes near the goal again.
    let e = l.apex_errors(35.0, 35.0);
    assert!(e[e.len() - 3..].iter().all(|d| *d < 1.5), "{e:?}");
    let resumed = statuses
        .iter()
        .any(|s| s.stamp > stopped_at + 0.1 && s.batter == BatterState::Tracking as i32);
    assert!(resumed, "the batter never tracked a plan again");
    within_limits(&l);
}

/// Clients flooding the planner's queryable with three-bat requests (the
/// most expensive it takes) as fast as it answers: the rig's loop plans on
/// its own thread from a one-deep slot, so the juggle must settle as
/// without the flood, and the bridge never holds for want of a plan.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_client_flooding_the_planner_does_not_starve_the_rig_loop() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    use flatland_client::{ClientConfig, ClientError, Planner};
    use flatland_proto as pb;

    let _turn = real_time_turn().await;
    let (port, server, bridge) = planner_and_bridge(SimConfig {
        seed: 11,
        ..SimConfig::default()
    })
    .await;
    let flood_session = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let flooding = Arc::new(AtomicBool::new(true));
    let (answered, refused) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let mut flood = Vec::new();
    for k in 0..8 {
        let p = Planner::connect(flood_session.clone(), ClientConfig::default());
        let (go, a, r) = (
            Arc::clone(&flooding),
            Arc::clone(&answered),
            Arc::clone(&refused),
        );
        flood.push(tokio::spawn(async move {
            let mut i = 0u32;
            while go.load(Ordering::Relaxed) {
                i += 1;
                let req = pb::PlanRequest {
                    bats: 3,
                    state: Some(pb::DiskState {
                        x: 40.0 + f64::from((i + k) % 7),
                        y: 40.0,
                        xd: 5.0,
                        yd: 20.0,
                        phid: 10.0,
                        ..Default::default()
                    }),
                    goal: Some(pb::DiskState {
                        x: 35.0,
                        y: 35.0,
                        phid: 2.0,
                        ..Default::default()
                    }),
                    ..Default::default()
                };
                match p.plan(&req, Duration::from_secs(2)).await {
                    Ok(_) => a.fetch_add(1, Ordering::Relaxed),
                    Err(ClientError::Rejected { .. } | ClientError::Timeout) => {
                        r.fetch_add(1, Ordering::Relaxed)
                    }
                    Err(e) => panic!("flood query: {e}"),
                };
            }
        }));
    }
    bridge.goal(juggle_goal()).await;
    let l = bridge.until(60.0, |l| l.apexes.len() >= 20).await;
    flooding.store(false, Ordering::Relaxed);
    let statuses = bridge.statuses.lock().unwrap().clone();
    let report = bridge.stop().await;
    for f in flood {
        ztimeout!(f).unwrap();
    }
    let _ = flood_session.close().await;
    server.stop().await;
    let e = l.apex_errors(35.0, 35.0);
    let (a, r) = (
        answered.load(Ordering::Relaxed),
        refused.load(Ordering::Relaxed),
    );
    eprintln!(
        "flood: {a} three-bat plans answered, {r} refused or late, over {:.1} s; apex errors {e:.3?}; loop {report:?}",
        l.time
    );
    assert!(a > 0, "the flood never reached the planner");
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(e.len() >= 20, "{} apexes", e.len());
    let settled = e[..20].windows(5).position(|w| w.iter().all(|d| *d < 1.5));
    assert!(settled.is_some(), "{e:?}");
    never_starved(&statuses);
    within_limits(&l);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_burst_of_dropped_frames_does_not_lose_the_disk() {
    let _turn = real_time_turn().await;
    let mut sim = SimConfig {
        seed: 14,
        ..SimConfig::default()
    };
    // Dark for 0.35 s in every 0.8 s from t = 4 to 12: bats fall in the dark.
    let starts: Vec<f64> = (0..10).map(|k| 4.0 + 0.8 * k as f64).collect();
    sim.camera.blackouts = starts.iter().map(|&t| [t, t + 0.35]).collect();
    let (_, server, bridge) = planner_and_bridge(sim).await;
    bridge.goal(juggle_goal()).await;
    let l = bridge.until(40.0, |l| l.time > 13.0).await;
    bridge.stop().await;
    server.stop().await;
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(l.frames_lost >= 200, "{} frames lost", l.frames_lost);
    let in_dark = l
        .impacts
        .iter()
        .filter(|i| starts.iter().any(|&s| (s..s + 0.35).contains(&i.time)))
        .count();
    let after = l.impacts.iter().filter(|i| i.time > 4.0).count();
    eprintln!(
        "{} bats, {after} after t = 4 s, {in_dark} of them in the dark; apex errors {:.2?}",
        l.impacts.len(),
        l.apex_errors(35.0, 35.0)
    );
    assert!(in_dark >= 2, "only {in_dark} bats in the dark");
    assert!(after >= 4);
    within_limits(&l);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn stop_goal_holds_and_bad_goals_change_nothing() {
    let _turn = real_time_turn().await;
    let (_, server, bridge) = planner_and_bridge(SimConfig {
        seed: 15,
        ..SimConfig::default()
    })
    .await;
    // Garbage and a NaN goal are refused by the bridge; it keeps no goal.
    ztimeout!(bridge.session.put("flatland/rig/sim/goal", vec![0xffu8; 9])).unwrap();
    let mut nan = juggle_goal();
    nan.goal.as_mut().unwrap().x = f64::NAN;
    bridge.goal(nan).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let l = bridge.log();
    assert!(l.impacts.is_empty());
    let st = bridge.statuses.lock().unwrap().last().cloned().unwrap();
    assert_eq!(st.mode, RigMode::Unspecified as i32);
    assert_eq!(st.batter, BatterState::Hold as i32);
    let report = bridge.stop().await;
    server.stop().await;
    assert_eq!(report.bad_messages, 2);
    assert_eq!(report.plans_applied, 0);
}

/// A plan as a planner would send it, for the bridge's clock `stamp`.
fn rig_plan(
    epoch: u64,
    estimate_sequence: u64,
    stamp: f64,
    bat_in: f64,
    theta: f64,
) -> flatland_proto::RigPlan {
    use flatland_proto as pb;
    pb::RigPlan {
        sequence: estimate_sequence,
        estimate_sequence,
        goal_sequence: 1,
        mode: RigMode::Juggle as i32,
        reach_bats_left: 0,
        bridge_epoch: epoch,
        pass: false,
        plan: Some(pb::Plan {
            feasible: true,
            state_stamp: stamp,
            impacts: vec![pb::Bat {
                time: bat_in,
                theta,
                theta_dot: 0.5,
                ..pb::Bat::default()
            }],
            planner_id: "test".into(),
            ..pb::Plan::default()
        }),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_bridge_never_applies_an_older_plan_after_a_newer_one() {
    let _turn = real_time_turn().await;
    // No planner: this test is the planner, sending plans out of order.
    let port = free_port();
    let peer = ztimeout!(zenoh::open(zconfig(&[port], &[]))).unwrap();
    let sim = SimConfig {
        seed: 16,
        initial: [40.0, 100.0, 0.0, 0.0, 0.0, 0.0],
        ..SimConfig::default()
    };
    let bridge = Bridge::start(&[port], sim).await;
    bridge.goal(juggle_goal()).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (now, epoch) = {
        let s = bridge.statuses.lock().unwrap();
        let last = s.last().unwrap();
        (last.stamp, last.bridge_epoch)
    };
    let put = |p: flatland_proto::RigPlan| {
        let peer = peer.clone();
        async move { ztimeout!(peer.put("flatland/rig/sim/plan", p.encode_to_vec())).unwrap() }
    };
    // Bats at 0.6 s: the disk, falling from 100 cm, is far above the
    // batter until well after (the bridge refuses a plan whose approach
    // would meet the disk early).
    put(rig_plan(epoch, 50, now, 0.6, 0.1)).await;
    tokio::time::sleep(Duration::from_millis(30)).await;
    put(rig_plan(epoch, 40, now, 0.6, -0.2)).await; // older
    put(rig_plan(epoch, 50, now, 0.6, -0.2)).await; // duplicate
    put(rig_plan(epoch, 51, now, 0.001, 0.0)).await; // its bat is already past
    put(rig_plan(epoch ^ 1, 60, now, 0.6, 0.0)).await; // another bridge run's
    ztimeout!(peer.put("flatland/rig/sim/plan", vec![1u8, 2, 3])).unwrap(); // garbage
    tokio::time::sleep(Duration::from_millis(100)).await;
    let last = bridge.statuses.lock().unwrap().last().cloned().unwrap();
    let report = bridge.stop().await;
    let _ = peer.close().await;
    // The plan in force is the first one; with no more plans the watchdog
    // holds, which does not make an older plan acceptable.
    assert_eq!(last.plan_sequence, 50, "{last:?}");
    assert_eq!(report.plans_applied, 1, "{report:?}");
    assert_eq!(report.plans_refused, 4, "{report:?}");
    assert_eq!(report.bad_messages, 1, "{report:?}");
}

/// The simulated rig behind the real rig's UDP wire: a fake vision process
/// and a fake motor driver on loopback, as a lab's processes would be.
fn udp_peers(
    sim: SimConfig,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> (
    flatland_bridge::UdpRigConfig,
    Arc<Mutex<SimLog>>,
    std::thread::JoinHandle<()>,
) {
    use flatland_bridge::Rig;
    use flatland_proto::{CameraFrame, JointReading, MotorCommand};
    use std::net::UdpSocket;
    let driver = UdpSocket::bind("127.0.0.1:0").unwrap();
    let vision = UdpSocket::bind("127.0.0.1:0").unwrap();
    driver.set_nonblocking(true).unwrap();
    // The bridge's two sockets: take free ports and hand them over.
    let camera_listen = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let motor_listen = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let cfg = flatland_bridge::UdpRigConfig {
        camera_listen,
        motor_listen,
        motor_driver: driver.local_addr().unwrap(),
        ..flatland_bridge::UdpRigConfig::default()
    };
    let mut rig = SimRig::new(sim).unwrap();
    let log = rig.log();
    let handle = std::thread::spawn(move || {
        // The lab's driver and camera are not on the test's CPU: like the
        // bridge's loop, this thread asks for SCHED_FIFO (and runs on
        // without it).
        flatland_bridge::realtime::raise_current_thread(50);
        let mut buf = [0u8; 512];
        let (mut t, mut seq, mut frame_seq) = (0.0, 0u64, 0u64);
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            t += 0.001;
            rig.wait_until(t);
            while let Ok((n, _)) = driver.recv_from(&mut buf) {
                if let Ok(c) = MotorCommand::decode(&buf[..n]) {
                    rig.command(c.torque);
                }
            }
            let j = rig.joint().unwrap();
            seq += 1;
            let r = JointReading {
                sequence: seq,
                theta: j.theta,
                theta_dot: j.theta_dot,
            };
            let _ = driver.send_to(&r.encode_to_vec(), motor_listen);
            while let Some(f) = rig.next_frame() {
                frame_seq += 1;
                let m = CameraFrame {
                    sequence: frame_seq,
                    age: rig.now() - f.stamp,
                    x: f.x,
                    y: f.y,
                    phi: f.phi,
                };
                let _ = vision.send_to(&m.encode_to_vec(), camera_listen);
            }
        }
    });
    (cfg, log, handle)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_real_rig_wire_juggles_through_fake_vision_and_driver_processes() {
    let _turn = real_time_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (udp, log, peers) = udp_peers(
        SimConfig {
            seed: 17,
            ..SimConfig::default()
        },
        Arc::clone(&stop),
    );
    let session = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let rig = flatland_bridge::UdpRig::bind(udp).unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let s = session.clone();
    let bridge = tokio::spawn(async move {
        flatland_bridge::run(s, BridgeConfig::default(), rig, async {
            let _ = rx.await;
        })
        .await
        .unwrap()
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    ztimeout!(session.put("flatland/rig/sim/goal", juggle_goal().encode_to_vec())).unwrap();
    let t0 = tokio::time::Instant::now();
    while log.lock().unwrap().apexes.len() < 6
        && log.lock().unwrap().lost_at.is_none()
        && t0.elapsed() < Duration::from_secs(30)
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let _ = tx.send(());
    let report = ztimeout!(bridge).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    peers.join().unwrap();
    let _ = session.close().await;
    server.stop().await;
    let l = log.lock().unwrap().clone();
    eprintln!(
        "over UDP: apex errors {:.2?}; {report:?}",
        l.apex_errors(35.0, 35.0)
    );
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(l.apexes.len() >= 6);
    let e = l.apex_errors(35.0, 35.0);
    assert!(e[3..].iter().all(|d| *d < 1.5), "{e:?}");
    within_limits(&l);
}

/// One planner serves a batting rig's loop and a hopper controller's
/// queries at once: the juggle settles with no hold for want of a plan,
/// and the hopper crosses the easy course on plans, neither starved.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_planner_serves_a_batting_rig_and_a_hopper_at_once() {
    use flatland_hopper::Course;
    use flatland_scenarios::course::{CourseOptions, fly_course};

    let _turn = real_time_turn().await;
    let (port, server, bridge) = planner_and_bridge(SimConfig {
        seed: 11,
        ..SimConfig::default()
    })
    .await;
    bridge.goal(juggle_goal()).await;
    let hopper = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let text = include_str!("../../examples/courses/easy.json");
    let course = Course::from_json(text).unwrap();
    let opts = CourseOptions::default();
    let h = hopper.clone();
    let hop = tokio::spawn(async move { fly_course(h, &course, &opts).await });
    let l = bridge.until(60.0, |l| l.apexes.len() >= 20).await;
    let r = tokio::time::timeout(Duration::from_secs(60), hop)
        .await
        .expect("the course run hung")
        .unwrap()
        .unwrap();
    let statuses = bridge.statuses.lock().unwrap().clone();
    bridge.stop().await;
    let _ = hopper.close().await;
    server.stop().await;
    let e = l.apex_errors(35.0, 35.0);
    eprintln!(
        "rig apex errors {e:.3?}; hopper {} hops, finished {}, falls {:?}, plans {}, fallbacks {}",
        r.hops, r.finished, r.falls, r.controller.plans, r.controller.fallbacks
    );
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    let settled = e[..20].windows(5).position(|w| w.iter().all(|d| *d < 1.5));
    assert!(settled.is_some(), "{e:?}");
    never_starved(&statuses);
    assert!(r.falls.is_empty() && r.finished, "{r:?}");
    assert!(r.footholds.iter().all(|f| f.on_stone));
    assert_eq!(r.controller.fallbacks, 0, "the hopper went without plans");
    within_limits(&l);
}
