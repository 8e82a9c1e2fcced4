//! `flatland bench load`: N concurrent clients for T seconds against P
//! planners, all in this process on loopback, each on its own zenoh
//! session: throughput, latency percentiles, errors by code, and the
//! process's peak memory (the planners dominate it). `--soak` prints a
//! line every 10 s so memory can be watched over a long run.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, Planner};
use flatland_core::plan::benchset;
use flatland_proto as pb;
use serde::Serialize;

use crate::Failure;
use crate::zargs::loopback_many;

/// What the load run measured.
#[derive(Debug, Default, Serialize)]
pub struct LoadReport {
    /// Planners serving.
    pub planners: usize,
    /// Concurrent clients.
    pub clients: usize,
    /// Seconds run.
    pub seconds: f64,
    /// Bats per plan (1 or 3).
    pub bats: u32,
    /// Plans answered.
    pub answered: u64,
    /// Plans answered per second.
    pub per_second: f64,
    /// Latency of answered plans, us (from 1.5%-wide buckets): median.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// Largest, us.
    pub max_us: f64,
    /// Failures by kind (the planner's code, or timeout).
    pub errors: BTreeMap<String, u64>,
    /// Peak resident memory of this process, KiB (Linux: VmHWM).
    pub peak_rss_kib: Option<u64>,
    /// Resident memory at the start and at the end, KiB.
    pub rss_start_kib: Option<u64>,
    /// At the end.
    pub rss_end_kib: Option<u64>,
}

/// Latencies in log-spaced buckets (1 us to 100 s, 1.5% wide): a fixed
/// size whatever the run's length, so a soak's own bookkeeping does not
/// grow the memory it watches.
struct Histogram {
    counts: Vec<u64>,
    max: f64,
    n: u64,
}

const BUCKETS: usize = 1300;
const RATIO: f64 = 1.015;

impl Histogram {
    fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS],
            max: 0.0,
            n: 0,
        }
    }

    fn add(&mut self, us: f64) {
        let i = (us.max(1.0).ln() / RATIO.ln()) as usize;
        self.counts[i.min(BUCKETS - 1)] += 1;
        self.max = self.max.max(us);
        self.n += 1;
    }

    /// The upper edge of the bucket holding quantile `q`, us.
    fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let want = ((self.n as f64 - 1.0) * q).round() as u64 + 1;
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= want {
                return RATIO.powi(i as i32 + 1).min(self.max);
            }
        }
        self.max
    }
}

fn proc_kib(field: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn request(z: [f64; 6], goal: [f64; 6], bats: u32, stream: &str, stamp: f64) -> pb::PlanRequest {
    pb::PlanRequest {
        stream_id: stream.into(),
        bats,
        state: Some(pb::state_to_wire(&flatland_core::DiskState::from_array(z))),
        state_stamp: stamp,
        goal: Some(pb::state_to_wire(&flatland_core::DiskState::from_array(
            goal,
        ))),
        deadline_us: 500_000,
        ..Default::default()
    }
}

/// Run `flatland bench load`.
pub fn run(
    planners: usize,
    clients: usize,
    seconds: f64,
    three: bool,
    soak: bool,
    json: bool,
) -> Result<(), Failure> {
    if planners == 0 || clients == 0 || !(seconds > 0.0) {
        return Err(Failure::Input(
            "--planners, --clients and --seconds must be > 0".into(),
        ));
    }
    let rt = crate::runtime()?;
    let r = rt
        .block_on(load(planners, clients, seconds, three, soak))
        .map_err(Failure::Other)?;
    if json {
        return crate::print_json(&r);
    }
    println!(
        "{} planners, {} clients, {:.0} s, {}-bat: {} answered, {:.0} plans/s; latency p50 {:.0} us, p99 {:.0} us, max {:.0} us; errors {:?}; peak RSS {} KiB (start {} KiB, end {} KiB)",
        r.planners,
        r.clients,
        r.seconds,
        r.bats,
        r.answered,
        r.per_second,
        r.p50_us,
        r.p99_us,
        r.max_us,
        r.errors,
        r.peak_rss_kib.map_or("?".into(), |v| v.to_string()),
        r.rss_start_kib.map_or("?".into(), |v| v.to_string()),
        r.rss_end_kib.map_or("?".into(), |v| v.to_string()),
    );
    Ok(())
}

async fn load(
    planners: usize,
    clients: usize,
    seconds: f64,
    three: bool,
    soak: bool,
) -> anyhow::Result<LoadReport> {
    let zerr = |e: zenoh::Error| anyhow::anyhow!("{e}");
    let mut ports = Vec::new();
    for _ in 0..planners {
        ports.push(
            std::net::TcpListener::bind("127.0.0.1:0")?
                .local_addr()?
                .port(),
        );
    }
    let mut stops = Vec::new();
    let mut serving = Vec::new();
    for &p in &ports {
        let s = zenoh::open(loopback_many(&[p], &[])?).await.map_err(zerr)?;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let cfg = flatland_server::ServerConfig {
            workers: 1,
            ..flatland_server::ServerConfig::default()
        };
        serving.push((
            s.clone(),
            tokio::spawn(flatland_server::run(s, cfg, async {
                let _ = rx.await;
            })),
        ));
        stops.push(tx);
    }
    let bats = if three { 3 } else { 1 };
    let cases = benchset::reachable(64, bats as usize, 11);
    let rss_start = proc_kib("VmRSS:");
    let lat = Arc::new(Mutex::new(Histogram::new()));
    let errors: Arc<Mutex<BTreeMap<String, u64>>> = Arc::default();
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    let mut sessions = Vec::new();
    for c in 0..clients {
        let s = zenoh::open(loopback_many(&[], &ports)?)
            .await
            .map_err(zerr)?;
        sessions.push(s.clone());
        let planner = Planner::connect(s, ClientConfig::default());
        planner.wait_for_planner(Duration::from_secs(10)).await?;
        let (lat, errors, cases) = (Arc::clone(&lat), Arc::clone(&errors), cases.clone());
        tasks.push(tokio::spawn(async move {
            let mut k = c;
            while Instant::now() < end {
                let case = &cases[k % cases.len()];
                k += 1;
                let req = request(
                    case.request.state.to_array(),
                    case.request.goal.to_array(),
                    bats,
                    "",
                    0.0,
                );
                let t = Instant::now();
                match planner.plan(&req, Duration::from_secs(2)).await {
                    Ok(_) => {
                        if let Ok(mut l) = lat.lock() {
                            l.add(t.elapsed().as_secs_f64() * 1e6);
                        }
                    }
                    Err(e) => {
                        let key = crate::remote::code_name(&e).to_string();
                        if let Ok(mut m) = errors.lock() {
                            *m.entry(key).or_default() += 1;
                        }
                    }
                }
            }
        }));
    }
    if soak {
        let mut next = start + Duration::from_secs(10);
        while Instant::now() < end {
            tokio::time::sleep_until(tokio::time::Instant::from_std(next.min(end))).await;
            next += Duration::from_secs(10);
            let n = lat.lock().map_or(0, |l| l.n);
            println!(
                "soak {:6.0} s: {n} answered ({:.0}/s), RSS {} KiB, peak {} KiB",
                start.elapsed().as_secs_f64(),
                n as f64 / start.elapsed().as_secs_f64(),
                proc_kib("VmRSS:").unwrap_or(0),
                proc_kib("VmHWM:").unwrap_or(0)
            );
        }
    }
    for t in tasks {
        let _ = t.await;
    }
    let elapsed = start.elapsed().as_secs_f64();
    for tx in stops {
        let _ = tx.send(());
    }
    for (s, h) in serving {
        let _ = h.await;
        let _ = s.close().await;
    }
    for s in sessions {
        let _ = s.close().await;
    }
    let h = lat.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    Ok(LoadReport {
        planners,
        clients,
        seconds: elapsed,
        bats,
        answered: h.n,
        per_second: h.n as f64 / elapsed,
        p50_us: h.quantile(0.5),
        p99_us: h.quantile(0.99),
        max_us: h.max,
        errors: errors
            .lock()
            .map_err(|_| anyhow::anyhow!("poisoned"))?
            .clone(),
        peak_rss_kib: proc_kib("VmHWM:"),
        rss_start_kib: rss_start,
        rss_end_kib: proc_kib("VmRSS:"),
    })
}
