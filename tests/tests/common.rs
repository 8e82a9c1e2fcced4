//! Helpers every integration test shares: loopback-only zenoh configs,
//! free ports, in-process planners, and a timeout on every await.

use std::time::Duration;

use flatland_server::ServerConfig;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Await with a timeout; a hang is a failure that says where.
#[macro_export]
macro_rules! ztimeout {
    ($f:expr) => {
        tokio::time::timeout(Duration::from_secs(20), $f)
            .await
            .expect(concat!("timed out: ", stringify!($f)))
    };
}

/// Who may run now. The real-time loop tests each run a 1 kHz loop
/// against the wall clock: they take the turn alone ([`real_time_turn`]),
/// since on a 2-core machine anything beside them (another loop, a solver
/// flood, a Python process) would be testing the scheduler, not the
/// bridge. Every other test shares it ([`shared_turn`],
/// [`shared_turn_blocking`]).
static TURN: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

pub async fn real_time_turn() -> tokio::sync::RwLockWriteGuard<'static, ()> {
    TURN.write().await
}

pub async fn shared_turn() -> tokio::sync::RwLockReadGuard<'static, ()> {
    TURN.read().await
}

/// [`shared_turn`] for a test that is not async.
pub fn shared_turn_blocking() -> tokio::sync::RwLockReadGuard<'static, ()> {
    TURN.blocking_read()
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn zconfig(listen: &[u16], connect: &[u16]) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    let eps = |ports: &[u16]| serde_json_like(ports);
    c.insert_json5("listen/endpoints", &eps(listen)).unwrap();
    c.insert_json5("connect/endpoints", &eps(connect)).unwrap();
    c
}

fn serde_json_like(ports: &[u16]) -> String {
    let v: Vec<String> = ports
        .iter()
        .map(|p| format!("\"tcp/127.0.0.1:{p}\""))
        .collect();
    format!("[{}]", v.join(","))
}

/// A planner running in this process.
pub struct Server {
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<()>,
    session: zenoh::Session,
}

impl Server {
    pub async fn start(listen: u16, connect: &[u16], config: ServerConfig) -> Self {
        Self::start_on(zconfig(&[listen], connect), config).await
    }

    /// On a session of `zc`.
    pub async fn start_on(zc: zenoh::Config, config: ServerConfig) -> Self {
        let session = ztimeout!(zenoh::open(zc)).unwrap();
        let (tx, rx) = oneshot::channel::<()>();
        let s = session.clone();
        let task = tokio::spawn(async move {
            flatland_server::run(s, config, async {
                let _ = rx.await;
            })
            .await
            .unwrap();
        });
        Self {
            stop: Some(tx),
            task,
            session,
        }
    }

    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        ztimeout!(self.task).unwrap();
        ztimeout!(self.session.close()).unwrap();
    }
}
