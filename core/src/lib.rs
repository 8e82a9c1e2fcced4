//! `flatland-core`: the model of planar batting by a one-joint robot (1JAG)
//! from Black and Lynch, "Planning and Control for Planar Batting and
//! Hopping" (sections 2 to 4), pure and fast.
//!
//! No I/O, no async, no clocks, no global state: every function takes its
//! state and parameters in and returns results, so the same code runs in the
//! planner service, the simulator and the tests. The forward maps are
//! allocation-free and generic over the scalar ([`Real`]) so that one
//! source gives both values and exact derivatives.
//!
//! Units: cm, rad, s. The world frame F_w sits at the batter pivot with y up;
//! gravity pulls along -y.
//!
//! ```
//! use flatland_core::{forward, objective, Controls, DiskState, Params, Weights};
//! let params = Params::paper();
//! let z0 = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
//! let u = Controls::<f64, 3>::from_slice(&[1.189, 0.70019, 2.521, -0.27374, 1.278, 0.50980, 0.87]).unwrap();
//! let out = forward(&params, &z0, &u).unwrap();
//! let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
//! assert!(objective(&Weights::THREE_BAT, params.gyration_sq(), &out.final_state, &goal) < 10.0);
//! ```

pub mod contact;
pub mod dual;
pub mod hopper;
pub mod impact;
pub mod limits;
pub mod model;
pub mod objective;
pub mod params;
pub mod plan;
pub mod real;
pub mod rng;
pub mod state;
pub mod stats;
pub mod table;

pub use dual::Dual;
pub use impact::{ContactGeometry, ContactMode, ImpactError, ImpactOutcome};
pub use limits::{
    Limits, LimitsError, LimitsSpec, TableBounds, TableEdge, Violation, flight_box, flight_times,
};
pub use model::{
    BatOutcome, BatterPose, Controls, Forward, Impact, Input, ModelError, Trajectory, bat,
    batter_pose, flight, forward, forward_each, simulate, state_at,
};
pub use objective::{EXACT, Weights, WeightsError, objective, residuals, wrap_angle};
pub use params::{ParamError, Params, ParamsSpec};
pub use real::Real;
pub use state::DiskState;
