//! `flatland-bridge`: the rig PC side of Flatland, and nothing else.
//!
//! - [`Rig`]: what a rig gives the bridge (camera frames, an encoder, a
//!   torque input, a clock). [`UdpRig`] talks to a real rig's vision and
//!   motor-driver processes over UDP; the simulated rigs are in
//!   `flatland-sim`.
//! - [`Estimator`]: the disk's state from late, noisy, sometimes missing
//!   camera frames, predicting bats from the encoder with the model.
//! - [`Controller`]: the section 4.4 cubic to the next planned bat, PD with
//!   feedforward, the motor's limits, and the watchdog hold.
//! - [`BridgeCore`]: one tick of all of it, without I/O; [`run`] puts it on
//!   zenoh with its 1 kHz loop on a thread of its own, under `SCHED_FIFO`
//!   where the system grants it ([`realtime`]).
//!
//! ```
//! use flatland_bridge::{BridgeConfig, BridgeCore, Joint};
//! let cfg = BridgeConfig::default();
//! assert_eq!(cfg.key("estimate"), "flatland/rig/sim/estimate");
//! let core = BridgeCore::new(cfg, 0.0, Joint::default()).unwrap();
//! assert_eq!(core.counts(), (0, 0)); // no plan offered yet
//! ```

pub mod bridge;
pub mod control;
pub mod estimator;
pub mod node;
pub mod realtime;
pub mod rig;
pub mod traj;
pub mod udp;

pub use bridge::{BridgeConfig, BridgeCore, TickOutput};
pub use control::{Controller, ControllerConfig, Phase, Refusal};
pub use estimator::{Estimator, EstimatorConfig};
pub use node::{BridgeError, LoopReport, Out, Spread, run, spawn_publishing};
pub use realtime::Scheduling;
pub use rig::{Frame, Joint, Rig, RigFault};
pub use udp::{UdpRig, UdpRigConfig};
