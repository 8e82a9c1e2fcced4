//! The planar bow-leg hopper (DESIGN.md, "The hopper"; the paper's
//! "self-manipulation": a hopper bats itself off the ground).
//!
//! A body on the tilted table with a massless leg; two controls per hop,
//! the leg angle alpha and the bow's cocking (Poisson's restitution e), as
//! a bat has two. Units, frame and gravity as for the disk. The model is in
//! [`model`], the feasible region in [`limits`], the ground in [`terrain`], a local
//! one-hop fallback law in [`raibert`];
//! the planner is `crate::plan::hop`, the same projected Levenberg–Marquardt
//! as the disk's.

pub mod limits;
pub mod model;
pub mod params;
pub mod raibert;
pub mod terrain;

pub use limits::{HopLimits, HopLimitsError, HopLimitsSpec, HopViolation, swing_gap};
pub use model::{
    BodyState, Hop, HopError, HopForward, HopTrajectory, MAX_HOPS, Stance, apex_after, body_flight,
    hop_forward, hop_step, simulate_hops, stance,
};
pub use params::{HopperParamError, HopperParams, HopperParamsSpec};
pub use raibert::{RaibertHop, place_foot, raibert_hop};
pub use terrain::{MAX_STONES, Stone, Terrain, TerrainError};
