//! `flatland-hopper`: the bow-leg hopper's controller, a client of the
//! planning service like a second robot (DESIGN.md, "The hopper").
//!
//! - [`HopController`]: the logic without I/O: what to ask the planner at
//!   each flight, what to command when its answer comes, and the
//!   Raibert-style law to fall back on when it does not come in time;
//!   [`Course`]: stones, a start and a goal, from JSON.
//! - [`HopperRobot`]: what a hopper gives its controller (a clock, the
//!   leg, estimates, the foot switch); `flatland_sim::HopperSim` is one, a
//!   lab's robot another.
//! - [`run_hopper`]: the controller on zenoh, its 1 kHz loop on a thread of
//!   its own, plans from `<prefix>/planner/plan`, its estimate and status
//!   on `<prefix>/hopper/<id>/...`.
//!
//! ```
//! use flatland_hopper::Course;
//! let c = Course::from_json(r#"{"stones": [{"x_left": -5, "x_right": 5, "top": 0},
//!     {"x_left": 15, "x_right": 25, "top": 0}], "start": [0, 30, 0, 0, 0, 0],
//!     "height": 30, "speed": 10}"#).unwrap();
//! assert_eq!(c.stones.len(), 2);
//! assert!(Course::from_json("{}").is_err());
//! ```

pub mod controller;
pub mod node;

use flatland_core::hopper::BodyState;

pub use controller::{
    Aim, Course, CourseError, HopAsk, HopController, HopControllerConfig, HopGoal, LegCommand,
};
pub use node::{HopperNodeConfig, HopperNodeReport, HopperRobot, run_hopper};

/// A state estimate as delivered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyEstimate {
    /// When measured, s (the hopper's clock).
    pub stamp: f64,
    /// The measured state.
    pub state: BodyState,
}

/// Why the hopper's node could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HopperError {
    /// A configuration value is out of range.
    #[error("invalid hopper config: {0}")]
    Config(String),
    /// zenoh refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
    /// The loop's thread could not be started.
    #[error("cannot start the loop thread: {0}")]
    Thread(#[source] std::io::Error),
}
