//! `flatland plan`: one plan (flags) or a stream of plans (`--jsonl`).

use std::io::{BufRead, Write};
use std::time::Instant;

use clap::Args;
use flatland_core::plan::{
    Method, Plan, PlanError, PlanRequest, PlannerOptions, Pool, WarmStart, plan_with,
};
use flatland_core::{DiskState, LimitsSpec, ParamsSpec, Violation, Weights};
use serde::{Deserialize, Serialize};

use crate::Failure;
use crate::args::{self, LimitArgs, ModelArgs};
use crate::simulate::BatReport;

/// Plan bats that take the disk from a state to a goal.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Plan in this process instead of asking the planning service.
    #[arg(long)]
    pub local: bool,
    /// Read one JSON request per line on stdin, write one reply per line.
    #[arg(long, conflicts_with_all = ["state", "goal"])]
    pub jsonl: bool,
    /// Number of bats: one, three, or a number 1..=4.
    #[arg(long, default_value = "one")]
    pub kind: String,
    /// Disk state x,y,phi,xd,yd,phid (cm, rad, cm/s, rad/s).
    #[arg(long, allow_hyphen_values = true, required_unless_present = "jsonl")]
    pub state: Option<String>,
    /// Goal state x,y,phi,xd,yd,phid.
    #[arg(long, allow_hyphen_values = true, required_unless_present = "jsonl")]
    pub goal: Option<String>,
    /// Objective weights c1..c6 (default: per kind, as in the paper).
    #[arg(long, allow_hyphen_values = true)]
    pub weights: Option<String>,
    /// fast (default) or paper.
    #[arg(long, default_value = "fast")]
    pub method: String,
    /// Previous controls to warm-start from (t1,w1,...,tN+1).
    #[arg(long, allow_hyphen_values = true)]
    pub warm: Option<String>,
    /// Seconds elapsed since the warm start's plan was made.
    #[arg(long, default_value_t = 0.0)]
    pub warm_elapsed: f64,
    /// The warm start's objective: a warm result no better than this (by
    /// half, plus 1e-6) and not exact falls back to a cold search.
    #[arg(long, default_value_t = 0.0)]
    pub warm_objective: f64,
    /// The warm start's plan's final orientation phi_f, rad (its
    /// `final_state`'s third number): the warm search then keeps that
    /// plan's number of turns instead of comparing orientations mod 2 pi.
    #[arg(long, allow_hyphen_values = true)]
    pub warm_final_phi: Option<f64>,
    /// Most model evaluations.
    #[arg(long)]
    pub max_evaluations: Option<u64>,
    /// Wall-clock budget, microseconds: the best plan so far is returned.
    #[arg(long)]
    pub budget_us: Option<u64>,
    /// Print JSON (one object) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Remote: warm-start stream id (successive plans on one stream are
    /// seeded from the last).
    #[arg(long)]
    pub stream: Option<String>,
    /// Remote: seconds to wait for the planner.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub limits: LimitArgs,
    #[command(flatten)]
    pub hopper: crate::hop::HopperArgs,
    #[command(flatten)]
    pub zenoh: crate::zargs::ZenohArgs,
}

/// The hopper request the flags give.
pub fn hop_flags(a: &PlanArgs) -> Result<crate::hop::HopJson, Failure> {
    let mut h = crate::hop::HopJson::from_flags(
        &a.hopper,
        &a.model,
        &a.limits,
        a.state.as_deref().unwrap_or_default(),
        a.goal.as_deref().unwrap_or_default(),
        a.weights.as_deref(),
    )?;
    h.max_evaluations = a.max_evaluations;
    h.budget_us = a.budget_us;
    h.stream = a.stream.clone();
    if let Some(w) = &a.warm {
        h.warm = Some(WarmStart {
            events: Vec::new(),
            controls: args::numbers(w, "--warm").map_err(Failure::input)?,
            elapsed: a.warm_elapsed,
            objective: a.warm_objective,
            final_phi: a.warm_final_phi,
            state: None,
        });
    }
    Ok(h)
}

/// A `--jsonl` line: `Some` for a hopper request, `None` for the disk's
/// (no `system`, or "disk"), or a refusal.
pub fn parse_line(line: &str) -> Result<Option<crate::hop::HopJson>, String> {
    let v: serde_json::Value =
        serde_json::from_str(line).map_err(|e| format!("malformed request: {e}"))?;
    match crate::hop::system_of(&v) {
        Some("hopper") => serde_json::from_value(v)
            .map(Some)
            .map_err(|e| format!("malformed hopper request: {e}")),
        Some("disk") => Ok(None),
        Some(other) => Err(format!("unknown system {other:?}: disk or hopper")),
        None => Err("system must be a string: disk or hopper".into()),
    }
}

/// A disk line's `system`, if given, must say "disk".
pub fn check_disk_system(j: JsonRequest) -> Result<JsonRequest, String> {
    match j.system.as_deref() {
        None | Some("disk") => Ok(j),
        Some(other) => Err(format!("unknown system {other:?}")),
    }
}

/// A plan request as JSON (a `--jsonl` line). Field names match the flags.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JsonRequest {
    /// Echoed in the reply, to match replies to requests.
    #[serde(default)]
    pub id: Option<serde_json::Value>,
    /// "disk" (or absent).
    #[serde(default)]
    pub system: Option<String>,
    /// "one", "three" or a number.
    #[serde(default = "default_kind")]
    pub kind: KindField,
    /// x, y, phi, xd, yd, phid.
    pub state: [f64; 6],
    /// The goal state.
    pub goal: [f64; 6],
    /// c1..c6.
    #[serde(default)]
    pub weights: Option<[f64; 6]>,
    /// "fast" or "paper".
    #[serde(default)]
    pub method: Method,
    /// Model parameters (paper defaults for absent fields).
    #[serde(default)]
    pub params: ParamsSpec,
    /// Limits (defaults for absent fields).
    #[serde(default)]
    pub limits: LimitsSpec,
    /// Warm start.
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

/// "one", "three", or a number of bats.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum KindField {
    /// A number of bats.
    Count(usize),
    /// A name.
    Name(String),
}

fn default_kind() -> KindField {
    KindField::Name("one".into())
}

/// Number of bats from a kind's name or count.
pub fn bats_of(kind: &KindField) -> Result<usize, String> {
    match kind {
        KindField::Count(n) => Ok(*n),
        KindField::Name(s) => match s.as_str() {
            "one" | "one-bat" | "1" => Ok(1),
            "two" | "2" => Ok(2),
            "three" | "three-bat" | "3" => Ok(3),
            "four" | "4" => Ok(4),
            other => other
                .parse()
                .map_err(|_| format!("kind must be one, three or a number of bats, got {other:?}")),
        },
    }
}

/// A method from its name.
pub fn method_of(s: &str) -> Result<Method, String> {
    match s {
        "fast" => Ok(Method::Fast),
        "paper" => Ok(Method::Paper),
        other => Err(format!("method must be fast or paper, got {other:?}")),
    }
}

/// The printed plan.
#[derive(Debug, Serialize)]
pub struct PlanReport {
    /// Echo of the request's id (`--jsonl`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<serde_json::Value>,
    /// (t1, w1, ..., tN+1).
    pub controls: Vec<f64>,
    /// g(z_f, z_g).
    pub objective: f64,
    /// g <= 1e-9.
    pub exact: bool,
    /// Every limit holds.
    pub feasible: bool,
    /// Limits broken.
    pub violations: Vec<Violation>,
    /// Each planned bat.
    pub bats: Vec<BatReport>,
    /// Predicted final state.
    pub final_state: [f64; 6],
    /// Model evaluations.
    pub evaluations: u64,
    /// Optimiser iterations.
    pub iterations: u64,
    /// Why the search stopped.
    pub termination: flatland_core::plan::Termination,
    /// How the warm start went.
    pub warm: flatland_core::plan::WarmOutcome,
    /// fast or paper.
    pub method: Method,
    /// Weights used.
    pub weights: Weights,
    /// Wall time of the solve, microseconds.
    pub solve_us: f64,
    /// Which planner answered (remote only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub planner_id: Option<String>,
}

impl PlanReport {
    /// From a plan and its solve time.
    pub fn new(p: &Plan, solve_us: f64, id: Option<serde_json::Value>) -> Self {
        Self {
            id,
            controls: p.controls.clone(),
            objective: p.objective,
            exact: p.exact,
            feasible: p.feasible,
            violations: p.violations.clone(),
            bats: p.impacts.iter().map(BatReport::from).collect(),
            final_state: p.final_state.to_array(),
            evaluations: p.evaluations,
            iterations: p.iterations,
            termination: p.termination,
            warm: p.warm,
            method: p.method,
            weights: p.weights,
            solve_us,
            planner_id: None,
        }
    }
}

/// Error codes of a failed plan, as in the `--jsonl` replies: the wire's.
pub fn error_code(e: &PlanError) -> &'static str {
    flatland_proto::error_code(e).as_str_name()
}

/// A request turned into the core's, or a (code, message) refusal.
pub fn to_request(j: &JsonRequest) -> Result<(PlanRequest, Option<u64>), (&'static str, String)> {
    let bats = bats_of(&j.kind).map_err(|m| ("BAD_REQUEST", m))?;
    let params = j
        .params
        .validate()
        .map_err(|e| ("INVALID_PARAMS", e.to_string()))?;
    let limits = j
        .limits
        .validate()
        .map_err(|e| ("INVALID_PARAMS", e.to_string()))?;
    let weights = j
        .weights
        .map(Weights::new)
        .transpose()
        .map_err(|e| ("BAD_REQUEST", e.to_string()))?;
    let mut req = PlanRequest::new(
        DiskState::from_array(j.state),
        DiskState::from_array(j.goal),
        bats,
    );
    req.weights = weights;
    req.method = j.method;
    req.params = params;
    req.limits = limits;
    req.warm = j.warm.clone();
    req.max_evaluations = j.max_evaluations;
    if let Some(o) = j.options {
        req.options = o;
    }
    if j.budget_us == Some(0) {
        return Err(("BAD_REQUEST", "empty budget: budget_us is 0".into()));
    }
    Ok((req, j.budget_us))
}

/// The helper threads local plans run on: one per core less one, made on
/// first use (the plans are the same as on one thread, sooner).
pub fn local_pool() -> &'static Pool {
    static POOL: std::sync::OnceLock<Pool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| Pool::per_core().unwrap_or_default())
}

/// Plan with an optional wall-clock budget; returns the plan and its solve
/// time in microseconds.
pub fn timed_plan(req: &PlanRequest, budget_us: Option<u64>) -> (Result<Plan, PlanError>, f64) {
    let pool = local_pool();
    let start = Instant::now();
    let deadline = budget_us.map(|us| start + std::time::Duration::from_micros(us));
    let mut stop = || deadline.is_some_and(|d| Instant::now() >= d);
    let result = plan_with(req, &mut stop, pool);
    (result, start.elapsed().as_secs_f64() * 1e6)
}

pub fn flags_request(a: &PlanArgs) -> Result<JsonRequest, String> {
    let state = args::state(a.state.as_deref().unwrap_or_default(), "--state")
        .map_err(|e| e.to_string())?;
    let goal =
        args::state(a.goal.as_deref().unwrap_or_default(), "--goal").map_err(|e| e.to_string())?;
    let weights = match &a.weights {
        None => None,
        Some(w) => {
            let v = args::numbers(w, "--weights").map_err(|e| e.to_string())?;
            Some(
                <[f64; 6]>::try_from(v.as_slice())
                    .map_err(|_| format!("--weights needs 6 numbers, got {}", v.len()))?,
            )
        }
    };
    let warm = match &a.warm {
        None => None,
        Some(w) => Some(WarmStart {
            events: Vec::new(),
            controls: args::numbers(w, "--warm").map_err(|e| e.to_string())?,
            elapsed: a.warm_elapsed,
            objective: a.warm_objective,
            final_phi: a.warm_final_phi,
            state: None,
        }),
    };
    Ok(JsonRequest {
        id: None,
        system: None,
        kind: KindField::Name(a.kind.clone()),
        state: state.to_array(),
        goal: goal.to_array(),
        weights,
        method: method_of(&a.method)?,
        params: a.model.spec(),
        limits: a.limits.spec(),
        warm,
        max_evaluations: a.max_evaluations,
        budget_us: a.budget_us,
        options: None,
        stream: a.stream.clone(),
    })
}

/// Run `flatland plan`.
pub fn run(a: &PlanArgs) -> Result<(), Failure> {
    if !a.local {
        return crate::remote::run_plan(a);
    }
    if a.jsonl {
        return run_jsonl();
    }
    if a.hopper.is_hopper()? {
        let h = hop_flags(a)?;
        let (req, budget) = h.to_request().map_err(|(_, m)| Failure::Input(m))?;
        let (result, us) = crate::hop::timed_plan(&req, budget);
        let r = crate::hop::HopReport::new(&result.map_err(Failure::input)?, us, None);
        return if a.json {
            crate::print_json(&r)
        } else {
            crate::hop::print_table(&r);
            Ok(())
        };
    }
    let j = flags_request(a).map_err(Failure::Input)?;
    let (req, budget) = to_request(&j).map_err(|(_, m)| Failure::Input(m))?;
    let (result, us) = timed_plan(&req, budget);
    let p = result.map_err(Failure::input)?;
    let report = PlanReport::new(&p, us, None);
    if a.json {
        crate::print_json(&report)
    } else {
        print_table(&report);
        Ok(())
    }
}

/// One error reply line.
#[derive(Debug, Serialize)]
pub struct ErrorReply<'a> {
    /// Echo of the request's id.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<serde_json::Value>,
    /// The error.
    pub error: ErrorBody<'a>,
}

#[derive(Debug, Serialize)]
pub struct ErrorBody<'a> {
    /// The code, as on the wire.
    pub code: &'a str,
    /// For people.
    pub message: String,
}

fn run_jsonl() -> Result<(), Failure> {
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| Failure::Other(e.into()))?;
        if line.trim().is_empty() {
            continue;
        }
        let refuse = |id, code, message| {
            serde_json::to_string(&ErrorReply {
                id,
                error: ErrorBody { code, message },
            })
        };
        let reply = match parse_line(&line) {
            Err(m) => refuse(None, "BAD_REQUEST", m),
            Ok(Some(h)) => match h.to_request() {
                Err((code, m)) => refuse(h.id, code, m),
                Ok((req, budget)) => match crate::hop::timed_plan(&req, budget) {
                    (Ok(p), us) => serde_json::to_string(&crate::hop::HopReport::new(&p, us, h.id)),
                    (Err(e), _) => refuse(h.id, error_code(&e), e.to_string()),
                },
            },
            Ok(None) => match serde_json::from_str::<JsonRequest>(&line)
                .map_err(|e| format!("malformed request: {e}"))
                .and_then(check_disk_system)
            {
                Err(m) => refuse(None, "BAD_REQUEST", m),
                Ok(j) => match to_request(&j) {
                    Err((code, message)) => serde_json::to_string(&ErrorReply {
                        id: j.id,
                        error: ErrorBody { code, message },
                    }),
                    Ok((req, budget)) => match timed_plan(&req, budget) {
                        (Ok(p), us) => serde_json::to_string(&PlanReport::new(&p, us, j.id)),
                        (Err(e), _) => serde_json::to_string(&ErrorReply {
                            id: j.id,
                            error: ErrorBody {
                                code: error_code(&e),
                                message: e.to_string(),
                            },
                        }),
                    },
                },
            },
        };
        let reply = reply.map_err(|e| Failure::Other(e.into()))?;
        writeln!(out, "{reply}").map_err(|e| Failure::Other(e.into()))?;
        out.flush().map_err(|e| Failure::Other(e.into()))?;
    }
    Ok(())
}

/// The first two lines of a printed plan, for any system: what it is,
/// how the search went, and the controls.
#[allow(clippy::too_many_arguments)]
pub fn print_head(
    what: &str,
    objective: f64,
    exact: bool,
    feasible: bool,
    termination: flatland_core::plan::Termination,
    iterations: u64,
    evaluations: u64,
    solve_us: f64,
    controls: &[f64],
) {
    println!(
        "{what}: objective {objective:.3e} ({}), {}, {termination:?} after {iterations} iterations, {evaluations} evaluations, {solve_us:.1} us",
        if exact { "exact" } else { "not exact" },
        if feasible { "feasible" } else { "NOT feasible" },
    );
    println!(
        "controls: {}",
        controls
            .iter()
            .map(|v| format!("{v:.6}"))
            .collect::<Vec<_>>()
            .join(",")
    );
}

pub fn print_table(r: &PlanReport) {
    print_head(
        &format!("{} plan, {} bat(s)", r.method.as_str(), r.bats.len()),
        r.objective,
        r.exact,
        r.feasible,
        r.termination,
        r.iterations,
        r.evaluations,
        r.solve_us,
        &r.controls,
    );
    println!(
        "{:>3} {:>8} {:>9} {:>9} {:>13}",
        "bat", "time s", "theta", "thetad", "mode"
    );
    for (i, b) in r.bats.iter().enumerate() {
        println!(
            "{:>3} {:>8.4} {:>9.5} {:>9.5} {:>13}",
            i + 1,
            b.time,
            b.theta,
            b.theta_dot,
            b.mode
        );
    }
    println!(
        "final state: {}",
        r.final_state
            .iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    for v in &r.violations {
        println!("  violates: {v}");
    }
}
