//! Three `flatland serve` processes answer one key; one is killed with
//! SIGKILL under load. No query may fail: the client's retry and zenoh's
//! routing carry every query to a live planner within its deadline.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Proc as Serve, free_port, signal};

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, Planner};
use flatland_proto as pb;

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
    let planners: Vec<Serve> = ports
        .iter()
        .map(|p| {
            Serve(
                Command::new(env!("CARGO_BIN_EXE_flatland"))
                    .args([
                        "serve",
                        "--listen",
                        &format!("tcp/127.0.0.1:{p}"),
                        "--workers",
                        "1",
                    ])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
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
    (planners, session, planner)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_query_survives_a_planner_killed_under_load() {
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
