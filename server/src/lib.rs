//! `flatland-server`: the Flatland planning service on zenoh.
//!
//! [`run`] takes an open zenoh session, a [`ServerConfig`] and a shutdown
//! future, and serves `<prefix>/planner/plan`: each query's payload is a
//! `flatland.v1.PlanRequest`, each answer a `PlanReply` (a plan or a typed
//! error). The zenoh callback plans at most a warm hit: a request whose
//! stream has a cached seed is tried with the warm search alone
//! (`flatland_core::plan::plan_warm_hit`, one bounded local search, the
//! same plan a worker would return for it), within a share of one core
//! ([`ServerConfig::callback_share`]); every other query, and a warm miss,
//! is stamped and handed to a bounded queue, answered `OVERLOADED` at once
//! when the queue is full. A pool of worker threads (one per core by default, less
//! one when the per-rig loop runs here; below the rig loops' priority, see
//! [`ServerConfig::worker_nice`]) takes
//! queries from the queue; a query that waited past its deadline is answered
//! `DEADLINE_EXCEEDED` without being computed, and planning stops in time to
//! answer within the deadline.
//!
//! Warm starts: requests that name a stream are seeded from that stream's
//! last feasible solution, kept in a bounded LRU cache with a time-to-live.
//! The cache key holds everything that defines the problem but the state
//! (system, stream, goal, weights, bats or hops, method, parameters, limits,
//! terrain and footholds), so a change of
//! any of them starts cold and a stale seed is never reused. The shift of
//! the warm start is the difference of the requests' state stamps, both on
//! the sender's clock.
//!
//! Rigs: [`rig`] runs the per-rig loop of section 4.5 on
//! `<prefix>/rig/*/estimate` -> `<prefix>/rig/<rig>/plan`, on threads of
//! its own, apart from the query workers.
//!
//! A liveliness token `<prefix>/planner/alive/<id>` tells clients (and other
//! planners) that this planner is up; several planners may serve one key.
//!
//! Several planners share the load rather than each computing every query:
//! each also serves `<prefix>/planner/<id>/plan` (the same queue), and
//! publishes its load and counters ([`proto::PlannerLoad`]) on
//! `<prefix>/planner/<id>/load` every [`LOAD_PERIOD`]. A client that knows
//! the live planners sends each query to one of them (`flatland-client`
//! keeps a stream on its rendezvous planner, [`proto::route`], and spreads
//! streamless requests by load); a query on the shared key still reaches
//! every planner, each computing it. The per-rig loop runs on one planner
//! per rig at a time (see [`rig`]): the rig's incumbent, or when it is gone
//! or silent, the rig's rendezvous planner among the live ones.

use std::future::Future;
use std::num::NonZeroUsize;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flatland_core::plan::{Pool, SystemRequest, WarmStart, Watching, recv_watching};
use flatland_proto::{self as proto, PlanContext, PlanReply, ValidRequest, plan_error::Code};
use lru::LruCache;
use prost::Message;
use serde::{Deserialize, Serialize};
use zenoh::query::Query;
use zenoh::{Session, Wait};

pub mod rig;
pub use rig::{RigLoopConfig, RigPlanner, Step};

/// The service's configuration (a TOML table `[server]`, or defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// Key-expression prefix of every Flatland key.
    pub prefix: String,
    /// This planner's id in its liveliness token, its own keys and its
    /// replies (one key chunk: no `/`, `*`, `$`, `?` or `#`); empty: the
    /// zenoh session's id.
    pub planner_id: String,
    /// Planning threads; 0: one per core, less one (at least one) when the
    /// per-rig loop is enabled, so that a rig's planning thread has a core
    /// that busy query workers do not fill.
    pub workers: usize,
    /// The query workers' nice value (Linux; 0..=19, 0 leaves them at the
    /// process's priority). Queries are best-effort work and a flood of
    /// them must not take the CPU from the per-rig loops, which run on
    /// threads of their own at the process's priority and whose plans a
    /// batter waits for: at nice 10 a worker weighs about a tenth of a
    /// rig thread in the kernel's fair scheduler, so a rig loop competing
    /// with busy workers for a core still gets about nine tenths of it.
    /// Raising a thread's nice value needs no privilege; lowering the rig
    /// threads' instead would.
    pub worker_nice: i32,
    /// Helper threads each planning thread (a query worker, a rig's loop)
    /// runs a cold plan's starts and seed branches on besides its own
    /// (`flatland_core::plan::Pool`); -1: one per core less one. The plans
    /// are the same with any number, only sooner: with two cores, one
    /// helper halves a cold three-bat's tail. Helpers are made by their
    /// planning thread and so keep its priority (a query worker's helpers
    /// its nice value).
    pub helpers: i64,
    /// How long a query worker that has just answered watches for the next
    /// query before it sleeps, µs (0: sleeps at once). A sleeping worker
    /// took tens of µs to wake on a virtual machine, more than a warm plan
    /// takes; a stream of queries closer than this finds its worker awake
    /// (`flatland_core::plan::recv_watching`). The cost is up to this much
    /// of a core, at the workers' nice value, after the last query.
    pub worker_watch_us: u64,
    /// The share of one core (0..=1) that the zenoh callback may spend
    /// answering warm hits itself, measured as a budget that refills at
    /// this rate (up to [`CALLBACK_BURST`] of credit); 0: every query goes
    /// to the workers. A warm hit is one local search, 3 to 30 µs here, and
    /// handing it to a worker costs a thread wake-up and hand-off of about
    /// as much again; answered in the callback, a rig's warm replan also
    /// never waits behind a cold plan in the queue. The callback runs at
    /// the process's priority, not the workers' nice value, hence the
    /// bound: a flood of warm queries takes at most this share of a core
    /// from the rig loops, the rest queues for the workers as before. The
    /// plans are the same either way, bit for bit.
    pub callback_share: f64,
    /// Queries waiting for a worker before new ones are answered OVERLOADED.
    pub queue: usize,
    /// Warm-start streams remembered (least recently used dropped first).
    pub cache_size: usize,
    /// A stream's last solution is forgotten after this long, s.
    pub cache_ttl_s: f64,
    /// Deadline of a request that gives none, ms.
    pub default_deadline_ms: u64,
    /// The per-rig planning loop.
    pub rig: RigLoopConfig,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            prefix: "flatland".into(),
            planner_id: String::new(),
            workers: 0,
            worker_nice: 10,
            helpers: -1,
            worker_watch_us: 500,
            callback_share: 0.25,
            queue: 64,
            cache_size: 1024,
            cache_ttl_s: 10.0,
            default_deadline_ms: 1000,
            rig: RigLoopConfig::default(),
        }
    }
}

/// Why the service could not start or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServerError {
    /// A configuration value is out of range.
    #[error("invalid server config: {0}")]
    Config(String),
    /// zenoh refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
}

impl ServerConfig {
    /// Check the values.
    pub fn validate(&self) -> Result<(), ServerError> {
        if self.prefix.is_empty()
            || self.prefix.contains(['*', '$', '?', '#'])
            || self.prefix.ends_with('/')
        {
            return Err(ServerError::Config(format!(
                "prefix {:?} is not a plain key expression",
                self.prefix
            )));
        }
        if self.planner_id.contains(['/', '*', '$', '?', '#']) {
            return Err(ServerError::Config(format!(
                "planner_id {:?} is not one plain key chunk",
                self.planner_id
            )));
        }
        if !(0..=19).contains(&self.worker_nice) {
            return Err(ServerError::Config(format!(
                "worker_nice {} is outside 0..=19",
                self.worker_nice
            )));
        }
        if !(-1..=256).contains(&self.helpers) {
            return Err(ServerError::Config(format!(
                "helpers {} is outside -1..=256 (-1: one per core less one)",
                self.helpers
            )));
        }
        if self.worker_watch_us > 100_000 {
            return Err(ServerError::Config(format!(
                "worker_watch_us {} is over 100000 (0.1 s of a core per query)",
                self.worker_watch_us
            )));
        }
        if !(0.0..=1.0).contains(&self.callback_share) {
            return Err(ServerError::Config(format!(
                "callback_share {} is outside 0..=1 (a share of one core)",
                self.callback_share
            )));
        }
        if self.queue == 0 || self.cache_size == 0 {
            return Err(ServerError::Config(
                "queue and cache_size must be >= 1".into(),
            ));
        }
        if !(self.cache_ttl_s.is_finite() && self.cache_ttl_s > 0.0)
            || self.default_deadline_ms == 0
        {
            return Err(ServerError::Config(
                "cache_ttl_s and default_deadline_ms must be > 0".into(),
            ));
        }
        let m = self.rig.table_margin;
        if !(m.is_finite() && m >= 0.0) {
            return Err(ServerError::Config(format!(
                "rig.table_margin {m} must be finite and >= 0"
            )));
        }
        Ok(())
    }

    /// The plan queryable's key.
    pub fn plan_key(&self) -> String {
        format!("{}/planner/plan", self.prefix)
    }

    /// The key of the queryable that only the planner `id` serves.
    pub fn own_plan_key(&self, id: &str) -> String {
        format!("{}/planner/{id}/plan", self.prefix)
    }

    /// Helper threads per planning thread, [`Self::helpers`] resolved.
    pub fn helper_count(&self) -> usize {
        usize::try_from(self.helpers)
            .unwrap_or_else(|_| std::thread::available_parallelism().map_or(0, |n| n.get() - 1))
    }

    /// The key the planner `id` publishes its load on.
    pub fn load_key(&self, id: &str) -> String {
        format!("{}/planner/{id}/load", self.prefix)
    }
}

/// How often a planner publishes its [`proto::PlannerLoad`].
pub const LOAD_PERIOD: Duration = Duration::from_millis(100);

/// The most credit the callback's warm-hit budget holds
/// ([`ServerConfig::callback_share`]): after a quiet spell, this much
/// planning may run in the callback before the share limits it.
pub const CALLBACK_BURST: Duration = Duration::from_millis(2);

/// The callback's warm-hit budget: credit in seconds of planning, refilled
/// at `callback_share` seconds a second.
#[derive(Debug)]
struct Budget {
    share: f64,
    state: Mutex<(Instant, f64)>,
}

impl Budget {
    fn new(share: f64) -> Self {
        Self {
            share,
            state: Mutex::new((Instant::now(), CALLBACK_BURST.as_secs_f64() * share)),
        }
    }

    /// Whether the callback may plan now (credit left after the refill).
    fn available(&self) -> bool {
        if self.share <= 0.0 {
            return false;
        }
        let Ok(mut s) = self.state.lock() else {
            return false;
        };
        let now = Instant::now();
        let cap = CALLBACK_BURST.as_secs_f64() * self.share;
        s.1 = (s.1 + now.saturating_duration_since(s.0).as_secs_f64() * self.share).min(cap);
        s.0 = now;
        s.1 > 0.0
    }

    /// Charge `spent` of planning (a hit's or a miss's).
    fn charge(&self, spent: Duration) {
        if let Ok(mut s) = self.state.lock() {
            s.1 -= spent.as_secs_f64();
        }
    }
}

/// A planner's load and counters, as the workers keep them.
#[derive(Debug, Default)]
struct Load {
    queued: AtomicU32,
    busy: AtomicU32,
    computed: AtomicU64,
    refused: AtomicU64,
}

/// Raise the calling thread's nice value by `nice` (see
/// [`ServerConfig::worker_nice`]). On Linux `setpriority(PRIO_PROCESS,
/// tid)` applies to that one thread. Where it fails or the system has no
/// per-thread nice value, the worker runs at the process's priority and
/// says so in the log; planning is unaffected.
fn lower_priority(nice: i32) {
    if nice == 0 {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        let tid = rustix::thread::gettid();
        let now = rustix::process::getpriority_process(Some(tid)).unwrap_or(0);
        if let Err(e) = rustix::process::setpriority_process(Some(tid), now + nice) {
            tracing::warn!("cannot lower a query worker's priority: {e}");
        }
    }
    #[cfg(not(target_os = "linux"))]
    tracing::debug!("per-thread nice values are Linux only; the worker keeps its priority");
}

/// A query waiting for a worker.
struct Job {
    query: Query,
    received: Instant,
    /// Its request, when the callback has decoded it already.
    request: Option<Result<ValidRequest, proto::WireError>>,
}

/// The problem a stream solves, all but the state: a cached seed is reused
/// only for the same problem.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct CacheKey {
    stream: String,
    problem: Vec<u64>,
}

impl CacheKey {
    fn new(stream: &str, r: &SystemRequest) -> Self {
        Self {
            stream: stream.to_string(),
            problem: r.problem_key(),
        }
    }
}

/// A stream's last solution.
#[derive(Debug, Clone)]
struct CacheEntry {
    /// The plan's warm start, its `elapsed` set when it is used.
    warm: WarmStart,
    state_stamp: f64,
    stored: Instant,
}

/// What the workers share.
struct Shared {
    config: ServerConfig,
    planner_id: String,
    cache: Mutex<LruCache<CacheKey, CacheEntry>>,
    load: Load,
    budget: Budget,
}

/// Serve plans on `session` until `shutdown` completes. In-flight queries
/// are finished before it returns.
pub async fn run(
    session: Session,
    config: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    config.validate()?;
    let planner_id = if config.planner_id.is_empty() {
        session.zid().to_string()
    } else {
        config.planner_id.clone()
    };
    let workers = if config.workers == 0 {
        // With rig loops in this process, one core is left to them.
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        if config.rig.enabled {
            cores.saturating_sub(1).max(1)
        } else {
            cores
        }
    } else {
        config.workers
    };
    let cache_cap = NonZeroUsize::new(config.cache_size).unwrap_or(NonZeroUsize::MIN);
    let shared = Arc::new(Shared {
        config: config.clone(),
        planner_id: planner_id.clone(),
        cache: Mutex::new(LruCache::new(cache_cap)),
        load: Load::default(),
        budget: Budget::new(config.callback_share),
    });
    let (tx, rx) = sync_channel::<Job>(config.queue);
    let rx = Arc::new(Mutex::new(rx));
    let mut handles = Vec::with_capacity(workers);
    for i in 0..workers {
        let rx = Arc::clone(&rx);
        let shared = Arc::clone(&shared);
        let nice = config.worker_nice;
        let helpers = config.helper_count();
        let h = std::thread::Builder::new()
            .name(format!("flatland-plan-{i}"))
            .spawn(move || {
                lower_priority(nice);
                // Made here, after the priority: the helpers inherit it.
                let pool = Pool::new(helpers).unwrap_or_else(|e| {
                    tracing::warn!(
                        "cannot start a query worker's helper threads ({e}); it plans alone"
                    );
                    Pool::sequential()
                });
                // No `plan::warm_up` here: with it, the redundancy test of
                // a killed planner's rig failed in 4 of about 20 runs (the
                // rig held for want of a plan from its start), against 0
                // of 16 without; its gain through the service was below
                // this machine's noise (docs/service.md, "How the server works").
                worker(&rx, &shared, &pool);
            })
            .map_err(|e| ServerError::Config(format!("cannot start a worker thread: {e}")))?;
        handles.push(h);
    }
    let mut queryables = Vec::with_capacity(2);
    for key in [config.plan_key(), config.own_plan_key(&planner_id)] {
        let (tx, shared) = (tx.clone(), Arc::clone(&shared));
        let q = session
            .declare_queryable(key)
            .callback(move |query| enqueue(&tx, query, &shared))
            .await
            .map_err(ServerError::Zenoh)?;
        queryables.push(q);
    }
    drop(tx);
    let alive = format!("{}/planner/alive/{planner_id}", config.prefix);
    let token = session
        .liveliness()
        .declare_token(&alive)
        .await
        .map_err(ServerError::Zenoh)?;
    let rigs = if config.rig.enabled {
        Some(
            rig::RigLoops::start(
                &session,
                &config.prefix,
                &planner_id,
                config.rig.clone(),
                config.helper_count(),
            )
            .await
            .map_err(ServerError::Zenoh)?,
        )
    } else {
        None
    };
    let load_pub = session
        .declare_publisher(config.load_key(&planner_id))
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .await
        .map_err(ServerError::Zenoh)?;
    let served = rigs.as_ref().map(rig::RigLoops::served);
    let (load_shared, load_workers) = (Arc::clone(&shared), workers);
    let loads = tokio::spawn(async move {
        let mut every = tokio::time::interval(LOAD_PERIOD);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            every.tick().await;
            let rigs = served.as_ref().map(|s| s()).unwrap_or_default();
            let m = load_message(&load_shared, load_workers, rigs);
            if let Err(e) = load_pub.put(m.encode_to_vec()).await {
                tracing::debug!("cannot publish the load: {e}");
            }
        }
    });
    tracing::info!(key = %config.plan_key(), own = %config.own_plan_key(&planner_id), %alive, workers, queue = config.queue, rigs = config.rig.enabled, "planner serving");
    shutdown.await;
    tracing::info!("planner shutting down");
    loads.abort();
    if let Some(r) = rigs {
        r.stop().await;
    }
    // Undeclaring drops the callbacks and with them the queue's senders;
    // the workers finish what is queued and stop.
    let _ = token.undeclare().await;
    for q in queryables {
        let _ = q.undeclare().await;
    }
    let _ = tokio::task::spawn_blocking(move || {
        for h in handles {
            let _ = h.join();
        }
    })
    .await;
    Ok(())
}

/// The load message of now.
fn load_message(shared: &Shared, workers: usize, rigs: Vec<String>) -> proto::PlannerLoad {
    let l = &shared.load;
    proto::PlannerLoad {
        planner_id: shared.planner_id.clone(),
        workers: u32::try_from(workers).unwrap_or(u32::MAX),
        queued: l.queued.load(Ordering::Relaxed),
        busy: l.busy.load(Ordering::Relaxed),
        computed: l.computed.load(Ordering::Relaxed),
        refused: l.refused.load(Ordering::Relaxed),
        queue: u32::try_from(shared.config.queue).unwrap_or(u32::MAX),
        rigs,
    }
}

/// The zenoh callback: answer a warm hit, else stamp, queue, or refuse at
/// once.
fn enqueue(tx: &SyncSender<Job>, query: Query, shared: &Shared) {
    let received = Instant::now();
    let mut request = None;
    if shared.budget.available() {
        match answer_warm_hit(&query, received, shared) {
            None => return,
            Some(r) => request = Some(r),
        }
    }
    let planner_id = &shared.planner_id;
    let load = &shared.load;
    // Counted before the send: a worker may take the job at once.
    load.queued.fetch_add(1, Ordering::Relaxed);
    match tx.try_send(Job {
        query,
        received,
        request,
    }) {
        Ok(()) => {}
        Err(TrySendError::Full(job)) => {
            load.queued.fetch_sub(1, Ordering::Relaxed);
            load.refused.fetch_add(1, Ordering::Relaxed);
            tracing::debug!("queue full: OVERLOADED");
            reply(
                &job.query,
                &proto::error_reply(Code::Overloaded, "planner queue full", 0, planner_id),
            );
        }
        Err(TrySendError::Disconnected(job)) => {
            load.queued.fetch_sub(1, Ordering::Relaxed);
            load.refused.fetch_add(1, Ordering::Relaxed);
            reply(
                &job.query,
                &proto::error_reply(Code::Internal, "planner shutting down", 0, planner_id),
            );
        }
    }
}

/// In the callback: plan `query` if it is a stream's warm hit and answer
/// it (`None`); anything else (no stream, no cached seed, a warm miss, a
/// request that does not decode) is left to a worker, which answers it as
/// it always has, with the request as decoded here (`Some`). The time
/// spent is charged to the budget.
fn answer_warm_hit(
    query: &Query,
    received: Instant,
    shared: &Shared,
) -> Option<Result<ValidRequest, proto::WireError>> {
    let req = match decode(query) {
        Ok(r) if !r.stream_id.is_empty() => r,
        other => return Some(other),
    };
    let deadline = received + request_deadline(&req, shared);
    let start = Instant::now();
    // The request is moved into the plan; a miss hands the worker a copy.
    let kept = req.clone();
    let answer = plan_request(req, deadline, shared, Planning::WarmHitOnly);
    shared.budget.charge(start.elapsed());
    let Some(answer) = answer else {
        return Some(Ok(kept));
    };
    shared.load.computed.fetch_add(1, Ordering::Relaxed);
    reply(query, &answer);
    None
}

fn reply(query: &Query, r: &PlanReply) {
    if let Err(e) = query
        .reply(query.key_expr().clone(), r.encode_to_vec())
        .wait()
    {
        tracing::warn!("cannot reply: {e}");
    }
}

fn worker(rx: &Mutex<Receiver<Job>>, shared: &Shared, pool: &Pool) {
    let watch = Duration::from_micros(shared.config.worker_watch_us);
    let mut answered = Instant::now();
    loop {
        let mut job = {
            let Ok(guard) = rx.lock() else { return };
            match recv_watching(&guard, answered, watch, Watching::Yield) {
                Ok(job) => job,
                Err(_) => return,
            }
        };
        let load = &shared.load;
        load.queued.fetch_sub(1, Ordering::Relaxed);
        load.busy.fetch_add(1, Ordering::Relaxed);
        let (answer, planned) = handle(&mut job, shared, pool);
        load.busy.fetch_sub(1, Ordering::Relaxed);
        let counter = if planned {
            &load.computed
        } else {
            &load.refused
        };
        counter.fetch_add(1, Ordering::Relaxed);
        reply(&job.query, &answer);
        answered = Instant::now();
    }
}

/// Answer one query; `true` when it was planned (not refused unread,
/// invalid or late).
fn handle(job: &mut Job, shared: &Shared, pool: &Pool) -> (PlanReply, bool) {
    let id = &shared.planner_id;
    let decoded = job.request.take().unwrap_or_else(|| decode(&job.query));
    let req = match decoded {
        Ok(r) => r,
        Err(e) => return (proto::error_reply(e.code, e.message, 0, id), false),
    };
    let deadline = request_deadline(&req, shared);
    let waited = job.received.elapsed();
    if waited >= deadline {
        let late = proto::error_reply(
            Code::DeadlineExceeded,
            format!(
                "waited {} us in the queue, past the {} us deadline",
                waited.as_micros(),
                deadline.as_micros()
            ),
            req.request_id,
            id,
        );
        return (late, false);
    }
    let (request_id, received) = (req.request_id, job.received);
    let answer = plan_request(req, received + deadline, shared, Planning::Full(pool))
        .unwrap_or_else(|| {
            // Unreachable: a full plan always answers.
            proto::error_reply(Code::Internal, "no answer", request_id, id)
        });
    (answer, true)
}

/// A query's request, decoded and validated.
fn decode(query: &Query) -> Result<ValidRequest, proto::WireError> {
    let bytes = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    proto::decode_request(&bytes).and_then(|r| proto::validate_request(&r))
}

/// The request's deadline, or the service's default.
fn request_deadline(req: &ValidRequest, shared: &Shared) -> Duration {
    req.deadline
        .unwrap_or(Duration::from_millis(shared.config.default_deadline_ms))
}

/// How a request is planned.
#[derive(Clone, Copy)]
enum Planning<'a> {
    /// A worker's: warm, falling back to the cold search on `pool`.
    Full(&'a Pool),
    /// The callback's: the warm search alone, and only with a cached seed.
    WarmHitOnly,
}

/// Plan a validated request, warm when its stream has a seed; stops at
/// `deadline`, keeping a few percent back to send the answer. `None` only
/// for [`Planning::WarmHitOnly`], when there is no seed or it missed.
fn plan_request(
    mut req: ValidRequest,
    deadline: Instant,
    shared: &Shared,
    planning: Planning<'_>,
) -> Option<PlanReply> {
    let id = &shared.planner_id;
    let key = (!req.stream_id.is_empty()).then(|| CacheKey::new(&req.stream_id, &req.core));
    let mut seeded = false;
    if let Some(k) = &key {
        let ttl = Duration::from_secs_f64(shared.config.cache_ttl_s);
        if let Ok(mut cache) = shared.cache.lock() {
            if let Some(e) = cache.get(k) {
                let elapsed = req.state_stamp - e.state_stamp;
                if e.stored.elapsed() <= ttl && elapsed >= 0.0 && elapsed.is_finite() {
                    req.core.set_warm(WarmStart {
                        elapsed,
                        ..e.warm.clone()
                    });
                    seeded = true;
                }
            }
        }
    }
    let start = Instant::now();
    let stop_at = deadline
        .checked_sub(deadline.saturating_duration_since(start) / 20)
        .unwrap_or(deadline);
    let mut hit_deadline = false;
    let mut stop = || {
        let late = Instant::now() >= stop_at;
        hit_deadline |= late;
        late
    };
    let result = match planning {
        Planning::Full(pool) => req.core.plan_with(&mut stop, pool).map(Some),
        Planning::WarmHitOnly if seeded => req.core.plan_warm_hit(&mut stop),
        Planning::WarmHitOnly => Ok(None),
    };
    let solve_us = start.elapsed().as_secs_f64() * 1e6;
    Some(match result {
        Ok(None) => return None,
        Ok(Some(plan)) => {
            if let (Some(k), true) = (key, plan.feasible()) {
                remember(shared, k, &plan.warm_start(&req.core, 0.0), req.state_stamp);
            }
            let ctx = PlanContext {
                request_id: req.request_id,
                stream_id: req.stream_id.clone(),
                state_stamp: req.state_stamp,
                solve_us,
                planner_id: id.clone(),
                hit_deadline,
            };
            match proto::system_plan_to_wire(&plan, &req.core, &ctx) {
                Some(wire) => proto::plan_reply(wire),
                None => proto::error_reply(
                    Code::Internal,
                    "the planner answered for another system",
                    req.request_id,
                    id,
                ),
            }
        }
        Err(e) => proto::error_reply(proto::error_code(&e), e.to_string(), req.request_id, id),
    })
}

fn remember(shared: &Shared, key: CacheKey, warm: &WarmStart, state_stamp: f64) {
    if let Ok(mut cache) = shared.cache.lock() {
        cache.put(
            key,
            CacheEntry {
                warm: warm.clone(),
                state_stamp,
                stored: Instant::now(),
            },
        );
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn callback_share_is_checked_and_bounds_the_callbacks_planning() {
        let with = |callback_share| ServerConfig {
            callback_share,
            ..ServerConfig::default()
        };
        assert!(with(0.0).validate().is_ok() && with(1.0).validate().is_ok());
        for bad in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
            let e = with(bad).validate().unwrap_err().to_string();
            assert!(e.contains("callback_share"), "{e}");
        }
        // 0: the callback never plans.
        assert!(!Budget::new(0.0).available());
        // A share has credit at first; spent far beyond what it refills in
        // a test's lifetime, none.
        let b = Budget::new(1.0);
        assert!(b.available());
        b.charge(Duration::from_secs(3600));
        assert!(!b.available());
    }

    #[test]
    fn worker_nice_is_checked() {
        let with = |worker_nice| ServerConfig {
            worker_nice,
            ..ServerConfig::default()
        };
        assert_eq!(ServerConfig::default().worker_nice, 10);
        assert!(with(0).validate().is_ok() && with(19).validate().is_ok());
        for bad in [-1, 20, i32::MIN] {
            let e = with(bad).validate().unwrap_err().to_string();
            assert!(e.contains("worker_nice"), "{e}");
        }
        let parsed: ServerConfig = toml::from_str("worker_nice = 3").unwrap();
        assert_eq!(parsed.worker_nice, 3);
    }

    #[test]
    fn helpers_are_checked_and_resolved() {
        let with = |helpers| ServerConfig {
            helpers,
            ..ServerConfig::default()
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(ServerConfig::default().helper_count(), cores - 1);
        assert_eq!(with(0).helper_count(), 0);
        assert_eq!(with(3).helper_count(), 3);
        for bad in [-2, 257, i64::MIN] {
            let e = with(bad).validate().unwrap_err().to_string();
            assert!(e.contains("helpers"), "{e}");
        }
        let parsed: ServerConfig = toml::from_str("helpers = 0").unwrap();
        assert_eq!(parsed.helper_count(), 0);
    }
}
