//! `flatland bench rtt`: round trips through zenoh on loopback, in one run:
//! a bare query echo and warm one-bat plans (interleaved, one of each a
//! round), cold three-bat plans, and warm
//! plans per second with concurrent clients. The planner and the clients
//! run in this process on their own sessions, connected over TCP on
//! 127.0.0.1.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, Planner};
use flatland_core::plan::benchset;
use flatland_proto as pb;
use prost::Message;
use serde::Serialize;
use zenoh::Wait;

use crate::Failure;
use crate::zargs::loopback;

/// Latency statistics, microseconds.
#[derive(Debug, Serialize)]
pub struct Latency {
    /// What was timed.
    pub name: String,
    /// Round trips timed.
    pub count: usize,
    /// Median, us.
    pub median_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
}

/// The whole run.
#[derive(Debug, Serialize)]
pub struct RttReport {
    /// Each latency row.
    pub latency: Vec<Latency>,
    /// Warm plan round trip over echo round trip, medians.
    pub warm_over_echo: f64,
    /// The same of the 99th percentiles.
    pub warm_over_echo_p99: f64,
    /// Fraction of the warm one-bat plans that were warm hits.
    pub warm_hit_fraction: f64,
    /// Concurrent clients in the throughput run.
    pub clients: usize,
    /// Warm one-bat plans answered per second with them.
    pub plans_per_second: f64,
}

fn latency(name: &str, us: Vec<f64>) -> Latency {
    let us = flatland_core::stats::sorted(us);
    let q = |f: f64| flatland_core::stats::percentile(&us, f).unwrap_or(f64::NAN);
    Latency {
        name: name.into(),
        count: us.len(),
        median_us: q(0.5),
        p99_us: q(0.99),
    }
}

fn juggle(z: [f64; 6], stamp: f64, stream: &str) -> pb::PlanRequest {
    pb::PlanRequest {
        stream_id: stream.into(),
        bats: 1,
        state: Some(pb::state_to_wire(&flatland_core::DiskState::from_array(z))),
        state_stamp: stamp,
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// Run `flatland bench rtt`.
pub fn run(rounds: usize, clients: usize, seconds: f64, json: bool) -> Result<(), Failure> {
    if rounds == 0 || clients == 0 || !(seconds > 0.0) {
        return Err(Failure::Input(
            "--rounds, --clients and --seconds must be > 0".into(),
        ));
    }
    let rt = crate::runtime()?;
    let report = rt
        .block_on(measure(rounds, clients, seconds))
        .map_err(Failure::Other)?;
    if json {
        return crate::print_json(&report);
    }
    println!(
        "{:<44} {:>7} {:>11} {:>11}",
        "round trip (loopback)", "n", "median us", "p99 us"
    );
    for l in &report.latency {
        println!(
            "{:<44} {:>7} {:>11.1} {:>11.1}",
            l.name, l.count, l.median_us, l.p99_us
        );
    }
    println!(
        "warm one-bat / echo: median {:.2} (target <= 1.15), p99 {:.2} (target <= 1.3); warm hits {:.0}%",
        report.warm_over_echo,
        report.warm_over_echo_p99,
        100.0 * report.warm_hit_fraction
    );
    println!(
        "{} concurrent clients: {:.0} warm plans/s (target >= 5000)",
        report.clients, report.plans_per_second
    );
    Ok(())
}

async fn measure(rounds: usize, clients: usize, seconds: f64) -> anyhow::Result<RttReport> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let zerr = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let server = zenoh::open(loopback(Some(port), None)?)
        .await
        .map_err(zerr)?;
    let echo = server
        .declare_queryable("flatland-bench/echo")
        .callback(|q| {
            let bytes = q
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let _ = q.reply(q.key_expr().clone(), bytes).wait();
        })
        .await
        .map_err(zerr)?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let serve = tokio::spawn(flatland_server::run(
        server.clone(),
        flatland_server::ServerConfig::default(),
        async {
            let _ = stop_rx.await;
        },
    ));
    let mut sessions = Vec::new();
    for _ in 0..2 {
        sessions.push(
            zenoh::open(loopback(None, Some(port))?)
                .await
                .map_err(zerr)?,
        );
    }
    let planner = Planner::connect(sessions[0].clone(), ClientConfig::default());
    planner.wait_for_planner(Duration::from_secs(10)).await?;
    let t = Duration::from_secs(5);

    // Bare echo, with a payload the size of a plan request, and warm
    // one-bat plans on one stream, the state moving 1 ms along its flight
    // per query, as a controller replanning every tick. The two are
    // interleaved, an echo then a plan each round, so that both see the
    // machine alike: timed one after the other, a spell of noise in either
    // moved the ratio by 0.1 and more between runs.
    let payload = juggle([15.0, 60.0, 0.0, 0.0, 0.0, 0.0], 0.0, "bench").encode_to_vec();
    // The echo is queried as the client queries a planner, without
    // consolidation (see `flatland_client::Planner`), so that the two
    // round trips differ only by the service's own path.
    let echo_once = || async {
        let start = Instant::now();
        let replies = sessions[0]
            .get("flatland-bench/echo")
            .payload(payload.clone())
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(t)
            .await
            .map_err(zerr)?;
        let _ = replies.recv_async().await;
        Ok::<f64, anyhow::Error>(start.elapsed().as_secs_f64() * 1e6)
    };
    for _ in 0..50 {
        echo_once().await?;
    }
    let params = flatland_core::Params::paper();
    let mut z = flatland_core::DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
    let mut echo_us = Vec::with_capacity(rounds);
    let mut warm_us = Vec::with_capacity(rounds);
    let mut hits = 0usize;
    let _ = planner.plan(&juggle(z.to_array(), 0.0, "bench"), t).await?;
    for k in 1..=rounds {
        echo_us.push(echo_once().await?);
        // Stay within the first flight: restart the stream every 500 ticks.
        let stamp = (k % 500) as f64 * 0.001;
        if k % 500 == 0 {
            z = flatland_core::DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        } else {
            z = flatland_core::flight(&params, &z, 0.001);
        }
        let start = Instant::now();
        let p = planner
            .plan(&juggle(z.to_array(), stamp, "bench"), t)
            .await?;
        warm_us.push(start.elapsed().as_secs_f64() * 1e6);
        hits += usize::from(p.warm == pb::WarmOutcome::Hit as i32);
    }

    // Cold three-bat on reachable goals.
    let mut cold_us = Vec::new();
    for c in benchset::reachable(40, 3, 7) {
        let r = &c.request;
        let req = pb::PlanRequest {
            bats: 3,
            state: Some(pb::state_to_wire(&r.state)),
            goal: Some(pb::state_to_wire(&r.goal)),
            weights: r.effective_weights().get().to_vec(),
            ..Default::default()
        };
        let start = Instant::now();
        let _ = planner.plan(&req, t).await?;
        cold_us.push(start.elapsed().as_secs_f64() * 1e6);
    }

    // Throughput: concurrent clients, each its own warm stream.
    let done = Arc::new(AtomicU64::new(0));
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for c in 0..clients {
        let planner = Planner::connect(
            sessions[c % sessions.len()].clone(),
            ClientConfig::default(),
        );
        let done = Arc::clone(&done);
        tasks.push(tokio::spawn(async move {
            let stream = format!("client-{c}");
            let mut z =
                flatland_core::DiskState::from_array([15.0 + c as f64, 60.0, 0.0, 0.0, 0.0, 0.0]);
            let mut k = 0u64;
            while Instant::now() < end {
                let stamp = (k % 500) as f64 * 0.001;
                if k % 500 == 0 {
                    z = flatland_core::DiskState::from_array([
                        15.0 + c as f64,
                        60.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                    ]);
                } else {
                    z = flatland_core::flight(&flatland_core::Params::paper(), &z, 0.001);
                }
                if planner
                    .plan(
                        &juggle(z.to_array(), stamp, &stream),
                        Duration::from_secs(5),
                    )
                    .await
                    .is_ok()
                {
                    done.fetch_add(1, Ordering::Relaxed);
                }
                k += 1;
            }
        }));
    }
    let started = Instant::now();
    for task in tasks {
        let _ = task.await;
    }
    let plans_per_second = done.load(Ordering::Relaxed) as f64 / started.elapsed().as_secs_f64();

    let _ = stop_tx.send(());
    let _ = serve.await;
    drop(echo);
    for s in sessions {
        let _ = s.close().await;
    }
    let _ = server.close().await;
    let echo = latency("bare zenoh query echo", echo_us);
    let warm = latency("warm one-bat plan (1 ms replans, one stream)", warm_us);
    Ok(RttReport {
        warm_over_echo: warm.median_us / echo.median_us,
        warm_over_echo_p99: warm.p99_us / echo.p99_us,
        warm_hit_fraction: hits as f64 / rounds as f64,
        latency: vec![
            echo,
            warm,
            latency("cold three-bat plan (reachable goals)", cold_us),
        ],
        clients,
        plans_per_second,
    })
}
