//! `flatland-bridge`: the rig PC side of Flatland.
//!
//! - [`Rig`]: what a rig gives the bridge (camera frames, an encoder, a
//!   torque input, a clock). [`SimRig`] simulates one; [`UdpRig`] talks to
//!   a real rig's vision and motor-driver processes over UDP.
//! - [`Estimator`]: the disk's state from late, noisy, sometimes missing
//!   camera frames, predicting bats from the encoder with the model.
//! - [`Controller`]: the section 4.4 cubic to the next planned bat, PD with
//!   feedforward, the motor's limits, and the watchdog hold.
//! - [`BridgeCore`]: one tick of all of it, without I/O; [`run`] puts it on
//!   zenoh with its 1 kHz loop on a thread of its own, under `SCHED_FIFO`
//!   where the system grants it ([`realtime`]).
//! - [`SimTable`]: a table shared by two batters, a [`Rig`] per batter for
//!   a bridge each; [`rally`] is the two-rig scenario (`flatland demo
//!   --rally`): both bridges on their own sessions, RALLY goals, passes
//!   read from the table's truth.
//! - [`HopperSim`]: a simulated bow-leg hopper (rate-limited leg servo,
//!   quantised cocking, touchdowns and falls from the geometry, a late and
//!   noisy state estimate), which the hopper controller drives.
//! - [`HopController`]: plans per hop from the service, a Raibert-style
//!   fallback; [`run_hopper`] puts it on zenoh for any [`HopperRobot`], and
//!   [`fly_course`] is the stepping-stone scenario (`flatland hop`).
//!
//! ```
//! use flatland_bridge::{Rig, SimConfig, SimRig};
//! let mut rig = SimRig::new(SimConfig { speed: 0.0, ..SimConfig::default() }).unwrap();
//! rig.wait_until(0.1);
//! assert!(rig.next_frame().is_some()); // 60 Hz camera, 20 ms latency
//! ```

pub mod bridge;
pub mod control;
pub mod estimator;
mod geom;
pub mod hopper;
pub mod hopper_node;
pub mod hopper_sim;
pub mod node;
pub mod rally;
pub mod realtime;
pub mod rig;
pub mod sim;
pub mod traj;
pub mod udp;

pub use bridge::{BridgeConfig, BridgeCore, TickOutput};
pub use control::{Controller, ControllerConfig, Phase, Refusal};
pub use estimator::{Estimator, EstimatorConfig};
pub use hopper::{Aim, Course, HopAsk, HopController, HopControllerConfig, HopGoal, LegCommand};
pub use hopper_node::{
    CourseOptions, CourseReport, Foothold, HopperNodeConfig, HopperNodeReport, HopperRobot,
    fly_course, run_hopper,
};
pub use hopper_sim::{BodyEstimate, HopperLog, HopperSensor, HopperSim, HopperSimConfig};
pub use node::{BridgeError, LoopReport, Spread, run};
pub use rally::{Pass, RallyRun, RallyScenario, Restart, RestartReport, passes_of, rally};
pub use realtime::Scheduling;
pub use rig::{Frame, Joint, Rig, RigFault};
pub use sim::{PartnerBatter, SimConfig, SimLog, SimRig, SimTable, TableRig};
pub use udp::{UdpRig, UdpRigConfig};
