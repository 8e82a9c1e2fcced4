//! zenoh flags shared by every networked subcommand, as zenoh's own
//! examples have them: a config file, then `--cfg KEY:VALUE` overrides, then
//! `--mode`, `--connect`, `--listen`.
//!
//! Defaults, chosen so that one machine works with no configuration and
//! nothing leaves it unasked: multicast scouting is off; the link lease is
//! 500 ms (a frozen peer is seen gone within about that); a lost link is
//! connected again after 250 ms to 1 s ([`RECONNECT`]); `serve` listens on
//! tcp/127.0.0.1:7447 and every other command connects there. To span
//! machines, pass `--listen tcp/0.0.0.0:7447` on the planner and
//! `--connect tcp/<planner>:7447` elsewhere, or a zenoh config file
//! (see deploy/).

use anyhow::{Context, bail};
use clap::Args;

/// The link lease, ms, when no config file is given: a silent peer (a
/// frozen or unplugged machine) is declared gone after this long, and with
/// it its liveliness token, so clients and bridges stop waiting on it.
/// zenoh's default is 10 s; deploy/'s configs use the same 500 ms.
pub const LEASE_MS: u64 = 500;

/// Keep-alives sent per lease.
pub const KEEP_ALIVE: u64 = 4;

/// How a lost link is connected again (zenoh's `connect/retry`): first
/// after 250 ms, then doubling to at most 1 s (zenoh's default is 1 s to
/// 4 s). Measured through a restarted router: plans flowed again 263 to
/// 275 ms after it came back (`cargo test -p flatland-tests --test faults`).
pub const RECONNECT: &str =
    "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }";

/// The default planner endpoint on one machine.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// zenoh session flags.
#[derive(Debug, Clone, Args)]
pub struct ZenohArgs {
    /// A zenoh configuration file (json5).
    #[arg(short = 'c', long = "config")]
    pub config: Option<String>,
    /// Override a zenoh config key: KEY:VALUE, VALUE in json5.
    #[arg(long = "cfg")]
    pub cfg: Vec<String>,
    /// zenoh mode: peer, client or router.
    #[arg(long)]
    pub mode: Option<String>,
    /// Endpoints to connect to (e.g. tcp/10.0.0.5:7447).
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
    /// Endpoints to listen on (e.g. tcp/0.0.0.0:7447).
    #[arg(short = 'l', long = "listen")]
    pub listen: Vec<String>,
    /// Turn zenoh's multicast scouting on (off by default).
    #[arg(long)]
    pub multicast_scouting: bool,
}

/// What a command does on the network by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Listen on the default endpoint (the planner).
    Listen,
    /// Connect to the default endpoint.
    Connect,
}

impl ZenohArgs {
    /// The zenoh configuration these flags describe.
    pub fn to_config(&self, role: Role) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("zenoh config {path}"))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: &str| -> anyhow::Result<()> {
            c.insert_json5(key, value)
                .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        if self.config.is_none() {
            set(&mut c, "transport/link/tx/lease", &LEASE_MS.to_string())?;
            set(
                &mut c,
                "transport/link/tx/keep_alive",
                &KEEP_ALIVE.to_string(),
            )?;
            set(&mut c, "connect/retry", RECONNECT)?;
            set(
                &mut c,
                "scouting/multicast/enabled",
                if self.multicast_scouting {
                    "true"
                } else {
                    "false"
                },
            )?;
            if self.connect.is_empty() && self.listen.is_empty() {
                match role {
                    Role::Listen => set(
                        &mut c,
                        "listen/endpoints",
                        &format!("[\"{DEFAULT_ENDPOINT}\"]"),
                    )?,
                    Role::Connect => set(
                        &mut c,
                        "connect/endpoints",
                        &format!("[\"{DEFAULT_ENDPOINT}\"]"),
                    )?,
                }
            }
        }
        for kv in &self.cfg {
            let Some((k, v)) = kv.split_once(':') else {
                bail!("--cfg needs KEY:VALUE, got {kv:?}")
            };
            set(&mut c, k, v)?;
        }
        if let Some(m) = &self.mode {
            if !["peer", "client", "router"].contains(&m.as_str()) {
                bail!("--mode must be peer, client or router, got {m:?}");
            }
            set(&mut c, "mode", &format!("\"{m}\""))?;
        }
        if !self.connect.is_empty() {
            set(
                &mut c,
                "connect/endpoints",
                &serde_json::to_string(&self.connect)?,
            )?;
        }
        if !self.listen.is_empty() {
            set(
                &mut c,
                "listen/endpoints",
                &serde_json::to_string(&self.listen)?,
            )?;
        }
        Ok(c)
    }
}

/// A peer session on 127.0.0.1 only, multicast and gossip off: listening
/// on `listen` and/or connecting to `connect` (ports). For the commands
/// that run a planner and its clients or bridge in one process.
pub fn loopback(listen: Option<u16>, connect: Option<u16>) -> anyhow::Result<zenoh::Config> {
    loopback_many(listen.as_slice(), connect.as_slice())
}

/// [`loopback`] with several ports each way
/// ([`flatland_client::loopback_config`]).
pub fn loopback_many(listen: &[u16], connect: &[u16]) -> anyhow::Result<zenoh::Config> {
    flatland_client::loopback_config(listen, connect)
        .map_err(|e| anyhow::anyhow!("zenoh config: {e}"))
}
