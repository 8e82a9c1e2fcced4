//! `flatland simulate`: the forward model on one state and control vector.

use clap::Args;
use flatland_core::{Impact, Violation, flight_times, simulate};
use serde::Serialize;

use crate::Failure;
use crate::args::{self, LimitArgs, ModelArgs};

/// Run the batting model forward from a state under given controls.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Initial disk state x,y,phi,xd,yd,phid (cm, rad, cm/s, rad/s).
    #[arg(long, allow_hyphen_values = true)]
    pub state: String,
    /// Controls t1,w1,t2[,w2,t3,...]: flight time since the previous event
    /// (s) and batter velocity at each bat (rad/s), then the final flight.
    #[arg(long, allow_hyphen_values = true)]
    pub controls: String,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub limits: LimitArgs,
    #[command(flatten)]
    pub hopper: crate::hop::HopperArgs,
}

/// One bat as printed.
#[derive(Debug, Serialize)]
pub struct BatReport {
    /// Impact time since t = 0, s.
    pub time: f64,
    /// Batter angle, rad.
    pub theta: f64,
    /// Batter velocity, rad/s.
    pub theta_dot: f64,
    /// Contact mode at separation.
    pub mode: &'static str,
    /// Contact point along the batter from the pivot, cm.
    pub reach: f64,
    /// Impulse (P_x, P_y) in the contact frame, cm/s (unit mass).
    pub impulse: [f64; 2],
    /// State just before the bat.
    pub pre: [f64; 6],
    /// State just after the bat.
    pub post: [f64; 6],
}

impl From<&Impact> for BatReport {
    fn from(i: &Impact) -> Self {
        Self {
            time: i.time,
            theta: i.theta(),
            theta_dot: i.theta_dot,
            mode: i.mode.as_str(),
            reach: i.pose.reach,
            impulse: i.impulse,
            pre: i.pre.to_array(),
            post: i.post.to_array(),
        }
    }
}

/// The whole `--json` object.
#[derive(Debug, Serialize)]
pub struct SimulateReport {
    /// Each bat.
    pub bats: Vec<BatReport>,
    /// State after the final flight.
    pub final_state: [f64; 6],
    /// Sum of the flight times, s.
    pub duration: f64,
    /// No limit broken.
    pub feasible: bool,
    /// Each limit broken.
    pub violations: Vec<Violation>,
    /// The model parameters used.
    pub params: flatland_core::ParamsSpec,
}

/// Run `flatland simulate`.
pub fn run(a: &SimulateArgs) -> Result<(), Failure> {
    if a.hopper.is_hopper()? {
        return crate::hop::simulate(
            &a.hopper,
            &a.model,
            &a.limits,
            &a.state,
            &a.controls,
            a.json,
        );
    }
    let z0 = args::state(&a.state, "--state").map_err(Failure::input)?;
    let u = args::numbers(&a.controls, "--controls").map_err(Failure::input)?;
    let params = a.model.spec().validate().map_err(Failure::input)?;
    let limits = a.limits.spec().validate().map_err(Failure::input)?;
    let traj = simulate(&params, &z0, &u).map_err(Failure::input)?;
    let violations = limits.violations(flight_times(&u), &traj.impacts, &params);
    let report = SimulateReport {
        bats: traj.impacts.iter().map(BatReport::from).collect(),
        final_state: traj.final_state.to_array(),
        duration: traj.duration,
        feasible: violations.is_empty(),
        violations,
        params: params.spec(),
    };
    if a.json {
        crate::print_json(&report)
    } else {
        print_table(&report);
        Ok(())
    }
}

fn row(z: &[f64; 6]) -> String {
    z.iter()
        .map(|v| format!("{v:>10.4}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_table(r: &SimulateReport) {
    println!(
        "{:>3} {:>8} {:>9} {:>9} {:>13} {:>7}  post-impact state (x y phi xd yd phid)",
        "bat", "time s", "theta", "thetad", "mode", "reach"
    );
    for (i, b) in r.bats.iter().enumerate() {
        println!(
            "{:>3} {:>8.4} {:>9.5} {:>9.5} {:>13} {:>7.2}  {}",
            i + 1,
            b.time,
            b.theta,
            b.theta_dot,
            b.mode,
            b.reach,
            row(&b.post)
        );
    }
    println!(
        "final state after {:.4} s: {}",
        r.duration,
        row(&r.final_state)
    );
    if r.feasible {
        println!("feasible: every limit holds");
    } else {
        println!("NOT feasible:");
        for v in &r.violations {
            println!("  {v}");
        }
    }
}
