//! `flatland-client`: the async client of the Flatland planning service,
//! for any Rust program on a zenoh network.
//!
//! [`Planner::connect`] wraps an open zenoh session. [`Planner::plan`]
//! sends a `flatland.v1.PlanRequest` and returns the `Plan`, or a typed
//! [`ClientError`]: a timeout, no planner on the network, or the planner's
//! own refusal with its code, or a denial by access control. Before its first query the client waits until
//! a planner's liveliness token is visible; a query that gets no reply at
//! all (a planner restarting, or dying mid-query) is sent again while the
//! deadline allows, so with several planners on the key, losing one loses no
//! request.
//!
//! With several planners, each query goes to one ([`Routing::Spread`], the
//! default): the client watches the planners' liveliness tokens and their
//! published loads, sends a request that names a stream to the stream's
//! rendezvous planner ([`flatland_proto::route`], so its warm start is
//! where its next request goes) and a streamless one to a planner drawn at
//! random by its workers, on the planner's own key `<prefix>/planner/<id>/plan`. A planner
//! that answers OVERLOADED, or not at all, is skipped for that request and
//! the next one is asked within the deadline. [`Routing::Shared`] sends to
//! the shared key, which every planner serves and computes.
//!
//! [`record`] writes what a zenoh session hears to MCAP with the protobuf
//! schemas (`flatland record`). [`loopback_config`] is the session that
//! in-process planners, bridges and views (`flatland demo`, `flatland view
//! --demo`) meet on.

pub mod record;

use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flatland_proto::{self as proto, Plan, PlanReply, PlanRequest, plan_error::Code, plan_reply};
use prost::Message;
use zenoh::Session;
use zenoh::query::{ConsolidationMode, QueryTarget};

/// A peer session on 127.0.0.1 only, multicast scouting and gossip off,
/// listening on the `listen` ports and connecting to the `connect` ones:
/// what a planner and its clients, bridges or view in one process meet on.
pub fn loopback_config(listen: &[u16], connect: &[u16]) -> Result<zenoh::Config, zenoh::Error> {
    let mut c = zenoh::Config::default();
    let eps = |ports: &[u16]| {
        let v: Vec<String> = ports
            .iter()
            .map(|p| format!("\"tcp/127.0.0.1:{p}\""))
            .collect();
        format!("[{}]", v.join(","))
    };
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", eps(listen)),
        ("connect/endpoints", eps(connect)),
    ] {
        c.insert_json5(k, &v)?;
    }
    Ok(c)
}

/// Client settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientConfig {
    /// Key-expression prefix, as the planner's.
    pub prefix: String,
    /// Longest wait for one attempt's reply; a slower attempt is abandoned
    /// and the request sent again (to the next planner).
    pub attempt_timeout: Duration,
    /// Which planners a query goes to.
    pub routing: Routing,
}

/// Which planners a query goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Routing {
    /// One planner per query, on its own key: a stream's rendezvous
    /// planner, else one drawn at random by its workers; the next on
    /// OVERLOADED or silence.
    #[default]
    Spread,
    /// The shared key: every planner computes the query, the first reply
    /// is taken (redundancy without throughput).
    Shared,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            prefix: "flatland".into(),
            attempt_timeout: Duration::from_millis(500),
            routing: Routing::Spread,
        }
    }
}

/// What the client knows of the planners: the live ones (liveliness), their
/// last published loads, and this client's queries in flight to each.
#[derive(Debug, Default)]
struct View {
    live: BTreeSet<String>,
    loads: HashMap<String, proto::PlannerLoad>,
    in_flight: HashMap<String, u32>,
}

/// The watch on the planners, declared at the first plan.
#[derive(Debug)]
struct Watch {
    _alive: zenoh::pubsub::Subscriber<()>,
    _loads: zenoh::pubsub::Subscriber<()>,
}

/// Consecutive prompt, empty answers (closed in under
/// [`PROMPT_EMPTY`]) while planners are visible, taken as a denial.
pub const DENIED_AFTER: u32 = 3;

/// An empty answer closed sooner than this is "prompt": no planner was
/// asked (a planner dying mid-query closes it after its link drops).
const PROMPT_EMPTY: Duration = Duration::from_millis(50);

/// Why a plan did not come back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// No reply within the timeout.
    #[error("no reply within the timeout")]
    Timeout,
    /// No planner's liveliness token was seen within the timeout.
    #[error("no planner on the network (no liveliness token under {0})")]
    NoPlanner(String),
    /// The planner refused the request.
    #[error("planner refused the request: {code:?}: {message}")]
    Rejected {
        /// The planner's code.
        code: Code,
        /// Its message.
        message: String,
    },
    /// Planners are alive but queries on the key are closed at once with no
    /// reply, again and again: the router's access control denies this
    /// client the query (zenoh answers a denied query with an empty final
    /// reply at once), or every planner drops it.
    #[error(
        "planners are alive but none answered {DENIED_AFTER} queries on {0}: access control denies this client the query"
    )]
    Denied(String),
    /// The reply could not be decoded.
    #[error("undecodable reply: {0}")]
    Decode(String),
    /// zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// A handle on the planning service.
#[derive(Debug, Clone)]
pub struct Planner {
    session: Session,
    config: ClientConfig,
    plan_key: String,
    alive_key: String,
    /// A planner was seen (and answered): later plans skip the liveliness
    /// check. Cleared when a query gets no reply at all.
    ready: Arc<AtomicBool>,
    view: Arc<Mutex<View>>,
    watch: Arc<tokio::sync::OnceCell<Watch>>,
    /// With `salt`, the random draw of each streamless request's planner.
    counter: Arc<AtomicU64>,
    /// Differs between clients, so that two clients do not draw alike.
    salt: u64,
    /// Queries on the planners' own keys were closed at once, empty, while
    /// they are alive (access control that allows only the shared key):
    /// this client uses the shared key from then on.
    own_keys_denied: Arc<AtomicBool>,
}

/// Leaves the in-flight count when the attempt ends, however it ends.
struct InFlight<'a>(&'a Mutex<View>, String);

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        if let Ok(mut v) = self.0.lock() {
            if let Some(n) = v.in_flight.get_mut(&self.1) {
                *n = n.saturating_sub(1);
            }
        }
    }
}

impl Planner {
    /// A client on `session`. Cheap: nothing is sent until the first plan.
    pub fn connect(session: Session, config: ClientConfig) -> Self {
        let plan_key = format!("{}/planner/plan", config.prefix);
        let alive_key = format!("{}/planner/alive/*", config.prefix);
        Self {
            session,
            config,
            plan_key,
            alive_key,
            ready: Arc::new(AtomicBool::new(false)),
            view: Arc::default(),
            watch: Arc::default(),
            counter: Arc::default(),
            salt: {
                use std::hash::{BuildHasher, Hasher};
                let mut h = std::collections::hash_map::RandomState::new().build_hasher();
                h.write_u32(std::process::id());
                h.finish()
            },
            own_keys_denied: Arc::default(),
        }
    }

    /// Subscribe to the planners' liveliness and loads (once).
    async fn watch(&self) -> Result<(), ClientError> {
        self.watch
            .get_or_try_init(|| async {
                let zerr = |e: zenoh::Error| ClientError::Zenoh(e.to_string());
                let view = Arc::clone(&self.view);
                let alive = self
                    .session
                    .liveliness()
                    .declare_subscriber(&self.alive_key)
                    .history(true)
                    .callback(move |s| {
                        let id = s.key_expr().as_str().rsplit('/').next().unwrap_or_default();
                        if let Ok(mut v) = view.lock() {
                            if s.kind() == zenoh::sample::SampleKind::Put {
                                v.live.insert(id.to_string());
                            } else {
                                v.live.remove(id);
                                v.loads.remove(id);
                            }
                        }
                    })
                    .await
                    .map_err(zerr)?;
                let view = Arc::clone(&self.view);
                let loads = self
                    .session
                    .declare_subscriber(format!("{}/planner/*/load", self.config.prefix))
                    .callback(move |s| {
                        let Ok(l) = proto::decode::<proto::PlannerLoad>(&s.payload().to_bytes())
                        else {
                            return;
                        };
                        if let Ok(mut v) = view.lock() {
                            if v.live.contains(&l.planner_id) {
                                v.loads.insert(l.planner_id.clone(), l);
                            }
                        }
                    })
                    .await
                    .map_err(zerr)?;
                Ok(Watch {
                    _alive: alive,
                    _loads: loads,
                })
            })
            .await
            .map(|_| ())
    }

    /// The live planners in the order this request should ask them:
    /// a stream's rendezvous order, or a random order weighted by workers.
    fn order(&self, request: &PlanRequest, skip: &HashSet<String>) -> Vec<String> {
        let Ok(v) = self.view.lock() else {
            return Vec::new();
        };
        let live = v
            .live
            .iter()
            .map(String::as_str)
            .filter(|p| !skip.contains(*p));
        if !request.stream_id.is_empty() {
            return flatland_proto::route::rank(&request.stream_id, live)
                .into_iter()
                .map(str::to_string)
                .collect();
        }
        // A weighted random order: planner p weighs its workers / (1 +
        // this client's queries in flight to it). Not by the published
        // queues: they are up to a tenth of a second old, and choosing by
        // them sends every client to the planner that looked idle until the
        // next load message (measured with `bench load`, two planners of
        // one worker, 8 clients, three-bats: 888 to 1,009 plans/s by the
        // queues, 1,121 to 1,194 at random). A backed-up planner answers
        // OVERLOADED and the next one is asked.
        let key = format!(
            "{}:{}",
            self.counter.fetch_add(1, Ordering::Relaxed),
            self.salt
        );
        let mut keyed: Vec<(f64, &str)> = live
            .map(|p| {
                let mine = f64::from(v.in_flight.get(p).copied().unwrap_or(0));
                let workers = v.loads.get(p).map_or(1.0, |l| f64::from(l.workers.max(1)));
                let w = workers / (1.0 + mine);
                // Efraimidis-Spirakis: u^(1/w) for u uniform in (0, 1),
                // largest first, is a weighted random order.
                let u = (flatland_proto::route::weight(&key, p) >> 11) as f64 / (1u64 << 53) as f64;
                (u.max(f64::MIN_POSITIVE).powf(1.0 / w), p)
            })
            .collect();
        keyed.sort_by(|a, b| b.0.total_cmp(&a.0));
        keyed.into_iter().map(|(_, p)| p.to_string()).collect()
    }

    /// Ids of the planners whose liveliness tokens are visible now.
    pub async fn planners(&self) -> Result<Vec<String>, ClientError> {
        self.planners_within(Duration::from_millis(200)).await
    }

    /// [`Planner::planners`], answered within `limit` (at least 1 ms).
    async fn planners_within(&self, limit: Duration) -> Result<Vec<String>, ClientError> {
        let replies = self
            .session
            .liveliness()
            .get(&self.alive_key)
            .timeout(limit.max(Duration::from_millis(1)))
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        let mut out = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                out.push(
                    s.key_expr()
                        .as_str()
                        .rsplit('/')
                        .next()
                        .unwrap_or_default()
                        .to_string(),
                );
            }
        }
        Ok(out)
    }

    /// Wait until a planner is visible, or `timeout` (never past it: each
    /// liveliness query gets at most the time left).
    pub async fn wait_for_planner(&self, timeout: Duration) -> Result<(), ClientError> {
        let end = Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if !self
                .planners_within(left.min(Duration::from_millis(200)))
                .await?
                .is_empty()
            {
                return Ok(());
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::NoPlanner(self.alive_key.clone()));
            }
            tokio::time::sleep(left.min(Duration::from_millis(20))).await;
        }
    }

    /// Plan, within `timeout`. The request's `deadline_us`, when 0, is set
    /// to the time left, so the planner stops in time to answer.
    pub async fn plan(
        &self,
        request: &PlanRequest,
        timeout: Duration,
    ) -> Result<Plan, ClientError> {
        let end = Instant::now() + timeout;
        if !self.ready.load(Ordering::Relaxed) {
            self.wait_for_planner(timeout).await?;
            self.ready.store(true, Ordering::Relaxed);
        }
        let spread = self.config.routing == Routing::Spread;
        if spread {
            self.watch().await?;
            // The watch's history comes in shortly after it is declared.
            let fill = Instant::now() + Duration::from_millis(200);
            while self.view.lock().is_ok_and(|v| v.live.is_empty())
                && Instant::now() < fill.min(end)
            {
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        }
        let mut prompt_empties = 0;
        let mut skip: HashSet<String> = HashSet::new();
        let mut overloaded: Option<ClientError> = None;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(overloaded.unwrap_or(ClientError::Timeout));
            }
            let mut req = request.clone();
            if req.deadline_us == 0 {
                req.deadline_us = left.as_micros().max(1) as u64;
            }
            let attempt = left.min(self.config.attempt_timeout);
            // One planner's own key, or the shared key.
            let target = if spread && !self.own_keys_denied.load(Ordering::Relaxed) {
                let mut order = self.order(&req, &skip);
                if order.is_empty() && !skip.is_empty() {
                    // Every live planner was tried: start the round again.
                    skip.clear();
                    tokio::time::sleep(Duration::from_millis(2)).await;
                    order = self.order(&req, &skip);
                }
                order.into_iter().next()
            } else {
                None
            };
            let sent = Instant::now();
            let got = match &target {
                Some(id) => {
                    let key = format!("{}/planner/{id}/plan", self.config.prefix);
                    if let Ok(mut v) = self.view.lock() {
                        *v.in_flight.entry(id.clone()).or_default() += 1;
                    }
                    let _left = InFlight(&self.view, id.clone());
                    self.attempt(&key, &req, attempt).await?
                }
                None => self.attempt(&self.plan_key, &req, attempt).await?,
            };
            if let Some(reply) = got {
                return match reply.result {
                    Some(plan_reply::Result::Plan(p)) => Ok(p),
                    Some(plan_reply::Result::Error(e)) => {
                        let err = ClientError::Rejected {
                            code: Code::try_from(e.code).unwrap_or(Code::Unspecified),
                            message: e.message,
                        };
                        match &target {
                            // A busy planner: ask the next one.
                            Some(id) if e.code == Code::Overloaded as i32 => {
                                tracing::debug!(planner = %id, "overloaded: the next planner");
                                skip.insert(id.clone());
                                overloaded = Some(err);
                                continue;
                            }
                            _ => Err(err),
                        }
                    }
                    None => Err(ClientError::Decode("empty PlanReply".into())),
                };
            }
            if let Some(id) = &target {
                // Silence from one planner: the next one, at once.
                skip.insert(id.clone());
                if sent.elapsed() < PROMPT_EMPTY
                    && self.view.lock().is_ok_and(|v| v.live.contains(id))
                {
                    prompt_empties += 1;
                    if prompt_empties >= DENIED_AFTER {
                        tracing::warn!(
                            "queries on the planners' own keys are denied: using the shared key {}",
                            self.plan_key
                        );
                        self.own_keys_denied.store(true, Ordering::Relaxed);
                        prompt_empties = 0;
                    }
                } else if sent.elapsed() >= PROMPT_EMPTY {
                    prompt_empties = 0;
                }
                continue;
            }
            // No reply at all: the planner went away mid-query, none is
            // matching yet, or the query is denied. Try again while time is
            // left, checking first that some planner is still alive; a
            // query closed at once, again and again, while planners are
            // visible is a denial, said so now rather than at the deadline.
            let left = end.saturating_duration_since(Instant::now());
            if sent.elapsed() < PROMPT_EMPTY
                && !self
                    .planners_within(left.min(Duration::from_millis(200)))
                    .await?
                    .is_empty()
            {
                prompt_empties += 1;
                if prompt_empties >= DENIED_AFTER {
                    return Err(ClientError::Denied(self.plan_key.clone()));
                }
            } else {
                prompt_empties = 0;
            }
            self.ready.store(false, Ordering::Relaxed);
            tokio::time::sleep(Duration::from_millis(5)).await;
            let left = end.saturating_duration_since(Instant::now());
            if self.wait_for_planner(left).await.is_ok() {
                self.ready.store(true, Ordering::Relaxed);
            }
        }
    }

    /// One query on `key`; `None` when no planner replied.
    ///
    /// Without consolidation: zenoh's default for a query (`Auto`, which is
    /// `Latest` without a time range) holds every reply back until each
    /// queryable has closed its query, and a planner closes it only after
    /// its worker has sent the answer. The first answer is all this takes,
    /// so it is taken as it arrives. Measured with `flatland bench rtt`
    /// (five runs of each binary, in turn, the echo timed the same way):
    /// warm one-bat plan over the bare echo, median 1.21 to 1.33 held back,
    /// 1.13 to 1.24 not.
    async fn attempt(
        &self,
        key: &str,
        req: &PlanRequest,
        timeout: Duration,
    ) -> Result<Option<PlanReply>, ClientError> {
        let replies = self
            .session
            .get(key)
            .payload(req.encode_to_vec())
            .target(QueryTarget::BestMatching)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        while let Ok(r) = replies.recv_async().await {
            match r.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    return proto::decode::<PlanReply>(&bytes)
                        .map(Some)
                        .map_err(|e| ClientError::Decode(e.message));
                }
                Err(e) => tracing::debug!("error reply: {:?}", e.payload().to_bytes()),
            }
        }
        Ok(None)
    }
}
