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
//! [`record`] writes what a zenoh session hears to MCAP with the protobuf
//! schemas (`flatland record`).

pub mod record;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use flatland_proto::{self as proto, Plan, PlanReply, PlanRequest, plan_error::Code, plan_reply};
use prost::Message;
use zenoh::Session;
use zenoh::query::QueryTarget;

/// Client settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientConfig {
    /// Key-expression prefix, as the planner's.
    pub prefix: String,
    /// Longest wait for one attempt's reply; a slower attempt is abandoned
    /// and the request sent again (to whichever planner answers best).
    pub attempt_timeout: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            prefix: "flatland".into(),
            attempt_timeout: Duration::from_millis(500),
        }
    }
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
        }
    }

    /// Ids of the planners whose liveliness tokens are visible now.
    pub async fn planners(&self) -> Result<Vec<String>, ClientError> {
        let replies = self
            .session
            .liveliness()
            .get(&self.alive_key)
            .timeout(Duration::from_millis(200))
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

    /// Wait until a planner is visible, or `timeout`.
    pub async fn wait_for_planner(&self, timeout: Duration) -> Result<(), ClientError> {
        let end = Instant::now() + timeout;
        loop {
            if !self.planners().await?.is_empty() {
                return Ok(());
            }
            if Instant::now() >= end {
                return Err(ClientError::NoPlanner(self.alive_key.clone()));
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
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
        let mut prompt_empties = 0;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout);
            }
            let mut req = request.clone();
            if req.deadline_us == 0 {
                req.deadline_us = left.as_micros().max(1) as u64;
            }
            let attempt = left.min(self.config.attempt_timeout);
            let sent = Instant::now();
            if let Some(reply) = self.attempt(&req, attempt).await? {
                return match reply.result {
                    Some(plan_reply::Result::Plan(p)) => Ok(p),
                    Some(plan_reply::Result::Error(e)) => Err(ClientError::Rejected {
                        code: Code::try_from(e.code).unwrap_or(Code::Unspecified),
                        message: e.message,
                    }),
                    None => Err(ClientError::Decode("empty PlanReply".into())),
                };
            }
            // No reply at all: the planner went away mid-query, none is
            // matching yet, or the query is denied. Try again while time is
            // left, checking first that some planner is still alive; a
            // query closed at once, again and again, while planners are
            // visible is a denial, said so now rather than at the deadline.
            if sent.elapsed() < PROMPT_EMPTY && !self.planners().await?.is_empty() {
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

    /// One query; `None` when no planner replied.
    async fn attempt(
        &self,
        req: &PlanRequest,
        timeout: Duration,
    ) -> Result<Option<PlanReply>, ClientError> {
        let replies = self
            .session
            .get(&self.plan_key)
            .payload(req.encode_to_vec())
            .target(QueryTarget::BestMatching)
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
