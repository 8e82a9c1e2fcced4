//! Several `flatland serve` processes share the load: each query is
//! computed by one planner, a stream stays on its planner (warm) and moves
//! when that planner is killed, and a rig's loop runs on one planner and
//! is taken over when it dies. One is killed with SIGKILL under load: no
//! query may fail, the client carries every query to a live planner within
//! its deadline.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Proc as Serve, free_port, signal};

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, Planner};
use flatland_proto as pb;

/// The rig's loop runs in real time: its test takes this for writing and
/// runs alone; the others (one of them loads both cores with queries) take
/// it for reading and run together. Under the full suite the rig once made
/// no bat in 4 s beside the load test (stop 35's CI run of 9d7ed3e).
static MACHINE: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

fn request(x: f64) -> pb::PlanRequest {
    pb::PlanRequest {
        bats: 1,
        state: Some(pb::DiskState {
            x,
            y: 60.0,
            ..Default::default()
        }),
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// `n` `flatland serve` processes on free ports, one worker each, and a
/// client session connected to all of them (with link lease `lease_ms`,
/// or zenoh's default), returned once it sees all `n` planners alive.
async fn planners_and_client(
    n: usize,
    lease_ms: Option<u64>,
) -> (Vec<Serve>, zenoh::Session, Planner) {
    let ports: Vec<u16> = (0..n).map(|_| free_port()).collect();
    let planners = spawn_planners(&ports, false);
    let (session, planner) = client_of(&ports, lease_ms, n).await;
    (planners, session, planner)
}

/// `flatland serve --id p<i> --workers 1` on each port; with `mesh`,
/// planner i also connects to planners 0..i (so they see each other's
/// liveliness, as behind a router).
fn spawn_planners(ports: &[u16], mesh: bool) -> Vec<Serve> {
    ports
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut args: Vec<String> = [
                "serve",
                "--listen",
                &format!("tcp/127.0.0.1:{p}"),
                "--workers",
                "1",
                "--id",
                &format!("p{i}"),
            ]
            .iter()
            .map(|s| (*s).to_string())
            .collect();
            if mesh {
                for q in &ports[..i] {
                    args.extend(["--connect".into(), format!("tcp/127.0.0.1:{q}")]);
                }
            }
            Serve(
                Command::new(env!("CARGO_BIN_EXE_flatland"))
                    .args(&args)
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect()
}

/// A client session connected to every port, returned once it sees `n`
/// planners alive.
async fn client_of(ports: &[u16], lease_ms: Option<u64>, n: usize) -> (zenoh::Session, Planner) {
    let mut c = zenoh::Config::default();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    if let Some(ms) = lease_ms {
        c.insert_json5("transport/link/tx/lease", &ms.to_string())
            .unwrap();
    }
    let eps: Vec<String> = ports
        .iter()
        .map(|p| format!("\"tcp/127.0.0.1:{p}\""))
        .collect();
    c.insert_json5("connect/endpoints", &format!("[{}]", eps.join(",")))
        .unwrap();
    c.insert_json5("connect/timeout_ms", "10000").unwrap();
    let session = tokio::time::timeout(Duration::from_secs(20), zenoh::open(c))
        .await
        .unwrap()
        .unwrap();
    let planner = Planner::connect(session.clone(), ClientConfig::default());
    let t0 = Instant::now();
    while planner.planners().await.unwrap().len() < n {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "planners never came up"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    (session, planner)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_query_survives_a_planner_killed_under_load() {
    let _shared = MACHINE.read().await;
    let (mut planners, session, planner) = planners_and_client(3, None).await;
    let answered = Arc::new(AtomicU64::new(0));
    let failed = Arc::new(AtomicU64::new(0));
    let worst = Arc::new(AtomicU64::new(0));
    let deadline = Duration::from_secs(2);
    let mut tasks = Vec::new();
    for k in 0..4 {
        let (p, a, f, w) = (
            planner.clone(),
            Arc::clone(&answered),
            Arc::clone(&failed),
            Arc::clone(&worst),
        );
        tasks.push(tokio::spawn(async move {
            for i in 0..150 {
                let t = Instant::now();
                match p
                    .plan(&request(10.0 + ((k * 150 + i) % 50) as f64), deadline)
                    .await
                {
                    Ok(_) => a.fetch_add(1, Ordering::Relaxed),
                    Err(e) => {
                        eprintln!("query failed: {e}");
                        f.fetch_add(1, Ordering::Relaxed)
                    }
                };
                w.fetch_max(t.elapsed().as_micros() as u64, Ordering::Relaxed);
            }
        }));
    }
    while answered.load(Ordering::Relaxed) < 150 {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let killed_at = Instant::now();
    planners[1].0.kill().unwrap(); // SIGKILL
    let _ = planners[1].0.wait();
    // Liveliness shows the loss quickly (the link closes at once on loopback).
    let mut seen_loss = None;
    while killed_at.elapsed() < Duration::from_secs(5) {
        if planner.planners().await.unwrap().len() == 2 {
            seen_loss = Some(killed_at.elapsed());
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    for t in tasks {
        tokio::time::timeout(Duration::from_secs(60), t)
            .await
            .unwrap()
            .unwrap();
    }
    let (a, f) = (
        answered.load(Ordering::Relaxed),
        failed.load(Ordering::Relaxed),
    );
    eprintln!(
        "answered {a} of 600, failed {f}, slowest {} ms, loss seen after {:?}",
        worst.load(Ordering::Relaxed) / 1000,
        seen_loss
    );
    let _ = session.close().await;
    assert_eq!(f, 0, "queries failed");
    assert_eq!(a, 600);
    assert!(
        seen_loss.is_some_and(|d| d < Duration::from_secs(1)),
        "{seen_loss:?}"
    );
}

/// A planner that freezes (SIGSTOP: its links stay open, so only the
/// lease can tell) is seen gone through liveliness within about the lease
/// (500 ms, `flatland serve`'s default), and queries go to the other.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_planner_is_seen_gone_within_the_lease() {
    let _shared = MACHINE.read().await;
    let (mut planners, session, planner) = planners_and_client(2, Some(500)).await;
    let frozen = planners[0].0.id();
    signal(frozen, "-STOP");
    let stopped = Instant::now();
    let mut seen = None;
    while stopped.elapsed() < Duration::from_secs(15) {
        if planner.planners().await.unwrap().len() == 1 {
            seen = Some(stopped.elapsed());
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    eprintln!("frozen planner seen gone after {seen:?}");
    // Queries are answered by the other planner.
    for i in 0..20 {
        let r = planner
            .plan(&request(10.0 + f64::from(i)), Duration::from_secs(2))
            .await;
        assert!(r.is_ok(), "{r:?}");
    }
    signal(frozen, "-CONT");
    planners[0].0.kill().unwrap();
    let _ = session.close().await;
    // Within three leases: zenoh's own default (10 s) would fail this.
    assert!(
        seen.is_some_and(|d| d < Duration::from_millis(1500)),
        "{seen:?}"
    );
}

/// The latest load message of each planner.
async fn watch_loads(
    session: &zenoh::Session,
) -> (
    Arc<std::sync::Mutex<std::collections::HashMap<String, pb::PlannerLoad>>>,
    zenoh::pubsub::Subscriber<()>,
) {
    let loads: Arc<std::sync::Mutex<std::collections::HashMap<String, pb::PlannerLoad>>> =
        Arc::default();
    let w = Arc::clone(&loads);
    let sub = tokio::time::timeout(
        Duration::from_secs(10),
        session
            .declare_subscriber("flatland/planner/*/load")
            .callback(move |s| {
                let l = pb::decode::<pb::PlannerLoad>(&s.payload().to_bytes()).unwrap();
                w.lock().unwrap().insert(l.planner_id.clone(), l);
            }),
    )
    .await
    .unwrap()
    .unwrap();
    (loads, sub)
}

/// 600 streamless queries over three planners: each is computed once
/// (the planners' own counters sum to 600, not 1,800) and all are answered,
/// spread over the three.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_query_is_computed_by_one_planner() {
    let _shared = MACHINE.read().await;
    let (planners, session, planner) = planners_and_client(3, None).await;
    let (loads, _sub) = watch_loads(&session).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before: u64 = loads.lock().unwrap().values().map(|l| l.computed).sum();
    let by: Arc<std::sync::Mutex<std::collections::HashMap<String, u64>>> = Arc::default();
    let mut tasks = Vec::new();
    for k in 0..4 {
        let (p, by) = (planner.clone(), Arc::clone(&by));
        tasks.push(tokio::spawn(async move {
            for i in 0..150 {
                let plan = p
                    .plan(
                        &request(10.0 + ((k * 150 + i) % 50) as f64),
                        Duration::from_secs(5),
                    )
                    .await
                    .unwrap();
                *by.lock().unwrap().entry(plan.planner_id).or_default() += 1;
            }
        }));
    }
    for t in tasks {
        tokio::time::timeout(Duration::from_secs(60), t)
            .await
            .unwrap()
            .unwrap();
    }
    // The counters come every 100 ms: wait until they have settled.
    let t0 = Instant::now();
    let mut computed = 0;
    while t0.elapsed() < Duration::from_secs(3) {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let now: u64 = loads.lock().unwrap().values().map(|l| l.computed).sum();
        if now == computed && now - before >= 600 {
            break;
        }
        computed = now;
    }
    let computed = computed - before;
    let by = by.lock().unwrap().clone();
    let per: Vec<u64> = loads.lock().unwrap().values().map(|l| l.computed).collect();
    eprintln!("600 queries: the planners computed {computed} ({per:?}); answers by planner {by:?}");
    let _ = session.close().await;
    drop(planners);
    assert_eq!(computed, 600, "each query computed once");
    assert_eq!(by.values().sum::<u64>(), 600);
    assert_eq!(by.len(), 3, "spread over the three: {by:?}");
    assert!(by.values().all(|n| *n >= 100), "{by:?}");
}

/// A juggle request of stream `s`, `k` ms along the flight from its start.
fn stream_request(s: usize, k: usize) -> pb::PlanRequest {
    let params = flatland_core::Params::paper();
    let z0 =
        flatland_core::DiskState::from_array([12.0 + 2.0 * s as f64, 60.0, 0.0, 0.0, 0.0, 0.0]);
    let z = flatland_core::flight(&params, &z0, 0.001 * k as f64);
    let a = z.to_array();
    pb::PlanRequest {
        stream_id: format!("stream-{s}"),
        bats: 1,
        state: Some(pb::DiskState {
            x: a[0],
            y: a[1],
            phi: a[2],
            xd: a[3],
            yd: a[4],
            phid: a[5],
        }),
        state_stamp: 0.001 * k as f64,
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// Eight warm streams over three planners: each stays on one planner and
/// its requests after the first hit the warm start; when the planner
/// holding most streams is killed, its streams move to the others and are
/// warm again by their second request there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_stay_warm_on_one_planner_and_move_when_it_is_killed() {
    let _shared = MACHINE.read().await;
    let (mut planners, session, planner) = planners_and_client(3, None).await;
    let t = Duration::from_secs(5);
    let hit = pb::WarmOutcome::Hit as i32;
    let mut home: Vec<std::collections::BTreeSet<String>> = vec![Default::default(); 8];
    let (mut hits, mut asked) = (0, 0);
    for k in 0..20 {
        for (s, h) in home.iter_mut().enumerate() {
            let p = planner.plan(&stream_request(s, k), t).await.unwrap();
            h.insert(p.planner_id.clone());
            if k > 0 {
                asked += 1;
                hits += usize::from(p.warm == hit);
            }
        }
    }
    eprintln!("warm hits before the kill: {hits} of {asked}; homes {home:?}");
    assert!(
        home.iter().all(|h| h.len() == 1),
        "a stream moved: {home:?}"
    );
    assert!(hits * 100 >= asked * 95, "{hits} of {asked} warm");
    // Kill the planner holding most streams.
    let mut count = std::collections::HashMap::<String, usize>::new();
    for h in &home {
        *count.entry(h.iter().next().unwrap().clone()).or_default() += 1;
    }
    let (victim, moved) = count.iter().max_by_key(|(_, n)| **n).unwrap();
    let (victim, moved) = (victim.clone(), *moved);
    let i: usize = victim[1..].parse().unwrap();
    planners[i].0.kill().unwrap();
    let _ = planners[i].0.wait();
    let t0 = Instant::now();
    while planner.planners().await.unwrap().len() != 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the kill is never seen"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let mut after: Vec<Vec<(String, bool)>> = vec![Vec::new(); 8];
    for k in 20..25 {
        for (s, a) in after.iter_mut().enumerate() {
            let p = planner.plan(&stream_request(s, k), t).await.unwrap();
            a.push((p.planner_id.clone(), p.warm == hit));
        }
    }
    let _ = session.close().await;
    eprintln!("killed {victim} (held {moved} streams); after: {after:?}");
    for (s, a) in after.iter().enumerate() {
        let was = home[s].iter().next().unwrap();
        assert!(
            a.iter().all(|(p, _)| p != &victim),
            "stream {s} asked the dead planner"
        );
        let there = &a[0].0;
        assert!(
            a.iter().all(|(p, _)| p == there),
            "stream {s} wandered: {a:?}"
        );
        if was == &victim {
            // Cold on its new planner at most once: warm by the second.
            assert!(
                a[1..].iter().all(|(_, w)| *w),
                "stream {s} not warm again: {a:?}"
            );
        } else {
            assert_eq!(there, was, "stream {s} moved without cause");
            assert!(a.iter().all(|(_, w)| *w), "stream {s}: {a:?}");
        }
    }
}

/// Two planners (linked, as behind a router) and a simulated rig connected
/// to both: one planner runs the rig's loop, never both; kill -9 of it
/// while clients query both, and the other takes the rig over within 1 s,
/// the juggle goes on, and no query is lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_planners_rig_is_taken_over_within_a_second() {
    use prost::Message;
    let _alone = MACHINE.write().await;
    let ports: Vec<u16> = (0..2).map(|_| free_port()).collect();
    let mut planners = spawn_planners(&ports, true);
    let eps: Vec<String> = ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect();
    // The bridge listens too, for the goal and this test's session (peers
    // do not route for each other).
    let bport = free_port();
    let bep = format!("tcp/127.0.0.1:{bport}");
    let mut bridge_args = vec![
        "bridge".to_string(),
        "--sim".into(),
        "--listen".into(),
        bep.clone(),
    ];
    for e in &eps {
        bridge_args.extend(["--connect".into(), e.clone()]);
    }
    let _bridge = Serve(
        Command::new(env!("CARGO_BIN_EXE_flatland"))
            .args(&bridge_args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let (session, planner) = client_of(&[ports[0], ports[1], bport], None, 2).await;
    type Seen = Arc<std::sync::Mutex<Vec<(Instant, String, u64)>>>;
    let plans: Seen = Arc::default();
    let w = Arc::clone(&plans);
    let _plans_sub = tokio::time::timeout(
        Duration::from_secs(10),
        session
            .declare_subscriber("flatland/rig/sim/plan")
            .callback(move |s| {
                let p = pb::RigPlan::decode(&*s.payload().to_bytes()).unwrap();
                let id = p.plan.map(|p| p.planner_id).unwrap_or_default();
                w.lock()
                    .unwrap()
                    .push((Instant::now(), id, p.estimate_sequence));
            }),
    )
    .await
    .unwrap()
    .unwrap();
    type Statuses = Arc<std::sync::Mutex<Vec<(Instant, pb::RigStatus)>>>;
    let statuses: Statuses = Arc::default();
    let w = Arc::clone(&statuses);
    let _status_sub = tokio::time::timeout(
        Duration::from_secs(10),
        session
            .declare_subscriber("flatland/rig/sim/status")
            .callback(move |s| {
                let st = pb::RigStatus::decode(&*s.payload().to_bytes()).unwrap();
                w.lock().unwrap().push((Instant::now(), st));
            }),
    )
    .await
    .unwrap()
    .unwrap();
    let goal = [
        "goal",
        "juggle",
        "--goal",
        "35,35",
        "--wait",
        "10",
        "--connect",
        &bep,
    ];
    let out = common::flatland(&goal, None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Juggle until two bats are made (the first about 1 s after the goal;
    // 30 s allows a slow start), then kill the planner of the latest plan.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30)
        && statuses.lock().unwrap().last().map_or(0, |s| s.1.bats) < 2
    {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let started = t0.elapsed();
    let bats_before = statuses.lock().unwrap().last().map_or(0, |s| s.1.bats);
    assert!(
        bats_before >= 2,
        "the juggle never started: {bats_before} bats in {started:?}, plans for {} estimates",
        plans.lock().unwrap().len()
    );
    let incumbent = plans.lock().unwrap().last().unwrap().1.clone();
    // Queries keep coming through the kill: none may be lost.
    let querying = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let (answered, failed) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let mut load = Vec::new();
    for k in 0..2 {
        let (p, go, a, f) = (
            planner.clone(),
            Arc::clone(&querying),
            Arc::clone(&answered),
            Arc::clone(&failed),
        );
        load.push(tokio::spawn(async move {
            let mut i = 0;
            while go.load(Ordering::Relaxed) {
                i += 1;
                let x = 10.0 + f64::from((i + k) % 50);
                match p.plan(&request(x), Duration::from_secs(2)).await {
                    Ok(_) => a.fetch_add(1, Ordering::Relaxed),
                    Err(e) => {
                        eprintln!("query failed: {e}");
                        f.fetch_add(1, Ordering::Relaxed)
                    }
                };
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let i: usize = incumbent[1..].parse().unwrap();
    let killed = Instant::now();
    planners[i].0.kill().unwrap();
    let _ = planners[i].0.wait();
    let other = format!("p{}", 1 - i);
    let mut took = None;
    while killed.elapsed() < Duration::from_secs(5) {
        if let Some((t, _, _)) = plans
            .lock()
            .unwrap()
            .iter()
            .find(|(t, p, _)| *t > killed && *p == other)
        {
            took = Some(t.duration_since(killed));
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // The juggle goes on: three more bats (one every 1.3 to 1.8 s).
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(10)
        && statuses.lock().unwrap().last().map_or(0, |s| s.1.bats) < bats_before + 3
    {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    querying.store(false, Ordering::Relaxed);
    for t in load {
        tokio::time::timeout(Duration::from_secs(10), t)
            .await
            .unwrap()
            .unwrap();
    }
    let (answered, failed) = (
        answered.load(Ordering::Relaxed),
        failed.load(Ordering::Relaxed),
    );
    let after = statuses.lock().unwrap().clone();
    let _ = session.close().await;
    let bats_after = after.last().map_or(0, |s| s.1.bats);
    let lost = after
        .iter()
        .any(|s| s.1.faults.iter().any(|f| f.contains("lost")));
    // Statuses showing a hold for want of a plan, s from the kill.
    let held: Vec<f64> = after
        .iter()
        .filter(|s| s.1.faults.iter().any(|f| f.contains("no plan")))
        .map(|s| {
            s.0.duration_since(killed).as_secs_f64() - killed.duration_since(s.0).as_secs_f64()
        })
        .collect();
    eprintln!(
        "juggling after {started:?}; killed {incumbent}: {other} planned after {took:?}; bats {bats_before} -> {bats_after}; statuses with a hold for want of a plan at {held:.3?} s from the kill; queries meanwhile {answered} answered, {failed} failed"
    );
    // Never two at once: after the bridge's first plan, no estimate is
    // answered by two planners.
    let mut by_estimate =
        std::collections::BTreeMap::<u64, std::collections::BTreeSet<String>>::new();
    for (_, p, e) in plans.lock().unwrap().iter() {
        by_estimate.entry(*e).or_default().insert(p.clone());
    }
    let twice: Vec<u64> = by_estimate
        .iter()
        .skip(3)
        .filter(|(_, ps)| ps.len() > 1)
        .map(|(e, _)| *e)
        .collect();
    let switches = plans
        .lock()
        .unwrap()
        .windows(2)
        .filter(|w| w[0].1 != w[1].1)
        .count();
    eprintln!(
        "estimates answered: {}, by two planners: {twice:?}; changes of planner: {switches}",
        by_estimate.len()
    );
    assert!(
        twice.is_empty(),
        "two planners answered estimates {twice:?}"
    );
    assert_eq!(failed, 0, "queries lost");
    assert!(answered > 0);
    assert!(took.is_some_and(|d| d < Duration::from_secs(1)), "{took:?}");
    assert!(!lost, "the disk was lost");
    assert!(
        bats_after >= bats_before + 3,
        "the juggle stopped: {bats_before} -> {bats_after}"
    );
}
