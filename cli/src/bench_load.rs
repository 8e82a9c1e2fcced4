//! `flatland bench load`: N concurrent clients for T seconds against P
//! planners on loopback, each on its own zenoh session, in this process or
//! (`--processes`) as `flatland serve` processes with `--workers` each:
//! throughput, latency percentiles, errors by code, the plans each planner
//! answered and the queries the planners say they computed (their
//! published counters: with `--routing spread` one per query, with
//! `shared` one per planner per query), and this process's peak memory.
//! `--soak` prints a line every 10 s so memory can be watched over a long
//! run.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, Planner, Routing};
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
    /// Each planner a process of its own.
    pub processes: bool,
    /// Query workers per planner.
    pub workers: usize,
    /// "spread" or "shared".
    pub routing: String,
    /// Plans answered, by the planner that answered.
    pub per_planner: BTreeMap<String, u64>,
    /// Queries the planners computed during the run, by their own
    /// counters (PlannerLoad.computed).
    pub computed: u64,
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

/// What `flatland bench load` runs.
#[derive(Debug, Clone)]
pub struct LoadArgs {
    /// Planners.
    pub planners: usize,
    /// As processes.
    pub processes: bool,
    /// Workers each.
    pub workers: usize,
    /// The clients' routing.
    pub routing: Routing,
    /// Concurrent clients.
    pub clients: usize,
    /// Seconds.
    pub seconds: f64,
    /// Three-bat plans.
    pub three: bool,
    /// Progress lines.
    pub soak: bool,
    /// JSON output.
    pub json: bool,
}

/// Run `flatland bench load`.
pub fn run(a: &LoadArgs) -> Result<(), Failure> {
    if a.planners == 0 || a.clients == 0 || a.workers == 0 || !(a.seconds > 0.0) {
        return Err(Failure::Input(
            "--planners, --workers, --clients and --seconds must be > 0".into(),
        ));
    }
    let rt = crate::runtime()?;
    let r = rt.block_on(load(a)).map_err(Failure::Other)?;
    if a.json {
        return crate::print_json(&r);
    }
    println!(
        "{} planners{} x {} workers, {} routing, {} clients, {:.0} s, {}-bat: {} answered, {:.0} plans/s; per planner {:?}; computed by the planners {}; latency p50 {:.0} us, p99 {:.0} us, max {:.0} us; errors {:?}; peak RSS {} KiB (start {} KiB, end {} KiB)",
        r.planners,
        if r.processes { " (processes)" } else { "" },
        r.workers,
        r.routing,
        r.clients,
        r.seconds,
        r.bats,
        r.answered,
        r.per_second,
        r.per_planner,
        r.computed,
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

/// A `flatland serve` child, killed when dropped.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The planners' published counters, by planner.
type Counters = Arc<Mutex<BTreeMap<String, u64>>>;

async fn load(a: &LoadArgs) -> anyhow::Result<LoadReport> {
    let (planners, clients, seconds, three, soak) =
        (a.planners, a.clients, a.seconds, a.three, a.soak);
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
    let mut children = Vec::new();
    for (i, &p) in ports.iter().enumerate() {
        let id = format!("p{i}");
        if a.processes {
            let exe = std::env::current_exe()?;
            let child = std::process::Command::new(exe)
                .args(["serve", "--listen", &format!("tcp/127.0.0.1:{p}")])
                .args(["--workers", &a.workers.to_string(), "--id", &id])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()?;
            children.push(Child(child));
            continue;
        }
        let s = zenoh::open(loopback_many(&[p], &[])?).await.map_err(zerr)?;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let cfg = flatland_server::ServerConfig {
            workers: a.workers,
            planner_id: id,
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
    // The planners' own counters.
    let watcher = zenoh::open(loopback_many(&[], &ports)?)
        .await
        .map_err(zerr)?;
    let counters: Counters = Arc::default();
    let w = Arc::clone(&counters);
    let _loads = watcher
        .declare_subscriber("flatland/planner/*/load")
        .callback(move |s| {
            if let Ok(l) = pb::decode::<pb::PlannerLoad>(&s.payload().to_bytes()) {
                if let Ok(mut m) = w.lock() {
                    m.insert(l.planner_id, l.computed);
                }
            }
        })
        .await
        .map_err(zerr)?;
    let per_planner: Counters = Arc::default();
    let bats = if three { 3 } else { 1 };
    let cases = benchset::reachable(64, bats as usize, 11);
    let rss_start = proc_kib("VmRSS:");
    // Counters before the run (the planners publish every 100 ms).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let counted = |c: &Counters| c.lock().map_or(0, |m| m.values().sum::<u64>());
    let computed_before = counted(&counters);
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
        let planner = Planner::connect(
            s,
            ClientConfig {
                routing: a.routing,
                ..ClientConfig::default()
            },
        );
        let t0 = Instant::now();
        while planner.planners().await?.len() < planners {
            if t0.elapsed() > Duration::from_secs(20) {
                anyhow::bail!("the planners did not come up within 20 s");
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let (lat, errors, cases) = (Arc::clone(&lat), Arc::clone(&errors), cases.clone());
        let per = Arc::clone(&per_planner);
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
                    Ok(p) => {
                        if let Ok(mut l) = lat.lock() {
                            l.add(t.elapsed().as_secs_f64() * 1e6);
                        }
                        if let Ok(mut m) = per.lock() {
                            *m.entry(p.planner_id).or_default() += 1;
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
    // The counters' last word: until two readings agree.
    let mut computed = counted(&counters);
    for _ in 0..20 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let now = counted(&counters);
        if now == computed {
            break;
        }
        computed = now;
    }
    let _ = watcher.close().await;
    drop(children);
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
    let per_planner = per_planner
        .lock()
        .map_err(|_| anyhow::anyhow!("poisoned"))?
        .clone();
    Ok(LoadReport {
        planners,
        processes: a.processes,
        workers: a.workers,
        routing: match a.routing {
            Routing::Spread => "spread".into(),
            Routing::Shared => "shared".into(),
        },
        per_planner,
        computed: computed.saturating_sub(computed_before),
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
