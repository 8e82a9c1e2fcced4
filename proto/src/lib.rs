//! `flatland-proto`: the Flatland wire protocol (`flatland.v1`, see
//! `flatland.proto`), its prost types, and the one place where wire data is
//! checked and turned into core types.
//!
//! Everything that arrives from the network passes through
//! [`decode_request`] (size limit, protobuf decoding) and
//! [`validate_request`] (every number finite and in range, shapes right),
//! which answer with a typed [`WireError`] carrying the
//! [`plan_error::Code`] to send back.
//!
//! ```
//! use flatland_proto::{validate_request, DiskState, PlanRequest};
//! let req = PlanRequest {
//!     bats: 3,
//!     state: Some(DiskState { x: 40.0, y: 40.0, phi: 0.0, xd: 5.0, yd: 20.0, phid: 10.0 }),
//!     goal: Some(DiskState { x: 35.0, y: 35.0, phi: 0.0, xd: 0.0, yd: 0.0, phid: 2.0 }),
//!     ..Default::default()
//! };
//! let valid = validate_request(&req).unwrap();
//! assert_eq!(valid.core.system(), "disk");
//! ```

use std::time::Duration;

use flatland_core::hopper::{HopLimitsSpec, HopperParamsSpec, Stone as CoreStone, Terrain};
use flatland_core::plan::hop::{HopPlan, HopRequest};
use flatland_core::plan::{
    self as core_plan, Method as CoreMethod, Termination as CoreTermination,
    WarmOutcome as CoreWarm,
};
use flatland_core::plan::{SystemPlan, SystemRequest};
use flatland_core::{
    ContactMode as CoreMode, DiskState as CoreState, LimitsSpec, ParamsSpec,
    TableBounds as CoreTableBounds, Weights,
};
use prost::Message;

#[allow(missing_docs, clippy::all)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/flatland.v1.rs"));
}
pub use generated::*;

pub mod keys;
pub mod rig;
pub mod route;

/// Largest payload a planner or bridge decodes, bytes. A PlanRequest is a
/// few hundred bytes; anything far larger is refused before decoding.
pub const MAX_PAYLOAD: usize = 64 * 1024;

/// A refusal with the code to send back.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{code:?}: {message}")]
pub struct WireError {
    /// The code.
    pub code: plan_error::Code,
    /// What was wrong, for people.
    pub message: String,
}

impl WireError {
    /// A new error.
    pub fn new(code: plan_error::Code, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

/// Decode bytes into a message, refusing oversized payloads unread.
pub fn decode<M: Message + Default>(bytes: &[u8]) -> Result<M, WireError> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(WireError::new(
            plan_error::Code::BadRequest,
            format!(
                "payload of {} bytes exceeds the {MAX_PAYLOAD}-byte limit",
                bytes.len()
            ),
        ));
    }
    M::decode(bytes).map_err(|e| {
        WireError::new(
            plan_error::Code::BadRequest,
            format!("undecodable payload: {e}"),
        )
    })
}

/// Decode a PlanRequest.
pub fn decode_request(bytes: &[u8]) -> Result<PlanRequest, WireError> {
    decode(bytes)
}

/// A request that passed validation.
#[derive(Debug, Clone)]
pub struct ValidRequest {
    /// Echoed in the reply.
    pub request_id: u64,
    /// Warm-start stream ("" for none).
    pub stream_id: String,
    /// The core planner's request, for the system it names (no warm start
    /// yet: the server adds it).
    pub core: SystemRequest,
    /// The state's stamp, sender's clock, s.
    pub state_stamp: f64,
    /// The request's deadline from receipt; `None`: the planner's default.
    pub deadline: Option<Duration>,
}

const NAMES: [&str; 6] = ["x", "y", "phi", "xd", "yd", "phid"];

fn state_in(
    s: Option<&DiskState>,
    code: plan_error::Code,
    what: &str,
) -> Result<CoreState, WireError> {
    let s = s.ok_or_else(|| WireError::new(code, format!("{what} is missing")))?;
    let z = state_from_wire(s);
    for (i, v) in z.to_array().iter().enumerate() {
        if !v.is_finite() {
            return Err(WireError::new(
                code,
                format!("{what}.{} is not a finite number", NAMES[i]),
            ));
        }
    }
    Ok(z)
}

/// Weights from the wire: empty for the default, or 6 numbers >= 0.
fn weights_in(w: &[f64]) -> Result<Option<Weights>, WireError> {
    match w.len() {
        0 => Ok(None),
        6 => {
            let c: [f64; 6] = core::array::from_fn(|i| w[i]);
            Weights::new(c)
                .map(Some)
                .map_err(|e| WireError::new(plan_error::Code::BadRequest, e.to_string()))
        }
        n => Err(WireError::new(
            plan_error::Code::BadRequest,
            format!("weights must be empty or 6 numbers, got {n}"),
        )),
    }
}

/// Model parameters from the wire, absent fields taking the paper's values.
pub fn params_spec(p: Option<&ModelParams>) -> ParamsSpec {
    let d = ParamsSpec::default();
    let Some(p) = p else { return d };
    ParamsSpec {
        gravity: p.gravity.unwrap_or(d.gravity),
        radius: p.radius.unwrap_or(d.radius),
        gyration_sq: p.gyration_sq.or(d.gyration_sq),
        batter_offset: p.batter_offset.unwrap_or(d.batter_offset),
        restitution: p.restitution.unwrap_or(d.restitution),
        friction: p.friction.unwrap_or(d.friction),
    }
}

/// Limits from the wire, absent fields taking the defaults.
pub fn limits_spec(l: Option<&Limits>) -> LimitsSpec {
    let d = LimitsSpec::default();
    let Some(l) = l else { return d };
    LimitsSpec {
        min_flight: l.min_flight.unwrap_or(d.min_flight),
        theta_dot_min: l.theta_dot_min.unwrap_or(d.theta_dot_min),
        theta_dot_max: l.theta_dot_max.unwrap_or(d.theta_dot_max),
        max_abs_theta: l.max_abs_theta.unwrap_or(d.max_abs_theta),
        max_reach: l.max_reach.unwrap_or(d.max_reach),
        table: l.table.as_ref().map_or(d.table, table_from_wire),
        table_margin: l.table_margin.unwrap_or(d.table_margin),
    }
}

/// Limits onto the wire, every field spelled out.
pub fn limits_to_wire(l: &LimitsSpec) -> Limits {
    Limits {
        min_flight: Some(l.min_flight),
        theta_dot_min: Some(l.theta_dot_min),
        theta_dot_max: Some(l.theta_dot_max),
        max_abs_theta: Some(l.max_abs_theta),
        max_reach: Some(l.max_reach),
        table: Some(table_to_wire(&l.table)),
        table_margin: Some(l.table_margin),
    }
}

/// Table bounds from the wire: an unset side has no edge.
pub fn table_from_wire(t: &TableBounds) -> CoreTableBounds {
    CoreTableBounds {
        x_min: t.x_min.unwrap_or(f64::NEG_INFINITY),
        x_max: t.x_max.unwrap_or(f64::INFINITY),
        y_min: t.y_min.unwrap_or(f64::NEG_INFINITY),
        y_max: t.y_max.unwrap_or(f64::INFINITY),
    }
}

/// Table bounds onto the wire: an infinite side is left unset.
pub fn table_to_wire(t: &CoreTableBounds) -> TableBounds {
    let side = |v: f64| v.is_finite().then_some(v);
    TableBounds {
        x_min: side(t.x_min),
        x_max: side(t.x_max),
        y_min: side(t.y_min),
        y_max: side(t.y_max),
    }
}

/// Check every field of a request and build the core request for the
/// system it names.
pub fn validate_request(r: &PlanRequest) -> Result<ValidRequest, WireError> {
    use plan_error::Code;
    let state = state_in(r.state.as_ref(), Code::InvalidState, "state")?;
    let goal = state_in(r.goal.as_ref(), Code::InvalidGoal, "goal")?;
    if !r.state_stamp.is_finite() {
        return Err(WireError::new(
            Code::BadRequest,
            "state_stamp is not a finite number",
        ));
    }
    let core = match System::try_from(r.system) {
        Ok(System::Unspecified | System::Disk) => {
            SystemRequest::Disk(validate_disk(r, state, goal)?)
        }
        Ok(System::Hopper) => SystemRequest::Hopper(validate_hopper(r, state, goal)?),
        Err(_) => {
            return Err(WireError::new(
                Code::BadRequest,
                format!("unknown system {}", r.system),
            ));
        }
    };
    Ok(ValidRequest {
        request_id: r.request_id,
        stream_id: r.stream_id.clone(),
        core,
        state_stamp: r.state_stamp,
        deadline: (r.deadline_us > 0).then(|| Duration::from_micros(r.deadline_us)),
    })
}

/// Hopper parameters from the wire, absent fields taking the defaults.
pub fn hopper_params_spec(p: Option<&HopperParams>) -> HopperParamsSpec {
    let d = HopperParamsSpec::default();
    let Some(p) = p else { return d };
    HopperParamsSpec {
        gravity: p.gravity.unwrap_or(d.gravity),
        gyration_sq: p.gyration_sq.unwrap_or(d.gyration_sq),
        leg_length: p.leg_length.unwrap_or(d.leg_length),
        hip_offset: p.hip_offset.unwrap_or(d.hip_offset),
        friction: p.friction.unwrap_or(d.friction),
    }
}

/// Hopper limits from the wire, absent fields taking the defaults.
pub fn hopper_limits_spec(l: Option<&HopperLimits>) -> HopLimitsSpec {
    let d = HopLimitsSpec::default();
    let Some(l) = l else { return d };
    HopLimitsSpec {
        max_abs_alpha: l.max_abs_alpha.unwrap_or(d.max_abs_alpha),
        min_restitution: l.min_restitution.unwrap_or(d.min_restitution),
        max_restitution: l.max_restitution.unwrap_or(d.max_restitution),
        min_flight: l.min_flight.unwrap_or(d.min_flight),
        edge_margin: l.edge_margin.unwrap_or(d.edge_margin),
        swing_clearance: l.swing_clearance.unwrap_or(d.swing_clearance),
    }
}

/// Stones from the wire (absent edges unbounded).
pub fn stones_from_wire(t: &[Stone]) -> Vec<CoreStone> {
    t.iter()
        .map(|s| CoreStone {
            x_left: s.x_left.unwrap_or(f64::NEG_INFINITY),
            x_right: s.x_right.unwrap_or(f64::INFINITY),
            top: s.top,
        })
        .collect()
}

/// A hopper problem onto the wire: every parameter and limit spelled out.
pub fn hopper_problem_to_wire(
    params: &HopperParamsSpec,
    limits: &HopLimitsSpec,
    stones: &[CoreStone],
    hops: usize,
    footholds: &[usize],
) -> HopperProblem {
    let (p, l) = (params, limits);
    HopperProblem {
        hops: u32::try_from(hops).unwrap_or(u32::MAX),
        params: Some(HopperParams {
            gravity: Some(p.gravity),
            gyration_sq: Some(p.gyration_sq),
            leg_length: Some(p.leg_length),
            hip_offset: Some(p.hip_offset),
            friction: Some(p.friction),
        }),
        limits: Some(HopperLimits {
            max_abs_alpha: Some(l.max_abs_alpha),
            min_restitution: Some(l.min_restitution),
            max_restitution: Some(l.max_restitution),
            min_flight: Some(l.min_flight),
            edge_margin: Some(l.edge_margin),
            swing_clearance: Some(l.swing_clearance),
        }),
        terrain: stones_to_wire(stones),
        footholds: footholds
            .iter()
            .map(|&f| u32::try_from(f).unwrap_or(u32::MAX))
            .collect(),
    }
}

/// Stones onto the wire (unbounded edges absent).
pub fn stones_to_wire(t: &[CoreStone]) -> Vec<Stone> {
    t.iter()
        .map(|s| Stone {
            x_left: s.x_left.is_finite().then_some(s.x_left),
            x_right: s.x_right.is_finite().then_some(s.x_right),
            top: s.top,
        })
        .collect()
}

fn validate_hopper(
    r: &PlanRequest,
    state: CoreState,
    goal: CoreState,
) -> Result<HopRequest, WireError> {
    use plan_error::Code;
    let h = r.hopper.clone().unwrap_or_default();
    let hops = if h.hops == 0 { 1 } else { h.hops as usize };
    if hops > flatland_core::hopper::MAX_HOPS {
        return Err(WireError::new(
            Code::BadRequest,
            format!(
                "hops must be 1..={}, got {hops}",
                flatland_core::hopper::MAX_HOPS
            ),
        ));
    }
    let params = hopper_params_spec(h.params.as_ref())
        .validate()
        .map_err(|e| WireError::new(Code::InvalidParams, e.to_string()))?;
    let limits = hopper_limits_spec(h.limits.as_ref())
        .validate()
        .map_err(|e| WireError::new(Code::InvalidParams, e.to_string()))?;
    if h.terrain.len() > flatland_core::hopper::MAX_STONES {
        return Err(WireError::new(
            Code::BadRequest,
            format!(
                "{} stones; at most {}",
                h.terrain.len(),
                flatland_core::hopper::MAX_STONES
            ),
        ));
    }
    let terrain = Terrain::new(stones_from_wire(&h.terrain))
        .map_err(|e| WireError::new(Code::BadRequest, format!("terrain: {e}")))?;
    let footholds = (!h.footholds.is_empty())
        .then(|| h.footholds.iter().map(|&f| f as usize).collect::<Vec<_>>());
    let mut core = HopRequest::new(state, goal, hops);
    core.weights = weights_in(&r.weights)?;
    core.params = params;
    core.limits = limits;
    core.terrain = terrain;
    core.footholds = footholds;
    core.max_evaluations = (r.max_evaluations > 0).then_some(r.max_evaluations);
    Ok(core)
}

fn validate_disk(
    r: &PlanRequest,
    state: CoreState,
    goal: CoreState,
) -> Result<core_plan::PlanRequest, WireError> {
    use plan_error::Code;
    let bats = if r.bats == 0 { 1 } else { r.bats as usize };
    if bats > core_plan::MAX_BATS {
        return Err(WireError::new(
            Code::BadRequest,
            format!("bats must be 1..={}, got {bats}", core_plan::MAX_BATS),
        ));
    }
    let weights = weights_in(&r.weights)?;
    let method = match Method::try_from(r.method) {
        Ok(Method::Unspecified | Method::Fast) => CoreMethod::Fast,
        Ok(Method::Paper) => CoreMethod::Paper,
        Err(_) => {
            return Err(WireError::new(
                Code::BadRequest,
                format!("unknown method {}", r.method),
            ));
        }
    };
    let params = params_spec(r.params.as_ref())
        .validate()
        .map_err(|e| WireError::new(Code::InvalidParams, e.to_string()))?;
    let limits = limits_spec(r.limits.as_ref())
        .validate()
        .map_err(|e| WireError::new(Code::InvalidParams, e.to_string()))?;
    let d = state.x.hypot(state.y);
    if d <= params.standoff() {
        return Err(WireError::new(
            Code::InvalidState,
            format!(
                "the disk centre is {d:.4} cm from the pivot, within R + h = {} cm (inside the batter)",
                params.standoff()
            ),
        ));
    }
    let mut core = core_plan::PlanRequest::new(state, goal, bats);
    core.weights = weights;
    core.method = method;
    core.params = params;
    core.limits = limits;
    core.max_evaluations = (r.max_evaluations > 0).then_some(r.max_evaluations);
    Ok(core)
}

/// A core state from the wire.
pub fn state_from_wire(s: &DiskState) -> CoreState {
    CoreState::from_array([s.x, s.y, s.phi, s.xd, s.yd, s.phid])
}

/// A core state onto the wire.
pub fn state_to_wire(z: &CoreState) -> DiskState {
    DiskState {
        x: z.x,
        y: z.y,
        phi: z.phi,
        xd: z.xd,
        yd: z.yd,
        phid: z.phid,
    }
}

/// The wire code for a core planning error.
pub fn error_code(e: &core_plan::PlanError) -> plan_error::Code {
    use plan_error::Code;
    match e {
        core_plan::PlanError::InvalidState(_) => Code::InvalidState,
        core_plan::PlanError::InvalidGoal(_) => Code::InvalidGoal,
        core_plan::PlanError::InvalidBats(_)
        | core_plan::PlanError::InvalidHops(_)
        | core_plan::PlanError::InvalidFootholds(_)
        | core_plan::PlanError::EmptyBudget(_)
        | core_plan::PlanError::InvalidWarmStart(_) => Code::BadRequest,
        core_plan::PlanError::Infeasible(_) => Code::Infeasible,
        _ => Code::Internal,
    }
}

/// Everything besides the plan itself that goes into a wire Plan.
#[derive(Debug, Clone, Default)]
pub struct PlanContext {
    /// Echo of the request id.
    pub request_id: u64,
    /// Echo of the stream id.
    pub stream_id: String,
    /// Echo of the state stamp.
    pub state_stamp: f64,
    /// Compute time, us.
    pub solve_us: f64,
    /// The planner's id.
    pub planner_id: String,
    /// Whether planning stopped at the deadline.
    pub hit_deadline: bool,
}

/// A core plan onto the wire.
pub fn plan_to_wire(p: &core_plan::Plan, req: &core_plan::PlanRequest, ctx: &PlanContext) -> Plan {
    let ps = req.params.spec();
    let ls = req.limits.spec();
    let impacts = p
        .impacts
        .iter()
        .map(|i| Bat {
            time: i.time,
            theta: i.theta(),
            theta_dot: i.theta_dot,
            mode: match i.mode {
                CoreMode::Slide => ContactMode::Slide,
                CoreMode::Stick => ContactMode::Stick,
                CoreMode::ReverseSlide => ContactMode::ReverseSlide,
            } as i32,
            pre: Some(state_to_wire(&i.pre)),
            post: Some(state_to_wire(&i.post)),
            reach: i.pose.reach,
        })
        .collect();
    let termination = termination_to_wire(p.termination, ctx.hit_deadline);
    Plan {
        request_id: ctx.request_id,
        stream_id: ctx.stream_id.clone(),
        bats: req.bats as u32,
        method: match p.method {
            CoreMethod::Fast => Method::Fast,
            CoreMethod::Paper => Method::Paper,
        } as i32,
        controls: p.controls.clone(),
        impacts,
        final_state: Some(state_to_wire(&p.final_state)),
        objective: p.objective,
        exact: p.exact,
        feasible: p.feasible,
        solve_us: ctx.solve_us,
        evaluations: p.evaluations,
        iterations: p.iterations,
        warm: warm_to_wire(p.warm) as i32,
        termination: termination as i32,
        params: Some(ModelParams {
            gravity: Some(ps.gravity),
            radius: Some(ps.radius),
            gyration_sq: Some(req.params.gyration_sq()),
            batter_offset: Some(ps.batter_offset),
            restitution: Some(ps.restitution),
            friction: Some(ps.friction),
        }),
        limits: Some(limits_to_wire(&ls)),
        weights: p.weights.get().to_vec(),
        state_stamp: ctx.state_stamp,
        valid_until: ctx.state_stamp + p.controls.first().copied().unwrap_or(0.0),
        planner_id: ctx.planner_id.clone(),
        ..Default::default()
    }
}

fn termination_to_wire(t: CoreTermination, hit_deadline: bool) -> Termination {
    match (t, hit_deadline) {
        (CoreTermination::Exact, _) => Termination::Exact,
        (CoreTermination::Stopped, _) | (_, true) => Termination::Deadline,
        (CoreTermination::Converged, _) => Termination::Converged,
        (CoreTermination::MaxIterations, _) => Termination::MaxIterations,
        (CoreTermination::Budget, _) => Termination::Budget,
    }
}

fn warm_to_wire(w: CoreWarm) -> WarmOutcome {
    match w {
        CoreWarm::Cold => WarmOutcome::Cold,
        CoreWarm::Hit => WarmOutcome::Hit,
        CoreWarm::MissFellBackCold => WarmOutcome::Miss,
    }
}

/// Any system's plan onto the wire.
pub fn system_plan_to_wire(p: &SystemPlan, req: &SystemRequest, ctx: &PlanContext) -> Option<Plan> {
    match (p, req) {
        (SystemPlan::Disk(p), SystemRequest::Disk(r)) => Some(plan_to_wire(p, r, ctx)),
        (SystemPlan::Hopper(p), SystemRequest::Hopper(r)) => Some(hop_plan_to_wire(p, r, ctx)),
        _ => None,
    }
}

/// A hopper plan onto the wire.
pub fn hop_plan_to_wire(p: &HopPlan, req: &HopRequest, ctx: &PlanContext) -> Plan {
    let ps = req.params.spec();
    let ls = req.limits.spec();
    let hops = p
        .hops
        .iter()
        .map(|h| Hop {
            time: h.time,
            alpha: h.alpha,
            restitution: h.restitution,
            foot_x: h.foot_x,
            stone: h.stone as u32,
            pre: Some(state_to_wire(&h.pre)),
            post: Some(state_to_wire(&h.post)),
            set_time: h.set_time,
            flight: h.flight,
            impulse: h.impulse,
            edge_distance: h.edge_distance,
        })
        .collect();
    Plan {
        request_id: ctx.request_id,
        stream_id: ctx.stream_id.clone(),
        controls: p.controls.clone(),
        final_state: Some(state_to_wire(&p.apex)),
        objective: p.objective,
        exact: p.exact,
        feasible: p.feasible,
        solve_us: ctx.solve_us,
        evaluations: p.evaluations,
        iterations: p.iterations,
        warm: warm_to_wire(p.warm) as i32,
        termination: termination_to_wire(p.termination, ctx.hit_deadline) as i32,
        weights: p.weights.get().to_vec(),
        state_stamp: ctx.state_stamp,
        // Good until the first touchdown, when the first hop is spent.
        valid_until: ctx.state_stamp + p.hops.first().map_or(0.0, |h| h.time),
        planner_id: ctx.planner_id.clone(),
        system: System::Hopper as i32,
        hops,
        apex: Some(state_to_wire(&p.apex)),
        apex_time: p.apex_time,
        hopper: Some(HopperProblem {
            hops: req.hops as u32,
            params: Some(HopperParams {
                gravity: Some(ps.gravity),
                gyration_sq: Some(ps.gyration_sq),
                leg_length: Some(ps.leg_length),
                hip_offset: Some(ps.hip_offset),
                friction: Some(ps.friction),
            }),
            limits: Some(HopperLimits {
                max_abs_alpha: Some(ls.max_abs_alpha),
                min_restitution: Some(ls.min_restitution),
                max_restitution: Some(ls.max_restitution),
                min_flight: Some(ls.min_flight),
                edge_margin: Some(ls.edge_margin),
                swing_clearance: Some(ls.swing_clearance),
            }),
            terrain: stones_to_wire(req.terrain.stones()),
            footholds: req
                .footholds()
                .map(|f| f.iter().map(|&s| s as u32).collect())
                .unwrap_or_default(),
        }),
        ..Default::default()
    }
}

/// An error reply.
pub fn error_reply(
    code: plan_error::Code,
    message: impl Into<String>,
    request_id: u64,
    planner_id: &str,
) -> PlanReply {
    PlanReply {
        result: Some(plan_reply::Result::Error(PlanError {
            code: code as i32,
            message: message.into(),
            request_id,
            planner_id: planner_id.to_string(),
        })),
    }
}

/// A plan reply.
pub fn plan_reply(plan: Plan) -> PlanReply {
    PlanReply {
        result: Some(plan_reply::Result::Plan(plan)),
    }
}
