//! Helpers every integration test shares: loopback-only zenoh configs,
//! free ports, in-process planners, and a timeout on every await.

use std::time::Duration;

use flatland_server::ServerConfig;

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
    flatland_scenarios::harness::free_port().unwrap()
}

/// The one loopback config (`flatland_client::loopback_config`).
pub fn zconfig(listen: &[u16], connect: &[u16]) -> zenoh::Config {
    flatland_client::loopback_config(listen, connect).unwrap()
}

/// A planner running in this process: the scenarios' harness
/// (`flatland_scenarios::harness::InProcessPlanner`), every await under a
/// timeout and every failure a panic.
pub struct Server(flatland_scenarios::harness::InProcessPlanner);

impl Server {
    pub async fn start(listen: u16, connect: &[u16], config: ServerConfig) -> Self {
        Self::start_on(zconfig(&[listen], connect), config).await
    }

    /// On a session of `zc`.
    pub async fn start_on(zc: zenoh::Config, config: ServerConfig) -> Self {
        Self(
            ztimeout!(flatland_scenarios::harness::InProcessPlanner::start_on(
                zc, config
            ))
            .unwrap(),
        )
    }

    pub async fn stop(self) {
        ztimeout!(self.0.stop()).unwrap();
    }
}
