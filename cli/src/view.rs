//! `flatland view`: the live view in the browser (`flatland-view`), on the
//! network (`--control` to set goals) or with its own planner and
//! simulated rigs (`--demo`).

use clap::Args;

use crate::Failure;
use crate::zargs::{Role, ZenohArgs};

/// Serve a page that draws the rigs and hoppers live and sets their goals.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Where to serve the page (HTTP): `--http 0.0.0.0:8080` to let the
    /// lab network look (zenoh's own flags are --listen and --connect).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: std::net::SocketAddr,
    /// The planner, simulated rigs and the view in this process.
    #[arg(long)]
    pub demo: bool,
    /// Demo: how many simulated rigs (sim, sim2, ...).
    #[arg(long, default_value_t = 1)]
    pub rigs: usize,
    /// Demo: also fly a hopper (hop1) across the easy course, over and over.
    #[arg(long)]
    pub hopper: bool,
    /// Demo: the first rig's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Demo: the zenoh port on 127.0.0.1 other tools connect to (`flatland
    /// goal -e tcp/127.0.0.1:PORT`).
    #[arg(long, default_value_t = 7447)]
    pub zenoh_port: u16,
    /// Show the goal buttons and accept goals from the page (the demo
    /// always does). zenoh's access control still decides what reaches a
    /// rig.
    #[arg(long)]
    pub control: bool,
    /// Watch only these rigs (repeat; each subscribed by name, as access
    /// control that allows one rig wants). Default: every rig.
    #[arg(long = "rig")]
    pub rig: Vec<String>,
    /// Watch only these hoppers (repeat). Default: every hopper.
    #[arg(long = "hopper-id")]
    pub hopper_id: Vec<String>,
    /// Frames a second to each page.
    #[arg(long, default_value_t = 60.0)]
    pub rate: f64,
    /// Most pages at once.
    #[arg(long, default_value_t = 64)]
    pub max_clients: usize,
    /// Key prefix.
    #[arg(long, default_value = "flatland")]
    pub prefix: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `flatland view`.
pub fn run(a: &ViewArgs) -> Result<(), Failure> {
    let cfg = flatland_view::ViewConfig {
        prefix: a.prefix.clone(),
        http: a.http,
        rigs: a.rig.clone(),
        hoppers: a.hopper_id.clone(),
        control: a.control || a.demo,
        rate_hz: a.rate,
        max_clients: a.max_clients,
        ..flatland_view::ViewConfig::default()
    };
    cfg.validate().map_err(Failure::input)?;
    let rt = crate::runtime()?;
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    rt.block_on(async move {
        tokio::spawn(async move {
            if let Ok(addr) = bound_rx.await {
                // One line on stdout with the address: scripts wait for it.
                println!("view: http://{addr}/");
            }
        });
        let stats = if a.demo {
            let demo = flatland_scenarios::view_demo::DemoConfig {
                rigs: a.rigs,
                seed: a.seed,
                zenoh_port: a.zenoh_port,
                hopper: if a.hopper {
                    Some(
                        flatland_hopper::Course::from_json(crate::hop::EASY_COURSE)
                            .map_err(Failure::input)?,
                    )
                } else {
                    None
                },
                ..flatland_scenarios::view_demo::DemoConfig::default()
            };
            if !(1..=8).contains(&demo.rigs) {
                return Err(Failure::Input("--rigs must be 1..=8".into()));
            }
            println!(
                "demo: {} rig(s){}; zenoh on tcp/127.0.0.1:{}",
                demo.rigs,
                if a.hopper { " and a hopper" } else { "" },
                demo.zenoh_port
            );
            flatland_scenarios::view_demo::run(
                demo,
                cfg,
                Some(bound_tx),
                crate::serve::shutdown_signal(),
            )
            .await
            .map_err(Failure::scenario)?
        } else {
            let zc = a
                .zenoh
                .to_config(Role::Connect)
                .map_err(|e| Failure::Input(format!("{e:#}")))?;
            let session = zenoh::open(zc)
                .await
                .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
            let r = flatland_view::run(
                session.clone(),
                cfg,
                None,
                Some(bound_tx),
                crate::serve::shutdown_signal(),
            )
            .await;
            let _ = session.close().await;
            r.map_err(|e| match e {
                flatland_view::ViewError::Config(_) => Failure::input(e),
                e => Failure::Other(e.into()),
            })?
        };
        println!(
            "view stopped: {} messages taken, {} frames sent to {} page(s)",
            stats.taken, stats.frames_sent, stats.connections
        );
        Ok(())
    })
}
