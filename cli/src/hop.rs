//! The hopper in `flatland simulate` and `flatland plan` (`--system
//! hopper`): its flags, its JSON request and report, local and through the
//! service. The planner and the service are the disk's; this is glue.

use std::time::Instant;

use clap::Args;
use flatland_core::hopper::{
    BodyState, Hop, HopLimitsSpec, HopViolation, HopperParamsSpec, Stone, Terrain, simulate_hops,
};
use flatland_core::plan::hop::{HopPlan, HopRequest, plan_hops_with};
use flatland_core::plan::{PlanError, PlannerOptions, Termination, WarmOutcome, WarmStart};
use flatland_core::{Weights, model::Input};
use flatland_hopper::Course;
use flatland_proto as pb;
use flatland_scenarios::course::{CourseOptions, CourseReport};
use serde::{Deserialize, Serialize};

use crate::Failure;
use crate::args::{self, LimitArgs, ModelArgs};

/// The hopper's flags, shared by `simulate` and `plan`.
#[derive(Debug, Clone, Args)]
pub struct HopperArgs {
    /// The system: disk (default) or hopper.
    #[arg(long, default_value = "disk")]
    pub system: String,
    /// Hopper: the stones as JSON, [[x_left, x_right, top], ...] (null for an
    /// unbounded edge); default flat ground at height 0.
    #[arg(long, allow_hyphen_values = true)]
    pub terrain: Option<String>,
    /// Hopper: the stone each hop must land on, 0-based (k0,k1,...).
    #[arg(long)]
    pub footholds: Option<String>,
    /// Hopper: the hip's offset d above the centre of mass, cm [0].
    #[arg(long, allow_hyphen_values = true)]
    pub hip: Option<f64>,
    /// Hopper: leg length L, cm [10].
    #[arg(long)]
    pub leg_length: Option<f64>,
    /// Hopper: |alpha| bound, rad [0.6].
    #[arg(long)]
    pub max_abs_alpha: Option<f64>,
    /// Hopper: least e [0.5].
    #[arg(long)]
    pub min_restitution: Option<f64>,
    /// Hopper: largest e [1.3].
    #[arg(long)]
    pub max_restitution: Option<f64>,
    /// Hopper: foot at least this inside its stone's edges, cm [0.5].
    #[arg(long)]
    pub edge_margin: Option<f64>,
    /// Hopper: the leg's sweep between hops at least this above the
    /// stones, cm [1].
    #[arg(long)]
    pub swing_clearance: Option<f64>,
    /// Hopper: number of hops, 1..=6 (plan).
    #[arg(long, default_value_t = 1)]
    pub hops: usize,
}

impl HopperArgs {
    /// True for `--system hopper`; an unknown system is refused.
    pub fn is_hopper(&self) -> Result<bool, Failure> {
        match self.system.as_str() {
            "disk" => Ok(false),
            "hopper" => Ok(true),
            other => Err(Failure::Input(format!(
                "--system must be disk or hopper, got {other:?}"
            ))),
        }
    }

    /// The hopper's parameters: --gravity, --gyration-sq and --friction
    /// are shared with the disk (with the hopper's defaults); the disk's
    /// own flags are refused.
    pub fn params(&self, m: &ModelArgs) -> Result<HopperParamsSpec, Failure> {
        for (given, flag) in [
            (m.radius.is_some(), "--radius"),
            (m.batter_offset.is_some(), "--batter-offset"),
            (m.restitution.is_some(), "--restitution"),
        ] {
            if given {
                return Err(Failure::Input(format!(
                    "{flag} is the disk's; the hopper's e is a control"
                )));
            }
        }
        let d = HopperParamsSpec::default();
        Ok(HopperParamsSpec {
            gravity: m.gravity.unwrap_or(d.gravity),
            gyration_sq: m.gyration_sq.unwrap_or(d.gyration_sq),
            leg_length: self.leg_length.unwrap_or(d.leg_length),
            hip_offset: self.hip.unwrap_or(d.hip_offset),
            friction: m.friction.unwrap_or(d.friction),
        })
    }

    /// The hopper's limits: --min-flight is shared with the disk.
    pub fn limits(&self, l: &LimitArgs) -> Result<HopLimitsSpec, Failure> {
        for (given, flag) in [
            (l.theta_dot_min.is_some(), "--theta-dot-min"),
            (l.theta_dot_max.is_some(), "--theta-dot-max"),
            (l.max_abs_theta.is_some(), "--max-abs-theta"),
            (l.max_reach.is_some(), "--max-reach"),
            (l.table.is_some(), "--table"),
            (l.table_margin.is_some(), "--table-margin"),
        ] {
            if given {
                return Err(Failure::Input(format!("{flag} is the disk's")));
            }
        }
        let d = HopLimitsSpec::default();
        Ok(HopLimitsSpec {
            max_abs_alpha: self.max_abs_alpha.unwrap_or(d.max_abs_alpha),
            min_restitution: self.min_restitution.unwrap_or(d.min_restitution),
            max_restitution: self.max_restitution.unwrap_or(d.max_restitution),
            min_flight: l.min_flight.unwrap_or(d.min_flight),
            edge_margin: self.edge_margin.unwrap_or(d.edge_margin),
            swing_clearance: self.swing_clearance.unwrap_or(d.swing_clearance),
        })
    }

    /// The stones, as in JSON.
    pub fn terrain(&self) -> Result<Option<Vec<StoneJson>>, Failure> {
        self.terrain
            .as_deref()
            .map(|t| {
                serde_json::from_str(t).map_err(|e| {
                    Failure::Input(format!(
                        "--terrain: {e} (expected [[x_left, x_right, top], ...])"
                    ))
                })
            })
            .transpose()
    }

    /// The footholds.
    pub fn footholds(&self) -> Result<Option<Vec<usize>>, Failure> {
        self.footholds
            .as_deref()
            .map(|f| {
                f.split(',')
                    .map(|s| {
                        s.trim().parse::<usize>().map_err(|_| {
                            Failure::Input(format!("--footholds: {s:?} is not a stone index"))
                        })
                    })
                    .collect()
            })
            .transpose()
    }
}

/// A stone in JSON: [x_left, x_right, top], null for an unbounded edge.
pub type StoneJson = (Option<f64>, Option<f64>, f64);

fn stones(t: &[StoneJson]) -> Vec<Stone> {
    t.iter()
        .map(|&(l, r, top)| Stone {
            x_left: l.unwrap_or(f64::NEG_INFINITY),
            x_right: r.unwrap_or(f64::INFINITY),
            top,
        })
        .collect()
}

/// A hopper request as JSON (a `--jsonl` line with `"system": "hopper"`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HopJson {
    /// Echoed in the reply.
    #[serde(default)]
    pub id: Option<serde_json::Value>,
    /// "hopper".
    pub system: String,
    /// Number of hops, 1..=6.
    #[serde(default = "one")]
    pub hops: usize,
    /// The body's state.
    pub state: [f64; 6],
    /// The apex wanted.
    pub goal: [f64; 6],
    /// c1..c6.
    #[serde(default)]
    pub weights: Option<[f64; 6]>,
    /// [[x_left, x_right, top], ...]; absent: flat ground.
    #[serde(default)]
    pub terrain: Option<Vec<StoneJson>>,
    /// The stone of each hop.
    #[serde(default)]
    pub footholds: Option<Vec<usize>>,
    /// Hopper parameters.
    #[serde(default)]
    pub params: HopperParamsSpec,
    /// Hopper limits.
    #[serde(default)]
    pub limits: HopLimitsSpec,
    /// Warm start (local only): controls, elapsed, objective, events.
    #[serde(default)]
    pub warm: Option<WarmStart>,
    /// Most model evaluations.
    #[serde(default)]
    pub max_evaluations: Option<u64>,
    /// Wall-clock budget, microseconds.
    #[serde(default)]
    pub budget_us: Option<u64>,
    /// Search sizes (local only).
    #[serde(default)]
    pub options: Option<PlannerOptions>,
    /// Warm-start stream (remote only).
    #[serde(default)]
    pub stream: Option<String>,
}

fn one() -> usize {
    1
}

impl HopJson {
    /// From the flags.
    pub fn from_flags(
        h: &HopperArgs,
        m: &ModelArgs,
        l: &LimitArgs,
        state: &str,
        goal: &str,
        weights: Option<&str>,
    ) -> Result<Self, Failure> {
        let state = args::state(state, "--state").map_err(Failure::input)?;
        let goal = args::state(goal, "--goal").map_err(Failure::input)?;
        let weights = weights
            .map(|w| {
                let v = args::numbers(w, "--weights").map_err(Failure::input)?;
                <[f64; 6]>::try_from(v.as_slice()).map_err(|_| {
                    Failure::Input(format!("--weights needs 6 numbers, got {}", v.len()))
                })
            })
            .transpose()?;
        Ok(Self {
            id: None,
            system: "hopper".into(),
            hops: h.hops,
            state: state.to_array(),
            goal: goal.to_array(),
            weights,
            terrain: h.terrain()?,
            footholds: h.footholds()?,
            params: h.params(m)?,
            limits: h.limits(l)?,
            warm: None,
            max_evaluations: None,
            budget_us: None,
            options: None,
            stream: None,
        })
    }

    /// The core request, or a (code, message) refusal, as the wire's
    /// validation would give.
    pub fn to_request(&self) -> Result<(HopRequest, Option<u64>), (&'static str, String)> {
        let wire = self.wire(0)?;
        let v = pb::validate_request(&wire).map_err(|e| (e.code.as_str_name(), e.message))?;
        let flatland_core::plan::SystemRequest::Hopper(mut r) = v.core else {
            return Err(("INTERNAL", "not a hopper request".into()));
        };
        r.warm = self.warm.clone();
        if let Some(o) = self.options {
            r.options = o;
        }
        if self.budget_us == Some(0) {
            return Err(("BAD_REQUEST", "empty budget: budget_us is 0".into()));
        }
        Ok((r, self.budget_us))
    }

    /// The wire request.
    pub fn wire(&self, request_id: u64) -> Result<pb::PlanRequest, (&'static str, String)> {
        if self.system != "hopper" {
            return Err(("BAD_REQUEST", format!("unknown system {:?}", self.system)));
        }
        if self.hops == 0 {
            return Err(("BAD_REQUEST", "hops must be 1..=6, got 0".into()));
        }
        let footholds: Vec<usize> = self.footholds.iter().flatten().copied().collect();
        Ok(pb::PlanRequest {
            request_id,
            stream_id: self.stream.clone().unwrap_or_default(),
            state: Some(pb::state_to_wire(&BodyState::from_array(self.state))),
            goal: Some(pb::state_to_wire(&BodyState::from_array(self.goal))),
            weights: self.weights.map(|w| w.to_vec()).unwrap_or_default(),
            deadline_us: self.budget_us.unwrap_or(0),
            max_evaluations: self.max_evaluations.unwrap_or(0),
            system: pb::System::Hopper as i32,
            hopper: Some(pb::hopper_problem_to_wire(
                &self.params,
                &self.limits,
                &stones(self.terrain.as_deref().unwrap_or(&[])),
                self.hops,
                &footholds,
            )),
            ..Default::default()
        })
    }
}

/// One hop as printed.
#[derive(Debug, Serialize)]
pub struct HopOut {
    /// Touchdown, s since t = 0.
    pub time: f64,
    /// Leg angle, rad.
    pub alpha: f64,
    /// e.
    pub restitution: f64,
    /// Foot x at touchdown, cm.
    pub foot_x: f64,
    /// The stone landed on.
    pub stone: usize,
    /// When the leg was set, s.
    pub set_time: f64,
    /// The flight before the touchdown, s.
    pub flight: f64,
    /// Stance impulse, cm/s.
    pub impulse: f64,
    /// Foot to its stone's nearer edge, cm (null: unbounded).
    pub edge_distance: Option<f64>,
    /// Body before touchdown.
    pub pre: [f64; 6],
    /// Body after liftoff.
    pub post: [f64; 6],
}

impl From<&Hop> for HopOut {
    fn from(h: &Hop) -> Self {
        Self {
            time: h.time,
            alpha: h.alpha,
            restitution: h.restitution,
            foot_x: h.foot_x,
            stone: h.stone,
            set_time: h.set_time,
            flight: h.flight,
            impulse: h.impulse,
            edge_distance: h.edge_distance.is_finite().then_some(h.edge_distance),
            pre: h.pre.to_array(),
            post: h.post.to_array(),
        }
    }
}

/// The printed hopper plan.
#[derive(Debug, Serialize)]
pub struct HopReport {
    /// Echo of the request's id.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<serde_json::Value>,
    /// "hopper".
    pub system: &'static str,
    /// (alpha_1, e_1, ..., alpha_N, e_N).
    pub controls: Vec<f64>,
    /// g(apex, goal).
    pub objective: f64,
    /// g <= 1e-9.
    pub exact: bool,
    /// Every limit holds.
    pub feasible: bool,
    /// Limits broken.
    pub violations: Vec<HopViolation>,
    /// Each hop.
    pub hops: Vec<HopOut>,
    /// The apex after the last hop.
    pub apex: [f64; 6],
    /// When, s.
    pub apex_time: f64,
    /// Model evaluations.
    pub evaluations: u64,
    /// Optimiser iterations.
    pub iterations: u64,
    /// Why the search stopped.
    pub termination: Termination,
    /// How the warm start went.
    pub warm: WarmOutcome,
    /// Weights used.
    pub weights: Weights,
    /// Wall time of the solve, microseconds.
    pub solve_us: f64,
    /// Which planner answered (remote only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub planner_id: Option<String>,
}

impl HopReport {
    /// From a plan.
    pub fn new(p: &HopPlan, solve_us: f64, id: Option<serde_json::Value>) -> Self {
        Self {
            id,
            system: "hopper",
            controls: p.controls.clone(),
            objective: p.objective,
            exact: p.exact,
            feasible: p.feasible,
            violations: p.violations.clone(),
            hops: p.hops.iter().map(HopOut::from).collect(),
            apex: p.apex.to_array(),
            apex_time: p.apex_time,
            evaluations: p.evaluations,
            iterations: p.iterations,
            termination: p.termination,
            warm: p.warm,
            weights: p.weights,
            solve_us,
            planner_id: None,
        }
    }

    /// From a wire plan: the controls are simulated here with what the
    /// planner echoed (parameters, limits, terrain, footholds), so hops and
    /// violations are reported as `--local` reports them.
    pub fn from_wire(
        plan: &pb::Plan,
        state: &[f64; 6],
        id: Option<serde_json::Value>,
    ) -> Result<Self, String> {
        let h = plan.hopper.clone().unwrap_or_default();
        let params = pb::hopper_params_spec(h.params.as_ref())
            .validate()
            .map_err(|e| e.to_string())?;
        let limits = pb::hopper_limits_spec(h.limits.as_ref())
            .validate()
            .map_err(|e| e.to_string())?;
        let terrain = Terrain::new(pb::stones_from_wire(&h.terrain)).map_err(|e| e.to_string())?;
        let footholds: Vec<usize> = h.footholds.iter().map(|&f| f as usize).collect();
        let traj = simulate_hops(
            &params,
            &terrain,
            &BodyState::from_array(*state),
            &plan.controls,
        )
        .map_err(|e| format!("the planner's controls do not simulate: {e}"))?;
        let violations = limits.violations(
            &traj.hops,
            &params,
            (!footholds.is_empty()).then_some(footholds.as_slice()),
        );
        let core = HopPlan {
            controls: plan.controls.clone(),
            objective: plan.objective,
            exact: plan.exact,
            feasible: plan.feasible,
            violations,
            hops: traj.hops,
            apex: traj.apex,
            apex_time: traj.apex_time,
            evaluations: plan.evaluations,
            iterations: plan.iterations,
            termination: crate::remote::termination_of(plan.termination),
            warm: crate::remote::warm_of(plan.warm),
            weights: <[f64; 6]>::try_from(plan.weights.as_slice())
                .ok()
                .and_then(|w| Weights::new(w).ok())
                .unwrap_or(Weights::HOPS),
        };
        let mut r = Self::new(&core, plan.solve_us, id);
        r.planner_id = Some(plan.planner_id.clone());
        Ok(r)
    }
}

/// Plan hops locally with an optional wall-clock budget.
pub fn timed_plan(req: &HopRequest, budget_us: Option<u64>) -> (Result<HopPlan, PlanError>, f64) {
    let pool = crate::plan::local_pool();
    let start = Instant::now();
    let deadline = budget_us.map(|us| start + std::time::Duration::from_micros(us));
    let result = plan_hops_with(
        req,
        &mut || deadline.is_some_and(|d| Instant::now() >= d),
        pool,
    );
    (result, start.elapsed().as_secs_f64() * 1e6)
}

/// The `simulate --system hopper --json` object.
#[derive(Debug, Serialize)]
pub struct HopSimulateReport {
    /// "hopper".
    pub system: &'static str,
    /// Each hop.
    pub hops: Vec<HopOut>,
    /// The apex after the last hop.
    pub apex: [f64; 6],
    /// When, s.
    pub apex_time: f64,
    /// No limit broken.
    pub feasible: bool,
    /// Each limit broken (flight, edge, slip, foothold).
    pub violations: Vec<HopViolation>,
    /// The parameters used.
    pub params: HopperParamsSpec,
}

/// `flatland simulate --system hopper`. Controls outside the leg's and the
/// bow's box (|alpha|, e) are refused as input (exit 2): they are what the
/// actuators cannot do, not a plan that breaks a limit; the state limits
/// (flight, edges, slip, footholds) are reported as violations.
pub fn simulate(
    h: &HopperArgs,
    m: &ModelArgs,
    l: &LimitArgs,
    state: &str,
    controls: &str,
    json: bool,
) -> Result<(), Failure> {
    let z0 = args::state(state, "--state").map_err(Failure::input)?;
    let u = args::numbers(controls, "--controls").map_err(Failure::input)?;
    let params = h.params(m)?.validate().map_err(Failure::input)?;
    let limits = h.limits(l)?.validate().map_err(Failure::input)?;
    let terrain =
        Terrain::new(stones(h.terrain()?.as_deref().unwrap_or(&[]))).map_err(Failure::input)?;
    let footholds = h.footholds()?;
    if let Some(f) = &footholds {
        if let Some(&bad) = f.iter().find(|&&s| s >= terrain.stones().len()) {
            return Err(Failure::Input(format!(
                "foothold {bad} names no stone (the terrain has {})",
                terrain.stones().len()
            )));
        }
    }
    let s = limits.spec();
    for (k, c) in u.chunks(2).enumerate() {
        if c.len() == 2 && c.iter().all(|v| v.is_finite()) {
            if c[0].abs() > s.max_abs_alpha {
                return Err(Failure::Input(format!(
                    "hop {}: alpha {} is beyond the leg's range |alpha| <= {}",
                    k + 1,
                    c[0],
                    s.max_abs_alpha
                )));
            }
            if !(s.min_restitution..=s.max_restitution).contains(&c[1]) {
                return Err(Failure::Input(format!(
                    "hop {}: e {} is outside the bow's range [{}, {}]",
                    k + 1,
                    c[1],
                    s.min_restitution,
                    s.max_restitution
                )));
            }
        }
    }
    let traj = simulate_hops(&params, &terrain, &z0, &u).map_err(|e| match e {
        flatland_core::hopper::HopError::NonFinite {
            what: Input::Control(i),
        } => Failure::Input(format!("control {i} is not a finite number")),
        e => Failure::input(e),
    })?;
    let violations = limits.violations(&traj.hops, &params, footholds.as_deref());
    let report = HopSimulateReport {
        system: "hopper",
        hops: traj.hops.iter().map(HopOut::from).collect(),
        apex: traj.apex.to_array(),
        apex_time: traj.apex_time,
        feasible: violations.is_empty(),
        violations,
        params: params.spec(),
    };
    if json {
        return crate::print_json(&report);
    }
    println!(
        "{:>3} {:>8} {:>8} {:>7} {:>9} {:>5}  post-liftoff state (x y phi xd yd phid)",
        "hop", "time s", "alpha", "e", "foot x", "stone"
    );
    for (k, o) in report.hops.iter().enumerate() {
        println!(
            "{:>3} {:>8.4} {:>8.5} {:>7.4} {:>9.4} {:>5}  {}",
            k + 1,
            o.time,
            o.alpha,
            o.restitution,
            o.foot_x,
            o.stone,
            fmt6(&o.post)
        );
    }
    println!("apex at {:.4} s: {}", report.apex_time, fmt6(&report.apex));
    print_violations(report.feasible, &report.violations);
    Ok(())
}

fn fmt6(z: &[f64; 6]) -> String {
    z.iter()
        .map(|v| format!("{v:>10.4}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_violations(feasible: bool, v: &[HopViolation]) {
    if feasible {
        println!("feasible: every limit holds");
    } else {
        println!("NOT feasible:");
        for x in v {
            println!("  {x:?}");
        }
    }
}

/// Print a hopper plan as a table.
pub fn print_table(r: &HopReport) {
    crate::plan::print_head(
        &format!("hopper plan, {} hop(s)", r.hops.len()),
        r.objective,
        r.exact,
        r.feasible,
        r.termination,
        r.iterations,
        r.evaluations,
        r.solve_us,
        &r.controls,
    );
    for (k, o) in r.hops.iter().enumerate() {
        println!(
            "hop {} at {:.4} s: alpha {:.5}, e {:.4}, foot x {:.4} on stone {}",
            k + 1,
            o.time,
            o.alpha,
            o.restitution,
            o.foot_x,
            o.stone
        );
    }
    println!("apex at {:.4} s: {}", r.apex_time, fmt6(&r.apex));
    print_violations(r.feasible, &r.violations);
}

/// Which system a JSON line is for: "disk" when absent.
pub fn system_of(line: &serde_json::Value) -> Option<&str> {
    match line.get("system") {
        None | Some(serde_json::Value::Null) => Some("disk"),
        Some(serde_json::Value::String(s)) => Some(s.as_str()),
        Some(_) => None,
    }
}

/// `flatland hop`: the planner, a simulated hopper and its controller in
/// this process over zenoh on loopback, across a course of stones.
#[derive(Debug, Args)]
pub struct HopCourseArgs {
    /// The course (JSON: stones, start, height, speed); default the easy
    /// course of examples/courses/easy.json.
    #[arg(long)]
    pub course: Option<std::path::PathBuf>,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Camera-like noise on the hopper's state estimate.
    #[arg(long)]
    pub noisy: bool,
    /// Hops per plan (the first is flown, then it replans).
    #[arg(long, default_value_t = 3)]
    pub hops: usize,
    /// Give up after this long, s.
    #[arg(long, default_value_t = 40.0)]
    pub max_time: f64,
    /// Last line: the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Also draw the run (course, body path, leg at each touchdown,
    /// planned and flown footholds) into this directory, as
    /// hop-<course>-seed<N>.png and .svg.
    #[arg(long)]
    pub figure: Option<std::path::PathBuf>,
}

/// The easy course, compiled in so `flatland hop` needs no file.
pub const EASY_COURSE: &str = include_str!("../../examples/courses/easy.json");
/// The hard course (`flatland figures` draws a run of it).
pub const HARD_COURSE: &str = include_str!("../../examples/courses/hard.json");

/// Fly `course` with an in-process planner over zenoh on loopback.
pub fn fly(course: &Course, opts: &CourseOptions) -> Result<CourseReport, Failure> {
    crate::runtime()?
        .block_on(flatland_scenarios::course::fly_local(course, opts))
        .map_err(Failure::scenario)
}

/// The figure's data for a flown course.
pub fn figure_of(
    course: &Course,
    r: &CourseReport,
    noisy: bool,
) -> flatland_figures::hopper::HopperRun {
    use flatland_figures::hopper::{HopperRun, RunAim, RunTouchdown};
    let outcome = if r.finished {
        "stopped on the last stone".to_string()
    } else if r.falls.is_empty() {
        "did not finish".to_string()
    } else {
        "fell".to_string()
    };
    let fallbacks = r.controller.fallbacks;
    HopperRun {
        title: format!(
            "Hopper on the {:?} course, seed {}{}: {} hops ({} on the fallback), {}",
            course.name,
            r.seed,
            if noisy { ", noisy estimate" } else { "" },
            r.hops,
            fallbacks,
            outcome
        ),
        stones: course.stones.clone(),
        leg_length: r.params.leg_length(),
        hip_offset: r.params.hip_offset(),
        body_radius: r.body_radius,
        path: r.log.samples.iter().map(|s| (s.body.x, s.body.y)).collect(),
        touchdowns: r
            .log
            .touchdowns
            .iter()
            .zip(&r.footholds)
            .map(|(t, f)| RunTouchdown {
                body: t.pre,
                alpha: t.alpha,
                stone: t.stone,
                foot_x: t.foot_x,
                on_stone: f.on_stone,
            })
            .collect(),
        aims: r
            .controller
            .aims
            .iter()
            .map(|a| RunAim {
                hop: usize::try_from(a.flight).unwrap_or(usize::MAX),
                stone: a.stone,
                foot_x: a.foot_x,
                from_plan: a.source == "plan",
            })
            .collect(),
        fall: r.log.fall.as_ref().and_then(|(_, why)| {
            r.log
                .samples
                .last()
                .map(|s| ((s.body.x, s.body.y), why.clone()))
        }),
    }
}

/// Run `flatland hop`.
pub fn run_course(a: &HopCourseArgs) -> Result<(), Failure> {
    use flatland_hopper::{HopControllerConfig, HopperNodeConfig};
    let text = match &a.course {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| Failure::Input(format!("{}: {e}", p.display())))?,
        None => EASY_COURSE.to_string(),
    };
    let course = Course::from_json(&text).map_err(Failure::input)?;
    if !(1..=6).contains(&a.hops) {
        return Err(Failure::Input(format!(
            "--hops must be 1..=6, got {}",
            a.hops
        )));
    }
    let opts = CourseOptions {
        seed: a.seed,
        noisy: a.noisy,
        max_time: a.max_time,
        node: HopperNodeConfig {
            controller: HopControllerConfig {
                hops: a.hops,
                ..HopControllerConfig::default()
            },
            ..HopperNodeConfig::default()
        },
    };
    let report = fly(&course, &opts)?;
    println!(
        "course {:?}: {} stones, seed {}{}",
        course.name,
        course.stones.len(),
        a.seed,
        if a.noisy { ", noisy estimate" } else { "" }
    );
    for (k, f) in report.footholds.iter().enumerate() {
        println!(
            "hop {:2}  t {:6.2} s  stone {}{}  foot {:7.2} cm ({:+.2} from its centre, {:.2} inside)  apex {:5.2} cm above, {:+6.2} cm/s",
            k + 1,
            f.time,
            f.stone,
            if f.on_stone { " " } else { "!" },
            f.foot_x,
            f.from_centre,
            f.edge_distance,
            f.apex_height,
            f.apex_speed
        );
    }
    let c = &report.controller;
    println!(
        "{} hops, {} off the wanted stone, {}; plans {}, fallbacks {}, estimate to plan p50 {:.2} ms p99 {:.2} ms{}",
        report.hops,
        report.footholds.iter().filter(|f| !f.on_stone).count(),
        if report.finished {
            "stopped on the last stone"
        } else {
            "did not finish"
        },
        c.plans,
        c.fallbacks,
        c.estimate_to_plan_ms.p50,
        c.estimate_to_plan_ms.p99,
        if report.falls.is_empty() {
            String::new()
        } else {
            format!("; fell: {}", report.falls.join("; "))
        }
    );
    if !c.errors.is_empty() {
        let e: Vec<String> = c.errors.iter().map(|(m, n)| format!("{n} x {m}")).collect();
        println!("request errors: {}", e.join("; "));
    }
    if let Some(dir) = &a.figure {
        let name = format!("hop-{}-seed{}", slug(&course.name), a.seed);
        let files =
            flatland_figures::hopper::write(dir, &name, &figure_of(&course, &report, a.noisy))
                .map_err(|e| Failure::Other(e.into()))?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    if a.json {
        crate::print_json(&report)?;
    }
    Ok(())
}

/// A course name as a file name: letters, digits and '-' only.
fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    if s.is_empty() { "course".into() } else { s }
}
