//! One-bat juggling in closed loop within the model (sections 4.5, 5.2):
//! plan a one-bat to an apex point, execute it in the model, replan at the
//! next apex. Also Figure 8's domain-of-attraction experiment.

use serde::Serialize;

use super::{Method, PlanRequest, PlannerOptions, WarmOutcome, WarmStart, plan};
use crate::limits::{Limits, Violation};
use crate::model::{Controls, flight, forward};
use crate::params::Params;
use crate::state::DiskState;

/// How to juggle.
#[derive(Debug, Clone, PartialEq)]
pub struct JuggleOptions {
    /// Number of bats to make.
    pub bats: usize,
    /// Planning method.
    pub method: Method,
    /// The apex point (x, y), cm.
    pub apex: [f64; 2],
    /// Converged: apex within this distance of the point, cm.
    pub position_tolerance: f64,
    /// Converged: horizontal speed at the apex below this, cm/s (the
    /// vertical speed is zero at an apex by definition).
    pub velocity_tolerance: f64,
    /// Seed each apex's plan from the previous bat's controls. Off by
    /// default: as in section 4.5, a new plan after a bat is a full (cold)
    /// search; warm starts are for replanning within one flight, where the
    /// state moves little. From far away the previous bat's controls are a
    /// poor seed whose local minimum may be accepted.
    pub warm: bool,
    /// Model parameters.
    pub params: Params,
    /// Feasible region.
    pub limits: Limits,
    /// Planner sizes.
    pub planner: PlannerOptions,
}

impl Default for JuggleOptions {
    fn default() -> Self {
        Self {
            bats: 20,
            method: Method::Fast,
            apex: [35.0, 35.0],
            position_tolerance: 0.1,
            velocity_tolerance: 0.2,
            warm: false,
            params: Params::paper(),
            limits: Limits::default(),
            planner: PlannerOptions::default(),
        }
    }
}

/// The disk at one apex, after a bat.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApexRecord {
    /// The bat that led here, from 1.
    pub bat: usize,
    /// Time of the apex since the start, s.
    pub time: f64,
    /// The state at the apex.
    pub state: [f64; 6],
    /// Distance from the apex point, cm.
    pub position_error: f64,
    /// |xd| at the apex, cm/s.
    pub velocity_error: f64,
    /// The bat's controls (t1, w1, t2).
    pub controls: [f64; 3],
    /// Batter angle at the bat, rad.
    pub theta: f64,
    /// The plan's objective.
    pub objective: f64,
    /// How the plan's warm start went.
    pub warm: WarmOutcome,
    /// Model evaluations the plan spent.
    pub evaluations: u64,
}

/// Why a juggle ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "stop", rename_all = "snake_case")]
pub enum JuggleStop {
    /// All bats were made.
    Completed,
    /// The planner refused (for example no feasible bat exists).
    PlanFailed {
        /// The planner's message.
        reason: String,
    },
    /// The best plan breaks a limit (the paper's method can return one).
    Infeasible {
        /// What it breaks.
        violations: Vec<Violation>,
    },
    /// After the bat the disk is not rising, so it has no next apex.
    NoApex,
}

/// The whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JuggleReport {
    /// Each apex in order.
    pub apexes: Vec<ApexRecord>,
    /// Why it ended.
    pub stop: JuggleStop,
    /// The first bat from which every later apex is within tolerance.
    pub converged_at: Option<usize>,
}

/// Juggle from `z0` (an apex: the disk dropped or at the top of its flight).
///
/// ```
/// use flatland_core::{plan::{juggle, JuggleOptions}, DiskState};
/// let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
/// let r = juggle(&z0, &JuggleOptions { bats: 3, ..Default::default() });
/// assert_eq!(r.apexes.len(), 3);
/// ```
pub fn juggle(z0: &DiskState, o: &JuggleOptions) -> JuggleReport {
    let goal = DiskState {
        x: o.apex[0],
        y: o.apex[1],
        ..DiskState::default()
    };
    let mut z = *z0;
    let mut now = 0.0;
    let mut apexes = Vec::with_capacity(o.bats);
    let mut warm: Option<WarmStart> = None;
    let mut stop = JuggleStop::Completed;
    for k in 1..=o.bats {
        let mut req = PlanRequest::new(z, goal, 1);
        req.method = o.method;
        req.params = o.params;
        req.limits = o.limits;
        req.options = o.planner;
        req.warm = if o.warm { warm.take() } else { None };
        let p = match plan(&req) {
            Ok(p) => p,
            Err(e) => {
                stop = JuggleStop::PlanFailed {
                    reason: e.to_string(),
                };
                break;
            }
        };
        if !p.feasible {
            stop = JuggleStop::Infeasible {
                violations: p.violations,
            };
            break;
        }
        let (t1, w1) = (p.controls[0], p.controls[1]);
        // Execute the bat in the model, then fly to the true apex.
        let u = Controls::<f64, 1> {
            bats: [(t1, w1)],
            final_flight: 1.0,
        };
        let Ok(out) = forward(&o.params, &z, &u) else {
            stop = JuggleStop::PlanFailed {
                reason: "planned bat cannot be executed".into(),
            };
            break;
        };
        let post = out.impacts[0].post;
        if !(post.yd > 0.0) {
            stop = JuggleStop::NoApex;
            break;
        }
        let t_apex = post.yd / -o.params.gravity();
        z = flight(&o.params, &post, t_apex);
        z.yd = 0.0;
        now += t1 + t_apex;
        apexes.push(ApexRecord {
            bat: k,
            time: now,
            state: z.to_array(),
            position_error: (z.x - o.apex[0]).hypot(z.y - o.apex[1]),
            velocity_error: z.xd.abs(),
            controls: [t1, w1, p.controls[2]],
            theta: out.impacts[0].theta(),
            objective: p.objective,
            warm: p.warm,
            evaluations: p.evaluations,
        });
        warm = Some(WarmStart::from_plan(&p, 0.0));
    }
    let within = |a: &ApexRecord| {
        a.position_error <= o.position_tolerance && a.velocity_error <= o.velocity_tolerance
    };
    let converged_at = if matches!(stop, JuggleStop::Completed) {
        let settled = apexes.iter().rev().take_while(|a| within(a)).count();
        (settled > 0).then(|| apexes.len() - settled + 1)
    } else {
        None
    };
    JuggleReport {
        apexes,
        stop,
        converged_at,
    }
}

/// One point of the domain-of-attraction map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DoaPoint {
    /// Drop position x, cm.
    pub x: f64,
    /// Drop position y, cm.
    pub y: f64,
    /// The bat from which the juggle stays within tolerance, if it does.
    pub converged_at: Option<usize>,
    /// Why not, when it does not.
    pub reason: Option<String>,
    /// The last apex's distance from the apex point, cm.
    pub final_error: Option<f64>,
}

/// Figure 8: drop the disk from rest at each grid point and juggle it with
/// `o.bats` one-bat plans toward the apex point.
pub fn doa(xs: &[f64], ys: &[f64], o: &JuggleOptions) -> Vec<DoaPoint> {
    let mut out = Vec::with_capacity(xs.len() * ys.len());
    for &y in ys {
        for &x in xs {
            let z0 = DiskState {
                x,
                y,
                ..DiskState::default()
            };
            let r = juggle(&z0, o);
            let reason = match (&r.stop, r.converged_at) {
                (_, Some(_)) => None,
                (JuggleStop::Completed, None) => Some(format!(
                    "not within tolerance after {} bats",
                    r.apexes.len()
                )),
                (JuggleStop::PlanFailed { reason }, _) => Some(reason.clone()),
                (JuggleStop::Infeasible { violations }, _) => Some(format!(
                    "minimiser infeasible: {}",
                    violations
                        .iter()
                        .map(|v| v.to_string())
                        .collect::<Vec<_>>()
                        .join("; ")
                )),
                (JuggleStop::NoApex, _) => Some("disk not rising after the bat".into()),
            };
            out.push(DoaPoint {
                x,
                y,
                converged_at: r.converged_at,
                reason,
                final_error: r.apexes.last().map(|a| a.position_error),
            });
        }
    }
    out
}
