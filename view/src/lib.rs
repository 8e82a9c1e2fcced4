//! `flatland-view`: the live view. A zenoh node that hears the rigs and
//! hoppers (`<prefix>/rig/*/{estimate,status,plan}`,
//! `<prefix>/hopper/*/{estimate,status}`, a simulation's
//! `<prefix>/sim/*/truth`, and the liveliness tokens of rigs, hoppers and
//! planners) and serves one page that draws them live and, when allowed,
//! sets a rig's goal.
//!
//! - [`scene`]: what it knows, decoded and checked, in the table's frame,
//!   and what it dropped; [`scene::Scene::snapshot`] is the page's frame.
//! - [`run`]: the node. One task takes a snapshot at the page's rate
//!   ([`ViewConfig::rate_hz`]), only while a page is connected, and hands
//!   the serialised frame to every page through a `watch` channel: a page
//!   always gets the newest frame, a slow one skips frames and is never
//!   queued for, and one that stops reading is closed. The page is one
//!   HTML file and one script compiled into the binary: no outside
//!   network.
//! - The demo (`flatland view --demo`: the planner and simulated rigs in
//!   the same process, and a switch that stops and starts the planner) is
//!   a scenario, `flatland_scenarios::view_demo`; [`run`] takes its switch.
//!
//! The page's socket speaks JSON: frames out, commands in (`{"type":
//! "goal", "rig": "sim", "mode": "juggle", "goal": [35, 35]}`, goals in the
//! table's frame; `{"type": "planner", "run": false}` in the demo;
//! `{"type": "fps", "fps": 59.9}`, the page's own frame rate). Anything
//! else is counted, answered with an error, and changes nothing.

mod http;
pub mod scene;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use tokio::sync::watch;
use zenoh::Session;

use crate::scene::{FrameInfo, Scene};

/// The view's settings.
#[derive(Debug, Clone)]
pub struct ViewConfig {
    /// Key prefix.
    pub prefix: String,
    /// Where the page is served.
    pub http: SocketAddr,
    /// Rigs to watch by name (each subscribed on its own keys, as access
    /// control that allows one rig wants); empty: every rig (`*`).
    pub rigs: Vec<String>,
    /// Hoppers to watch by name; empty: every hopper.
    pub hoppers: Vec<String>,
    /// The page may set goals (the buttons show; zenoh's access control
    /// still decides whether a put reaches the rig).
    pub control: bool,
    /// Frames a second to each page.
    pub rate_hz: f64,
    /// Most pages at once; more are refused (HTTP 503) and counted.
    pub max_clients: usize,
    /// A page whose socket takes longer than this to take one frame is
    /// closed.
    pub send_timeout: Duration,
    /// Most commands a second from one page; more are refused.
    pub max_commands_per_s: u32,
}

impl Default for ViewConfig {
    fn default() -> Self {
        Self {
            prefix: "flatland".into(),
            http: SocketAddr::from(([127, 0, 0, 1], 8080)),
            rigs: Vec::new(),
            hoppers: Vec::new(),
            control: false,
            rate_hz: 60.0,
            max_clients: 64,
            send_timeout: Duration::from_secs(2),
            max_commands_per_s: 20,
        }
    }
}

impl ViewConfig {
    /// Check the settings.
    pub fn validate(&self) -> Result<(), ViewError> {
        if !(self.rate_hz.is_finite() && (1.0..=240.0).contains(&self.rate_hz)) {
            return Err(ViewError::Config("rate_hz must be 1..=240".into()));
        }
        if self.max_clients == 0 || self.max_clients > 10_000 {
            return Err(ViewError::Config("max_clients must be 1..=10000".into()));
        }
        if self.prefix.is_empty() || self.prefix.contains(['*', '$', '?', '#']) {
            return Err(ViewError::Config(format!(
                "prefix {:?} must be a plain key",
                self.prefix
            )));
        }
        for n in self.rigs.iter().chain(&self.hoppers) {
            if !scene::valid_name(n) {
                return Err(ViewError::Config(format!(
                    "{n:?} is not a rig or hopper name (one plain key chunk)"
                )));
            }
        }
        Ok(())
    }
}

/// Why the view could not run.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// Bad settings.
    #[error("view config: {0}")]
    Config(String),
    /// zenoh refused a declaration on a key.
    #[error("zenoh, {key}: {source}")]
    Zenoh {
        /// The key.
        key: String,
        /// zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// The HTTP address could not be bound, or serving failed.
    #[error("http {addr}: {why}")]
    Http {
        /// The address.
        addr: SocketAddr,
        /// Why.
        why: String,
    },
}

/// What `/stats` reports, and [`run`] returns.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ViewStats {
    /// Messages taken from zenoh.
    pub taken: u64,
    /// Frames serialised (one per tick while a page is connected).
    pub frames_made: u64,
    /// Frames sent, all pages.
    pub frames_sent: u64,
    /// Pages connected now.
    pub clients: usize,
    /// Pages ever connected.
    pub connections: u64,
    /// The frame rates the pages report of themselves (their
    /// requestAnimationFrame draws per second), the newest first.
    pub page_fps: Vec<f64>,
    /// Bytes of the last frame.
    pub frame_bytes: usize,
    /// What was dropped.
    pub dropped: scene::Dropped,
}

/// The view's shared state: the scene, the counters, the frames.
pub(crate) struct Shared {
    pub(crate) cfg: ViewConfig,
    pub(crate) scene: Mutex<Scene>,
    pub(crate) stats: Mutex<ViewStats>,
    pub(crate) frames: watch::Receiver<(u64, Utf8Bytes)>,
    pub(crate) session: Session,
    pub(crate) planner_switch: Option<watch::Sender<bool>>,
    pub(crate) clients: std::sync::atomic::AtomicUsize,
    pub(crate) goal_sequence: std::sync::atomic::AtomicU64,
}

impl Shared {
    pub(crate) fn lock_scene(&self) -> std::sync::MutexGuard<'_, Scene> {
        self.scene
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(crate) fn lock_stats(&self) -> std::sync::MutexGuard<'_, ViewStats> {
        self.stats
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(crate) fn stats(&self) -> ViewStats {
        let mut s = self.lock_stats().clone();
        let scene = self.lock_scene();
        s.taken = scene.taken();
        s.dropped = scene.dropped().clone();
        s.clients = self.clients.load(std::sync::atomic::Ordering::Relaxed);
        s
    }
}

/// A running view's address, once bound.
pub type Bound = tokio::sync::oneshot::Sender<SocketAddr>;

/// Run the view on `session` until `shutdown` completes. `bound`, if given,
/// gets the address the page is served on (useful with port 0).
/// `planner_switch` is the demo's: the page shows a planner on/off switch
/// and sends its state here.
pub async fn run(
    session: Session,
    cfg: ViewConfig,
    planner_switch: Option<watch::Sender<bool>>,
    bound: Option<Bound>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<ViewStats, ViewError> {
    cfg.validate()?;
    let (frame_tx, frame_rx) = watch::channel((0u64, Utf8Bytes::from_static("")));
    let shared = Arc::new(Shared {
        scene: Mutex::new(Scene::new(&cfg.prefix)),
        stats: Mutex::new(ViewStats::default()),
        frames: frame_rx,
        session: session.clone(),
        planner_switch,
        clients: std::sync::atomic::AtomicUsize::new(0),
        goal_sequence: std::sync::atomic::AtomicU64::new(goal_epoch()),
        cfg,
    });
    let _subscribers = subscribe(&shared).await?;
    let listener = tokio::net::TcpListener::bind(shared.cfg.http)
        .await
        .map_err(|e| ViewError::Http {
            addr: shared.cfg.http,
            why: e.to_string(),
        })?;
    let addr = listener.local_addr().map_err(|e| ViewError::Http {
        addr: shared.cfg.http,
        why: e.to_string(),
    })?;
    tracing::info!("view on http://{addr}/");
    if let Some(b) = bound {
        let _ = b.send(addr);
    }
    let framer = tokio::spawn(frames(Arc::clone(&shared), frame_tx));
    let served = http::serve(listener, Arc::clone(&shared), shutdown).await;
    framer.abort();
    served.map_err(|why| ViewError::Http { addr, why })?;
    Ok(shared.stats())
}

/// Goal sequences start from the wall clock in ms, as `flatland goal`'s,
/// so a restarted view's goals are new to the bridge.
pub fn goal_epoch() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_millis() as u64)
}

/// The subscribers that fill the scene; dropped, they undeclare.
struct Subscribers {
    _data: Vec<zenoh::pubsub::Subscriber<()>>,
    _tokens: Vec<zenoh::pubsub::Subscriber<()>>,
}

async fn subscribe(shared: &Arc<Shared>) -> Result<Subscribers, ViewError> {
    let p = &shared.cfg.prefix;
    let names = |v: &[String]| -> Vec<String> {
        if v.is_empty() {
            vec!["*".into()]
        } else {
            v.to_vec()
        }
    };
    let mut keys = Vec::new();
    let mut tokens = vec![format!("{p}/planner/alive/*")];
    for r in names(&shared.cfg.rigs) {
        for what in ["estimate", "status", "plan"] {
            keys.push(format!("{p}/rig/{r}/{what}"));
        }
        keys.push(format!("{p}/sim/{r}/truth"));
        tokens.push(format!("{p}/rig/{r}/alive"));
    }
    for h in names(&shared.cfg.hoppers) {
        for what in ["estimate", "status"] {
            keys.push(format!("{p}/hopper/{h}/{what}"));
        }
        tokens.push(format!("{p}/hopper/{h}/alive"));
    }
    let zerr = |k: &str, e: zenoh::Error| ViewError::Zenoh {
        key: k.into(),
        source: e,
    };
    let mut data = Vec::new();
    for k in keys {
        let s = Arc::clone(shared);
        let sub = shared
            .session
            .declare_subscriber(&k)
            .callback(move |sample| {
                let payload = sample.payload().to_bytes();
                s.lock_scene()
                    .ingest(sample.key_expr().as_str(), &payload, Instant::now());
            })
            .await
            .map_err(|e| zerr(&k, e))?;
        data.push(sub);
    }
    let mut live = Vec::new();
    for k in tokens {
        let s = Arc::clone(shared);
        let sub = shared
            .session
            .liveliness()
            .declare_subscriber(&k)
            .history(true)
            .callback(move |sample| {
                let alive = sample.kind() == zenoh::sample::SampleKind::Put;
                s.lock_scene().liveliness(sample.key_expr().as_str(), alive);
            })
            .await
            .map_err(|e| zerr(&k, e))?;
        live.push(sub);
    }
    Ok(Subscribers {
        _data: data,
        _tokens: live,
    })
}

/// Make a frame each tick while a page is connected, and hand it on.
async fn frames(shared: Arc<Shared>, tx: watch::Sender<(u64, Utf8Bytes)>) {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / shared.cfg.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut number = 0u64;
    loop {
        tick.tick().await;
        // No page, no work: a closed tab costs nothing.
        if shared.clients.load(std::sync::atomic::Ordering::Relaxed) == 0 {
            continue;
        }
        number += 1;
        let info = FrameInfo {
            clients: shared.clients.load(std::sync::atomic::Ordering::Relaxed),
            control: shared.cfg.control,
            planner_switch: shared.planner_switch.as_ref().map(|s| *s.borrow()),
        };
        let frame = shared.lock_scene().snapshot(Instant::now(), &info);
        let text = match serde_json::to_string(&Numbered {
            frame: number,
            scene: &frame,
        }) {
            Ok(t) => t,
            Err(e) => {
                tracing::error!("frame not serialised: {e}");
                continue;
            }
        };
        {
            let mut st = shared.lock_stats();
            st.frames_made += 1;
            st.frame_bytes = text.len();
        }
        tx.send_replace((number, Utf8Bytes::from(text)));
    }
}

#[derive(Serialize)]
struct Numbered<'a> {
    frame: u64,
    #[serde(flatten)]
    scene: &'a scene::Frame,
}
