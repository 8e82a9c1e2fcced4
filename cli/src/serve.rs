//! `flatland serve`: the planning service.

use anyhow::Context;
use clap::Args;
use flatland_server::ServerConfig;
use serde::Deserialize;

use crate::Failure;
use crate::zargs::{Role, ZenohArgs};

/// Serve plans on zenoh until Ctrl-C or SIGTERM.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Service config (TOML with a [server] table).
    #[arg(long)]
    pub service: Option<String>,
    /// Planning threads (0: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Key prefix.
    #[arg(long)]
    pub prefix: Option<String>,
    /// This planner's id (its own keys, liveliness token and replies);
    /// default: the zenoh session's id.
    #[arg(long = "id")]
    pub planner_id: Option<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The service config file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceFile {
    /// The planner's settings.
    #[serde(default)]
    pub server: ServerConfig,
}

/// Resolves when Ctrl-C or SIGTERM arrives.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// Read a TOML config file, or the defaults when there is none. A file
/// that does not parse is bad input.
pub fn load_toml<T: serde::de::DeserializeOwned + Default>(
    path: Option<&str>,
) -> Result<T, Failure> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {path}"))
        .map_err(Failure::Other)?;
    toml::from_str(&text).map_err(|e| Failure::Input(format!("{path}: {e}")))
}

/// Load a `[server]` config, or the defaults.
pub fn load_service(path: Option<&str>) -> Result<ServerConfig, Failure> {
    load_toml::<ServiceFile>(path).map(|f| f.server)
}

/// Run `flatland serve`.
pub fn run(a: &ServeArgs) -> Result<(), Failure> {
    let mut config = load_service(a.service.as_deref())?;
    if let Some(w) = a.workers {
        config.workers = w;
    }
    if let Some(p) = &a.prefix {
        config.prefix = p.clone();
    }
    if let Some(id) = &a.planner_id {
        config.planner_id = id.clone();
    }
    config.validate().map_err(Failure::input)?;
    let zc = a
        .zenoh
        .to_config(Role::Listen)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    let rt = crate::runtime()?;
    rt.block_on(async move {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        tracing::info!(zid = %session.zid(), "zenoh session open");
        flatland_server::run(session.clone(), config, shutdown_signal())
            .await
            .map_err(|e| Failure::Other(e.into()))?;
        let _ = session.close().await;
        Ok(())
    })
}
