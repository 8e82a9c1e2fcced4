//! Remote `flatland plan`: the same flags and JSON as `--local`, through the
//! planning service.

use std::io::{BufRead, Write};
use std::time::Duration;

use flatland_client::{ClientConfig, ClientError, Planner};
use flatland_core::plan::{Method, Plan, Termination, WarmOutcome};
use flatland_core::{Weights, flight_times, simulate};
use flatland_proto as pb;

use crate::Failure;
use crate::plan::{
    ErrorBody, ErrorReply, JsonRequest, PlanArgs, PlanReport, bats_of, flags_request, print_table,
};
use crate::zargs::Role;

/// A JSON request as a wire request.
pub fn wire_request(
    j: &JsonRequest,
    request_id: u64,
) -> Result<pb::PlanRequest, (&'static str, String)> {
    let bats = bats_of(&j.kind).map_err(|m| ("BAD_REQUEST", m))?;
    let p = j.params;
    let l = j.limits;
    Ok(pb::PlanRequest {
        request_id,
        stream_id: j.stream.clone().unwrap_or_default(),
        bats: bats as u32,
        method: match j.method {
            Method::Fast => pb::Method::Fast,
            Method::Paper => pb::Method::Paper,
        } as i32,
        state: Some(pb::state_to_wire(&flatland_core::DiskState::from_array(
            j.state,
        ))),
        state_stamp: 0.0,
        goal: Some(pb::state_to_wire(&flatland_core::DiskState::from_array(
            j.goal,
        ))),
        weights: j.weights.map(|w| w.to_vec()).unwrap_or_default(),
        deadline_us: j.budget_us.unwrap_or(0),
        params: Some(pb::ModelParams {
            gravity: Some(p.gravity),
            radius: Some(p.radius),
            gyration_sq: p.gyration_sq,
            batter_offset: Some(p.batter_offset),
            restitution: Some(p.restitution),
            friction: Some(p.friction),
        }),
        limits: Some(pb::limits_to_wire(&l)),
        max_evaluations: j.max_evaluations.unwrap_or(0),
        ..Default::default()
    })
}

/// The local report of a wire plan for a request from `state`: the controls
/// are simulated here with the parameters the planner used, so the bats and
/// violations are reported exactly as `--local` reports them.
pub fn report(
    plan: &pb::Plan,
    state: &[f64; 6],
    id: Option<serde_json::Value>,
) -> Result<PlanReport, String> {
    let params = pb::params_spec(plan.params.as_ref())
        .validate()
        .map_err(|e| e.to_string())?;
    let limits = pb::limits_spec(plan.limits.as_ref())
        .validate()
        .map_err(|e| e.to_string())?;
    let (impacts, final_state) = match simulate(
        &params,
        &flatland_core::DiskState::from_array(*state),
        &plan.controls,
    ) {
        Ok(t) => (t.impacts, t.final_state),
        Err(e) => return Err(format!("the planner's controls do not simulate: {e}")),
    };
    let violations = limits.violations(flight_times(&plan.controls), &impacts, &params);
    let weights = <[f64; 6]>::try_from(plan.weights.as_slice())
        .ok()
        .and_then(|w| Weights::new(w).ok())
        .unwrap_or(Weights::ONE_BAT);
    let core = Plan {
        controls: plan.controls.clone(),
        objective: plan.objective,
        exact: plan.exact,
        feasible: plan.feasible,
        violations,
        impacts,
        final_state: plan
            .final_state
            .as_ref()
            .map(pb::state_from_wire)
            .unwrap_or(final_state),
        evaluations: plan.evaluations,
        iterations: plan.iterations,
        termination: termination_of(plan.termination),
        warm: warm_of(plan.warm),
        method: if plan.method == pb::Method::Paper as i32 {
            Method::Paper
        } else {
            Method::Fast
        },
        weights,
    };
    let mut r = PlanReport::new(&core, plan.solve_us, id);
    r.planner_id = Some(plan.planner_id.clone());
    Ok(r)
}

/// A wire termination as the core's.
pub fn termination_of(t: i32) -> Termination {
    match pb::Termination::try_from(t) {
        Ok(pb::Termination::Exact) => Termination::Exact,
        Ok(pb::Termination::MaxIterations) => Termination::MaxIterations,
        Ok(pb::Termination::Budget) => Termination::Budget,
        Ok(pb::Termination::Deadline) => Termination::Stopped,
        _ => Termination::Converged,
    }
}

/// A wire warm outcome as the core's.
pub fn warm_of(w: i32) -> WarmOutcome {
    match pb::WarmOutcome::try_from(w) {
        Ok(pb::WarmOutcome::Hit) => WarmOutcome::Hit,
        Ok(pb::WarmOutcome::Miss) => WarmOutcome::MissFellBackCold,
        _ => WarmOutcome::Cold,
    }
}

/// The wire code's name, as `--jsonl` replies spell it.
pub fn code_name(e: &ClientError) -> &'static str {
    match e {
        ClientError::Rejected { code, .. } => code.as_str_name(),
        ClientError::Timeout => "TIMEOUT",
        ClientError::NoPlanner(_) => "NO_PLANNER",
        ClientError::Denied(_) => "DENIED",
        ClientError::Decode(_) => "BAD_REPLY",
        ClientError::Zenoh(_) => "ZENOH",
        _ => "INTERNAL",
    }
}

/// Run remote `flatland plan`.
pub fn run_plan(a: &PlanArgs) -> Result<(), Failure> {
    let zc = a
        .zenoh
        .to_config(Role::Connect)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        return Err(Failure::Input("--timeout must be > 0 s".into()));
    }
    let timeout = Duration::from_secs_f64(a.timeout);
    let single = if a.jsonl {
        None
    } else if a.hopper.is_hopper()? {
        let h = crate::plan::hop_flags(a)?;
        h.to_request().map_err(|(_, m)| Failure::Input(m))?;
        Some(Line::Hopper(h))
    } else {
        let j = flags_request(a).map_err(Failure::Input)?;
        // Refuse what the planner would refuse, without a round trip.
        crate::plan::to_request(&j).map_err(|(_, m)| Failure::Input(m))?;
        Some(Line::Disk(j))
    };
    let json = a.json;
    let rt = crate::runtime()?;
    rt.block_on(async move {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        let planner = Planner::connect(session.clone(), ClientConfig::default());
        let result = match single {
            Some(j) => one(&planner, &j, timeout, json).await,
            None => lines(&planner, timeout).await,
        };
        let _ = session.close().await;
        result
    })
}

/// A request for either system.
enum Line {
    Disk(JsonRequest),
    Hopper(crate::hop::HopJson),
}

async fn one(planner: &Planner, j: &Line, timeout: Duration, json: bool) -> Result<(), Failure> {
    let req = match j {
        Line::Disk(j) => wire_request(j, 1),
        Line::Hopper(h) => h.wire(1),
    }
    .map_err(|(_, m)| Failure::Input(m))?;
    let plan = planner.plan(&req, timeout).await.map_err(|e| match e {
        ClientError::Rejected { .. } => Failure::Input(e.to_string()),
        other => Failure::Other(other.into()),
    })?;
    let bad = |e: String| Failure::Other(anyhow::anyhow!(e));
    match j {
        Line::Disk(j) => {
            let r = report(&plan, &j.state, None).map_err(bad)?;
            if json {
                crate::print_json(&r)
            } else {
                print_table(&r);
                Ok(())
            }
        }
        Line::Hopper(h) => {
            let r = crate::hop::HopReport::from_wire(&plan, &h.state, None).map_err(bad)?;
            if json {
                crate::print_json(&r)
            } else {
                crate::hop::print_table(&r);
                Ok(())
            }
        }
    }
}

async fn lines(planner: &Planner, timeout: Duration) -> Result<(), Failure> {
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for (n, line) in stdin.lock().lines().enumerate() {
        let line = line.map_err(|e| Failure::Other(e.into()))?;
        if line.trim().is_empty() {
            continue;
        }
        let err = |id, code, message| {
            serde_json::to_string(&ErrorReply {
                id,
                error: ErrorBody { code, message },
            })
        };
        let reply = match crate::plan::parse_line(&line) {
            Err(m) => err(None, "BAD_REQUEST", m),
            Ok(Some(h)) => match h.wire(n as u64 + 1) {
                Err((code, m)) => err(h.id, code, m),
                Ok(req) => match planner.plan(&req, timeout).await {
                    Ok(p) => match crate::hop::HopReport::from_wire(&p, &h.state, h.id.clone()) {
                        Ok(r) => serde_json::to_string(&r),
                        Err(m) => err(h.id, "BAD_REPLY", m),
                    },
                    Err(e) => err(h.id, code_name(&e), e.to_string()),
                },
            },
            Ok(None) => match serde_json::from_str::<JsonRequest>(&line)
                .map_err(|e| format!("malformed request: {e}"))
                .and_then(crate::plan::check_disk_system)
            {
                Err(m) => err(None, "BAD_REQUEST", m),
                Ok(j) => match wire_request(&j, n as u64 + 1) {
                    Err((code, m)) => err(j.id, code, m),
                    Ok(req) => match planner.plan(&req, timeout).await {
                        Ok(p) => match report(&p, &j.state, j.id.clone()) {
                            Ok(r) => serde_json::to_string(&r),
                            Err(m) => err(j.id, "BAD_REPLY", m),
                        },
                        Err(e) => err(j.id, code_name(&e), e.to_string()),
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
