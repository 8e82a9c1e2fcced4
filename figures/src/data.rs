//! The data behind each figure, from our model and planners. Pure: the
//! drawing module only draws what these return, and tests check these.

use flatland_core::plan::{
    DoaPoint, JuggleOptions, JuggleReport, Method, PlanError, PlanRequest, doa, juggle, plan,
};
use flatland_core::{
    DiskState, Params, Trajectory, Weights, forward, objective, simulate, state_at,
};
use serde::Serialize;

/// Section 3.1's initial state, as printed: z0 = (40, 40, 0, 0.5, 20, 10).
/// Section 5.3's three-bat starts from xd = 5.0 instead; the paper does not
/// say whether 0.5 is a typo, so the contour figures use 3.1's value as
/// printed and the three-bat figures 5.3's.
pub const CONTOUR_START: [f64; 6] = [40.0, 40.0, 0.0, 0.5, 20.0, 10.0];
/// The goal of sections 3.1 and 5: (35, 35, 0, 0, 0, 2) (3.1 prints five
/// numbers; 5.1 gives the sixth).
pub const GOAL: [f64; 6] = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];
/// Figures 9 to 11's initial state.
pub const THREE_BAT_START: [f64; 6] = [40.0, 40.0, 0.0, 5.0, 20.0, 10.0];
/// Figure 7's drop.
pub const JUGGLE_START: [f64; 6] = [15.0, 60.0, 0.0, 0.0, 0.0, 0.0];
/// The batter velocity fixed in Figures 5 and 6, rad/s.
pub const CONTOUR_THETA_DOT: f64 = 0.5;

/// g over a (t1, t2) grid.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectiveMap {
    /// Weights used.
    pub weights: [f64; 6],
    /// t1 values, s.
    pub t1: Vec<f64>,
    /// t2 values, s.
    pub t2: Vec<f64>,
    /// g[i][j] at (t1[i], t2[j]); NaN where the model has no impact (the
    /// disk not approaching the batter, or inside it).
    pub g: Vec<Vec<f64>>,
    /// The minimum: (t1, t2, g), refined below the grid spacing.
    pub min: (f64, f64, f64),
}

/// g for a one-bat (t1, thetad, t2), NaN when the model refuses.
pub fn one_bat_objective(weights: &Weights, z0: &DiskState, u: [f64; 3]) -> f64 {
    let params = Params::paper();
    let goal = DiskState::from_array(GOAL);
    let c = flatland_core::Controls {
        bats: [(u[0], u[1])],
        final_flight: u[2],
    };
    match forward::<f64, 1>(&params, z0, &c) {
        Ok(f) => objective(weights, params.gyration_sq(), &f.final_state, &goal),
        Err(_) => f64::NAN,
    }
}

/// Figures 5 and 6: g over t1, t2 in [0.2, 2.0] s at thetad = 0.5 rad/s,
/// `n` points a side.
pub fn objective_map(weights: Weights, n: usize) -> ObjectiveMap {
    let n = n.max(2);
    let (lo, hi) = (0.2, 2.0);
    let axis: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let z0 = DiskState::from_array(CONTOUR_START);
    let g: Vec<Vec<f64>> = axis
        .iter()
        .map(|&t1| {
            axis.iter()
                .map(|&t2| one_bat_objective(&weights, &z0, [t1, CONTOUR_THETA_DOT, t2]))
                .collect()
        })
        .collect();
    // Grid minimum, then zoom in around it.
    let mut best = (axis[0], axis[0], f64::INFINITY);
    for (i, row) in g.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            if *v < best.2 {
                best = (axis[i], axis[j], *v);
            }
        }
    }
    let mut step = (hi - lo) / (n - 1) as f64;
    for _ in 0..30 {
        let (c1, c2) = (best.0, best.1);
        for di in -4..=4 {
            for dj in -4..=4 {
                let (a, b) = (c1 + step * di as f64 / 4.0, c2 + step * dj as f64 / 4.0);
                if a < lo || b < lo {
                    continue;
                }
                let v = one_bat_objective(&weights, &z0, [a, CONTOUR_THETA_DOT, b]);
                if v < best.2 {
                    best = (a, b, v);
                }
            }
        }
        step *= 0.5;
    }
    ObjectiveMap {
        weights: weights.get(),
        t1: axis.clone(),
        t2: axis,
        g,
        min: best,
    }
}

/// A sampled path: times and states, and the impacts.
#[derive(Debug, Clone, Serialize)]
pub struct Path {
    /// Sample times, s.
    pub t: Vec<f64>,
    /// States at those times.
    pub z: Vec<DiskState>,
    /// (time s, theta rad, contact point distance cm) of each bat.
    pub bats: Vec<(f64, f64, f64)>,
}

fn sample(params: &Params, z0: &DiskState, traj: &Trajectory, t0: f64, dt: f64, out: &mut Path) {
    let n = (traj.duration / dt).ceil() as usize;
    for k in 0..=n {
        let t = (k as f64 * dt).min(traj.duration);
        out.t.push(t0 + t);
        out.z.push(state_at(params, z0, traj, t));
    }
    for imp in &traj.impacts {
        out.bats.push((t0 + imp.time, imp.theta(), imp.pose.reach));
    }
}

/// Figure 7: the model juggle from (15, 60) at rest, 20 bats, the fast
/// planner; the report and the disk's path.
pub fn juggle_figure(bats: usize) -> (JuggleReport, Path) {
    let o = JuggleOptions {
        bats,
        ..JuggleOptions::default()
    };
    let report = juggle(&DiskState::from_array(JUGGLE_START), &o);
    let params = Params::paper();
    let mut path = Path {
        t: vec![],
        z: vec![],
        bats: vec![],
    };
    // From each apex: flight t1, the bat, and the true flight to the next
    // apex (the juggle replans there, not after the planned t2).
    let mut z = DiskState::from_array(JUGGLE_START);
    let mut t0 = 0.0;
    for a in &report.apexes {
        let up = a.time - t0 - a.controls[0];
        if let Ok(traj) = simulate(&params, &z, &[a.controls[0], a.controls[1], up]) {
            sample(&params, &z, &traj, t0, 0.01, &mut path);
        }
        t0 = a.time;
        z = DiskState::from_array(a.state);
    }
    (report, path)
}

/// Figure 8 for one method: the map over the paper's 5 cm grid.
pub fn doa_figure(method: Method, bats: usize) -> Vec<DoaPoint> {
    let xs: Vec<f64> = (1..=13).map(|i| 5.0 * i as f64).collect();
    let ys: Vec<f64> = (2..=13).map(|i| 5.0 * i as f64).collect();
    let o = JuggleOptions {
        bats,
        method,
        ..JuggleOptions::default()
    };
    doa(&xs, &ys, &o)
}

/// The paper's three-bat controls, as printed under Figure 11 (rounded).
pub const PAPER_THREE_BAT: [f64; 7] = [1.19, 0.70, 2.52, -0.27, 1.28, 0.51, 0.87];

/// Figures 9 to 11: the three-bat from (40, 40, 0, 5, 20, 10) to the goal.
/// Our planner finds several exact three-bats; to compare with the paper's
/// figures this takes the one next to the paper's printed (rounded)
/// controls: our local search started there (a warm start) recovers the
/// paper's table. The plan and its path.
pub fn three_bat_figure() -> Result<(flatland_core::plan::Plan, Path), PlanError> {
    let z0 = DiskState::from_array(THREE_BAT_START);
    let goal = DiskState::from_array(GOAL);
    let mut req = PlanRequest::new(z0, goal, 3);
    req.warm = Some(flatland_core::plan::WarmStart {
        events: Vec::new(),
        controls: PAPER_THREE_BAT.to_vec(),
        elapsed: 0.0,
        objective: 1.0,
        final_phi: None,
        state: None,
    });
    let p = plan(&req)?;
    let params = Params::paper();
    let mut path = Path {
        t: vec![],
        z: vec![],
        bats: vec![],
    };
    if let Ok(traj) = simulate(&params, &z0, &p.controls) {
        sample(&params, &z0, &traj, 0.0, 0.005, &mut path);
    }
    Ok((p, path))
}
