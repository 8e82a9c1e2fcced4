//! `flatland-sim`: the simulated plants, whose physics are their own and
//! may differ from the planner's model.
//!
//! - [`SimRig`]: the Flatland rig, a disk on the tilted table batted by a
//!   torque-driven motor, contact found from the geometry, a 60 Hz camera
//!   with noise, latency and drop-outs; it is a [`flatland_bridge::Rig`],
//!   so the bridge drives it as it drives a real rig.
//! - [`SimTable`]: one table shared by two batters, a [`TableRig`] per
//!   batter for a bridge each, in step with the slower bridge's loop.
//! - [`HopperSim`]: the bow-leg hopper (rate-limited leg servo, quantised
//!   cocking, touchdowns and falls from the geometry, a late noisy
//!   estimate); it is a [`flatland_hopper::HopperRobot`].
//!
//! Every simulator is seeded: one seed and the same commands give the same
//! run, bit for bit.
//!
//! ```
//! use flatland_bridge::Rig;
//! use flatland_sim::{SimConfig, SimRig};
//! let mut rig = SimRig::new(SimConfig { speed: 0.0, ..SimConfig::default() }).unwrap();
//! rig.wait_until(0.1);
//! assert!(rig.next_frame().is_some()); // 60 Hz camera, 20 ms latency
//! ```

pub mod disk;
pub mod hopper;

pub use disk::{
    CameraModel, MAX_BATTERS, MotorModel, PartnerBatter, STRAGGLER_LIMIT, SimConfig, SimError,
    SimImpact, SimLog, SimRig, SimSample, SimTable, TableRig,
};
pub use hopper::{
    HopperLog, HopperSample, HopperSensor, HopperSim, HopperSimConfig, HopperSimError, SimTouchdown,
};
