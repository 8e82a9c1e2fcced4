//! A rally between two batters in the model (DESIGN.md, "Two batters on
//! one table"): the batter that owns the disk ([`crate::table::owner`])
//! plans a one-bat pass in its own frame whose next apex is at the other
//! batter's reception point, the pass is flown in the model, and the other
//! batter, now the owner, plans the pass back. The pure core of the rally
//! that rigs play over the service; it says what the geometry and the
//! limits allow before any rig is involved.
//!
//! Decided here (the paper is silent):
//! - Two touches. A pass arrives with the horizontal speed that carried
//!   it; a bat straight back from it needs the batter past its angle
//!   limit (|theta| <= 0.6 rad) for every spacing and reception point we
//!   tried. So the receiver first receives (a one-bat juggle to its own
//!   reception point, as many as it takes to settle there: within
//!   `settle`), then passes from rest at that apex.
//! - The reception point is in the batter's own frame, default (55, 35)
//!   cm. Measured in this model (the unit tests and `RallyOptions`
//!   variations): 120 cm apart with (45, 35), 20 passes of 20, each apex
//!   within 0.01 cm; 150 cm apart with (55, 35), 17 passes before a
//!   receive failed to settle within the bat budget; with the paper's
//!   juggle point (35, 35) at either spacing the first receive is refused
//!   (the angle limit).

use serde::Serialize;

use super::{PlanRequest, PlannerOptions, plan};
use crate::limits::Limits;
use crate::model::{Controls, flight, forward};
use crate::objective::Weights;
use crate::params::Params;
use crate::state::DiskState;
use crate::table::{TablePose, owner};

/// How to rally.
#[derive(Debug, Clone, PartialEq)]
pub struct RallyOptions {
    /// Passes to make.
    pub passes: usize,
    /// The two batters.
    pub poses: [TablePose; 2],
    /// Each batter's reception point in its own frame, cm.
    pub reception: [[f64; 2]; 2],
    /// Model parameters.
    pub params: Params,
    /// Feasible region (each batter's, in its own frame).
    pub limits: Limits,
    /// A disk at an apex within this distance (cm) of the owner's
    /// reception point and under this horizontal speed (cm/s) is passed;
    /// otherwise it is received first (juggled to the reception point).
    pub settle: [f64; 2],
    /// Planner sizes.
    pub planner: PlannerOptions,
}

/// The default batters: the paper's at the origin, the second 150 cm
/// along x facing it.
pub const DEFAULT_POSES: [TablePose; 2] = [
    TablePose::ORIGIN,
    TablePose {
        x: 150.0,
        y: 0.0,
        facing: -1.0,
    },
];

/// The default reception point, each batter's own frame, cm.
pub const DEFAULT_RECEPTION: [f64; 2] = [55.0, 35.0];

impl Default for RallyOptions {
    fn default() -> Self {
        Self {
            passes: 20,
            poses: DEFAULT_POSES,
            reception: [DEFAULT_RECEPTION; 2],
            settle: [1.0, 2.0],
            params: Params::paper(),
            limits: Limits::default(),
            planner: PlannerOptions::default(),
        }
    }
}

impl RallyOptions {
    /// The most bats a rally of `passes` passes may take (a receive and a
    /// pass each, and three receives to settle a poor arrival).
    pub fn max_bats(&self) -> usize {
        4 * self.passes + 4
    }

    /// Batter `i`'s reception point on the table.
    pub fn reception_on_table(&self, i: usize) -> (f64, f64) {
        let [x, y] = self.reception[i];
        self.poses[i].point_to_table((x, y))
    }
}

/// One pass, as flown in the model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassRecord {
    /// From 1.
    pub pass: usize,
    /// The batter that passed (0 or 1).
    pub from: usize,
    /// The batter it went to.
    pub to: usize,
    /// Time of the apex after it, s from the start.
    pub time: f64,
    /// That apex on the table, cm.
    pub apex: [f64; 2],
    /// Its distance from the receiver's reception point, cm.
    pub error: f64,
    /// The bat's batter velocity, rad/s.
    pub theta_dot: f64,
    /// The plan's objective.
    pub objective: f64,
}

/// Why a rally ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "stop", rename_all = "snake_case")]
pub enum RallyStop {
    /// Every pass made.
    Completed,
    /// No feasible pass from a batter's state.
    NoPass {
        /// The batter.
        from: usize,
        /// Why.
        reason: String,
    },
    /// The pass's flight belongs to the passer again (it fell short).
    Short {
        /// The batter.
        from: usize,
    },
}

/// A rally's passes and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RallyReport {
    /// Each pass in order.
    pub passes: Vec<PassRecord>,
    /// Bats made (receives and passes).
    pub bats: usize,
    /// Why it ended.
    pub stop: RallyStop,
}

fn no_pass(passes: Vec<PassRecord>, bats: usize, from: usize, reason: String) -> RallyReport {
    RallyReport {
        passes,
        bats,
        stop: RallyStop::NoPass { from, reason },
    }
}

/// Rally from `z0`, a table state (an apex or a falling disk) that the
/// first owner can bat.
///
/// ```
/// use flatland_core::plan::{rally, RallyOptions};
/// use flatland_core::DiskState;
/// let r = rally(&DiskState::from_array([55.0, 35.0, 0.0, 0.0, 0.0, 0.0]), &RallyOptions { passes: 2, ..Default::default() });
/// assert_eq!(r.passes.len(), 2);
/// ```
pub fn rally(z0: &DiskState, o: &RallyOptions) -> RallyReport {
    let g = o.params.gravity();
    let mut z = *z0;
    let mut now = 0.0;
    let mut passes = Vec::with_capacity(o.passes);
    let mut bats = 0;
    while passes.len() < o.passes {
        let from = owner(&o.params, &z, &o.poses[0], &o.poses[1]);
        let pose = o.poses[from];
        let here = o.reception_on_table(from);
        // Two touches: a disk that came in fast is first received (a
        // juggle to this batter's own reception point), then passed from
        // rest there. A pass straight back from a fast arrival needs the
        // batter past its angle limit.
        let settled =
            (z.x - here.0).hypot(z.y - here.1) <= o.settle[0] && z.xd.abs() <= o.settle[1];
        let (to, weights) = if settled {
            (1 - from, Weights::PASS)
        } else {
            (from, Weights::ONE_BAT)
        };
        bats += 1;
        if bats > o.max_bats() {
            return no_pass(
                passes,
                bats,
                from,
                "never settled at its reception point".into(),
            );
        }
        let target = pose.point_to_batter(o.reception_on_table(to));
        let goal = DiskState {
            x: target.0,
            y: target.1,
            ..DiskState::default()
        };
        let mut req = PlanRequest::new(pose.to_batter(&z), goal, 1);
        req.weights = Some(weights);
        req.params = o.params;
        req.limits = o.limits;
        req.options = o.planner;
        let p = match plan(&req) {
            Ok(p) if p.feasible => p,
            Ok(p) => {
                return no_pass(
                    passes,
                    bats,
                    from,
                    format!("infeasible: {:?}", p.violations),
                );
            }
            Err(e) => {
                return no_pass(passes, bats, from, e.to_string());
            }
        };
        let (t1, w1) = (p.controls[0], p.controls[1]);
        let u = Controls::<f64, 1> {
            bats: [(t1, w1)],
            final_flight: 1.0,
        };
        let Ok(out) = forward(&o.params, &req.state, &u) else {
            return no_pass(
                passes,
                bats,
                from,
                "the planned bat cannot be executed".into(),
            );
        };
        let post = pose.to_table(&out.impacts[0].post);
        if !(post.yd > 0.0) || owner(&o.params, &post, &o.poses[0], &o.poses[1]) != to {
            return RallyReport {
                passes,
                bats,
                stop: RallyStop::Short { from },
            };
        }
        let t_apex = post.yd / -g;
        z = flight(&o.params, &post, t_apex);
        z.yd = 0.0;
        now += t1 + t_apex;
        if to != from {
            let (rx, ry) = o.reception_on_table(to);
            passes.push(PassRecord {
                pass: passes.len() + 1,
                from,
                to,
                time: now,
                apex: [z.x, z.y],
                error: (z.x - rx).hypot(z.y - ry),
                theta_dot: w1,
                objective: p.objective,
            });
        }
    }
    RallyReport {
        passes,
        bats,
        stop: RallyStop::Completed,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn twenty_passes_at_120_cm_alternate_and_land_at_each_reception_point() {
        let o = RallyOptions {
            poses: [TablePose::ORIGIN, TablePose::new(120.0, 0.0, -1.0).unwrap()],
            reception: [[45.0, 35.0]; 2],
            ..RallyOptions::default()
        };
        let r = rally(&DiskState::from_array([45.0, 35.0, 0.0, 0.0, 0.0, 0.0]), &o);
        assert_eq!(r.stop, RallyStop::Completed, "{:?}", r.passes.last());
        assert_eq!(r.passes.len(), 20);
        assert!(
            r.bats > 20,
            "fast arrivals are received before they are passed"
        );
        for (k, p) in r.passes.iter().enumerate() {
            assert_eq!((p.from, p.to), (k % 2, 1 - k % 2), "passes alternate");
            assert!(p.error < 0.01, "pass {}: {} cm", p.pass, p.error);
            assert!(p.theta_dot.abs() <= 3.0);
        }
    }

    #[test]
    fn a_pass_back_from_a_fast_arrival_at_the_papers_juggle_point_is_refused() {
        // 150 cm apart, reception at the paper's juggle point (35, 35): the
        // first pass (from rest) flies; receiving it needs the batter past
        // its angle limit, and the rally stops there, nothing flown.
        let o = RallyOptions {
            reception: [[35.0, 35.0]; 2],
            passes: 2,
            ..RallyOptions::default()
        };
        let r = rally(&DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]), &o);
        assert_eq!(r.passes.len(), 1);
        assert!(
            matches!(&r.stop, RallyStop::NoPass { from: 1, reason } if reason.contains("theta")),
            "{:?}",
            r.stop
        );
    }
}
