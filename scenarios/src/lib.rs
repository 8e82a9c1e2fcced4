//! `flatland-scenarios`: every scenario's driver, once. The CLI, the
//! integration tests and the live view's demo run the same code in
//! process, and each returns a report.
//!
//! - [`harness`]: planners in this process on loopback
//!   ([`harness::InProcessPlanner`], [`harness::LocalPlanner`]), free
//!   ports, the loopback config, and the waits on a node's liveliness that
//!   stand in for fixed sleeps.
//! - [`demo`]: drop, juggle, then reach the Figure 9 goal with a simulated
//!   rig's bridge ([`demo::demo`] -> [`demo::DemoSummary`]); many runs as a
//!   distribution ([`demo::DemoTotals`]).
//! - [`rally`]: two rigs passing the disk on one simulated table
//!   ([`rally::rally`] -> [`rally::RallyRun`]).
//! - [`course`]: the simulated hopper and its controller across a course
//!   of stones ([`course::fly_course`] -> [`course::CourseReport`]).
//! - [`view_demo`]: `flatland view --demo`, rigs re-dropped when lost and
//!   optionally a hopper, with the view.
//! - [`record`]: a run's recording (MCAP or JSON lines), read back, and a
//!   recording's estimates re-planned.
//!
//! ```
//! let totals = flatland_scenarios::demo::DemoTotals::of(&[]);
//! assert_eq!(totals.runs, 0);
//! ```

pub mod course;
pub mod demo;
pub mod harness;
pub mod rally;
pub mod record;
pub mod view_demo;

/// Why a scenario could not run. Each lower layer's error keeps its type
/// as this one's source.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The scenario's options, or a file it was given, are not usable.
    #[error("{0}")]
    Input(String),
    /// zenoh refused an operation.
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
    /// A node did not show itself in time.
    #[error("no liveliness token on {key} within {within_s} s")]
    NotAlive {
        /// The token's key expression.
        key: String,
        /// How long it was waited for, s.
        within_s: f64,
    },
    /// The planning server failed.
    #[error(transparent)]
    Server(#[from] flatland_server::ServerError),
    /// A bridge failed.
    #[error(transparent)]
    Bridge(#[from] flatland_bridge::BridgeError),
    /// The hopper's node failed.
    #[error(transparent)]
    Hopper(#[from] flatland_hopper::HopperError),
    /// A course was refused.
    #[error(transparent)]
    Course(#[from] flatland_hopper::CourseError),
    /// The simulated rig's config was refused.
    #[error(transparent)]
    Sim(#[from] flatland_sim::SimError),
    /// The simulated hopper's config was refused.
    #[error(transparent)]
    HopperSim(#[from] flatland_sim::HopperSimError),
    /// A recording could not be written or read.
    #[error(transparent)]
    Record(#[from] flatland_client::record::RecordError),
    /// A file could not be read or written.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS's error.
        #[source]
        source: std::io::Error,
    },
    /// A record line could not be written as JSON.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// A scenario's task panicked or was cancelled.
    #[error("task: {0}")]
    Task(#[from] tokio::task::JoinError),
    /// The view failed.
    #[error(transparent)]
    View(#[from] flatland_view::ViewError),
    /// A lock was poisoned by a panicking thread.
    #[error("{0} was poisoned")]
    Poisoned(&'static str),
}
