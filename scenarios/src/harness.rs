//! Planners in this process, on loopback: what the demo, the rally, the
//! hopper's course, the view's demo and the integration tests run their
//! robots against. One harness, so every scenario meets its planner the
//! same way.

use flatland_server::ServerConfig;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use zenoh::Session;

use crate::ScenarioError;

/// A free TCP port on 127.0.0.1 (bound and released: a port a test or a
/// scenario may listen on next).
pub fn free_port() -> Result<u16, ScenarioError> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| ScenarioError::Io {
            what: "a free loopback port".into(),
            source: e,
        })?
        .port())
}

/// The loopback config every scenario opens its sessions with
/// ([`flatland_client::loopback_config`]: peer, 127.0.0.1 only, multicast
/// scouting and gossip off).
pub fn loopback(listen: &[u16], connect: &[u16]) -> Result<zenoh::Config, ScenarioError> {
    flatland_client::loopback_config(listen, connect).map_err(ScenarioError::Zenoh)
}

/// Open a session.
pub async fn open(c: zenoh::Config) -> Result<Session, ScenarioError> {
    zenoh::open(c).await.map_err(ScenarioError::Zenoh)
}

/// A planning server running as a task of this process, on a session of
/// its own.
pub struct InProcessPlanner {
    session: Session,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), flatland_server::ServerError>>,
}

impl InProcessPlanner {
    /// A planner listening on `listen` and connecting to `connect`
    /// (loopback ports).
    pub async fn start(
        listen: &[u16],
        connect: &[u16],
        config: ServerConfig,
    ) -> Result<Self, ScenarioError> {
        Self::start_on(loopback(listen, connect)?, config).await
    }

    /// A planner on a session of `zc`.
    pub async fn start_on(zc: zenoh::Config, config: ServerConfig) -> Result<Self, ScenarioError> {
        let session = open(zc).await?;
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(flatland_server::run(session.clone(), config, async {
            let _ = rx.await;
        }));
        Ok(Self {
            session,
            stop: Some(tx),
            task,
        })
    }

    /// The planner's session.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Stop the server and close its session; the server's own error if it
    /// had failed.
    pub async fn stop(mut self) -> Result<(), ScenarioError> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        let r = (&mut self.task).await;
        let _ = self.session.close().await;
        r??;
        Ok(())
    }
}

/// A planner in this process on a free loopback port, and a second session
/// connected to it: what `demo`, `demo --rally` and `hop` run their robot
/// on. One worker: the machine is shared with the robot's loop.
pub struct LocalPlanner {
    planner: InProcessPlanner,
    /// The robot's session, connected to the planner's.
    pub robot_session: Session,
    port: u16,
}

impl LocalPlanner {
    /// Start one.
    pub async fn start() -> Result<Self, ScenarioError> {
        let port = free_port()?;
        let planner = InProcessPlanner::start(
            &[port],
            &[],
            ServerConfig {
                workers: 1,
                ..ServerConfig::default()
            },
        )
        .await?;
        let robot_session = open(loopback(&[], &[port])?).await?;
        Ok(Self {
            planner,
            robot_session,
            port,
        })
    }

    /// The planner's session.
    pub fn planner_session(&self) -> &Session {
        self.planner.session()
    }

    /// The planner's loopback port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Another session connected to the planner (the caller closes it).
    pub async fn connect(&self) -> Result<Session, ScenarioError> {
        open(loopback(&[], &[self.port])?).await
    }

    /// Stop the planner and close both sessions.
    pub async fn stop(self) -> Result<(), ScenarioError> {
        let _ = self.robot_session.close().await;
        self.planner.stop().await
    }
}

/// Wait until `session` sees a liveliness token on `key` (a bridge's
/// `<prefix>/rig/<rig>/alive`, a planner's `<prefix>/planner/alive/*`),
/// or `within` has passed: the condition a scenario waits on before it
/// talks to a node, in place of a fixed sleep.
pub async fn wait_alive(
    session: &Session,
    key: &str,
    within: std::time::Duration,
) -> Result<(), ScenarioError> {
    let sub = session
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .await
        .map_err(ScenarioError::Zenoh)?;
    match tokio::time::timeout(within, sub.recv_async()).await {
        Ok(Ok(_)) => Ok(()),
        _ => Err(ScenarioError::NotAlive {
            key: key.into(),
            within_s: within.as_secs_f64(),
        }),
    }
}

/// How long a scenario waits for a bridge it started to show itself.
pub const BRIDGE_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// Wait until `session` sees the bridge's liveliness token `alive_key`
/// (it is declared after the bridge's subscribers, so a goal put after it
/// reaches the bridge). Where access control denies this session the
/// token, the wait ends at [`BRIDGE_WAIT`] with a warning and the
/// scenario goes on: the goal may still be taken.
pub async fn await_bridge(session: &Session, alive_key: &str) {
    if let Err(e) = wait_alive(session, alive_key, BRIDGE_WAIT).await {
        tracing::warn!("{e}; going on");
    }
}
