//! One request type and one plan type for every system, so that the
//! service, the cache and the CLI are written once. A system is its model,
//! limits and seeds (the disk: `problem` and `seeds`; the hopper: `hop`);
//! the optimiser, the warm start and the multi-start driver (`search`,
//! `lm`) know no system. Dispatch on the system happens here, once per
//! request, never in an inner loop.

use super::hop::{HopPlan, HopRequest, plan_hops_warm_hit, plan_hops_with};
use super::{Plan, PlanError, PlanRequest, Pool, WarmOutcome, WarmStart, plan_warm_hit, plan_with};

/// A request for any system.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SystemRequest {
    /// The disk batted by the 1JAG batter.
    Disk(PlanRequest),
    /// The bow-leg hopper.
    Hopper(HopRequest),
}

/// A plan for any system.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SystemPlan {
    /// A disk plan.
    Disk(Plan),
    /// A hopper plan.
    Hopper(HopPlan),
}

impl SystemRequest {
    /// The system's name on the wire and in JSON: "disk" or "hopper".
    pub fn system(&self) -> &'static str {
        match self {
            Self::Disk(_) => "disk",
            Self::Hopper(_) => "hopper",
        }
    }

    /// Plan, polling `stop` between iterations.
    pub fn plan_until(&self, stop: &mut dyn FnMut() -> bool) -> Result<SystemPlan, PlanError> {
        self.plan_with(stop, &Pool::sequential())
    }

    /// Plan with the cold starts also on `pool`'s helper threads: the same
    /// plan as [`Self::plan_until`], sooner.
    pub fn plan_with(
        &self,
        stop: &mut dyn FnMut() -> bool,
        pool: &Pool,
    ) -> Result<SystemPlan, PlanError> {
        match self {
            Self::Disk(r) => plan_with(r, stop, pool).map(SystemPlan::Disk),
            Self::Hopper(r) => plan_hops_with(r, stop, pool).map(SystemPlan::Hopper),
        }
    }

    /// The warm search alone: the plan of [`Self::plan_with`] when the warm
    /// start hits, `None` when there is none or it misses (see
    /// [`super::plan_warm_hit`]).
    pub fn plan_warm_hit(
        &self,
        stop: &mut dyn FnMut() -> bool,
    ) -> Result<Option<SystemPlan>, PlanError> {
        match self {
            Self::Disk(r) => plan_warm_hit(r, stop).map(|p| p.map(SystemPlan::Disk)),
            Self::Hopper(r) => plan_hops_warm_hit(r, stop).map(|p| p.map(SystemPlan::Hopper)),
        }
    }

    /// Seed the next plan from a previous solution.
    pub fn set_warm(&mut self, warm: WarmStart) {
        match self {
            Self::Disk(r) => r.warm = Some(warm),
            Self::Hopper(r) => r.warm = Some(warm),
        }
    }

    /// Everything that defines the problem but the state, as bits: a cached
    /// warm start is reused only for an equal key (so changed parameters,
    /// limits, terrain or goal never reuse a stale seed).
    pub fn problem_key(&self) -> Vec<u64> {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        match self {
            Self::Disk(r) => {
                let p = r.params.spec();
                let l = r.limits.spec();
                let mut k = vec![0];
                k.extend(bits(&r.goal.to_array()));
                k.extend(bits(&r.effective_weights().get()));
                k.extend([r.bats as u64, r.method as u64]);
                k.extend(bits(&[
                    p.gravity,
                    p.radius,
                    r.params.gyration_sq(),
                    p.batter_offset,
                    p.restitution,
                    p.friction,
                ]));
                k.extend(bits(&[
                    l.min_flight,
                    l.theta_dot_min,
                    l.theta_dot_max,
                    l.max_abs_theta,
                    l.max_reach,
                    l.table_margin,
                ]));
                k.extend(bits(&l.table.to_array()));
                k
            }
            Self::Hopper(r) => {
                let p = r.params.spec();
                let l = r.limits.spec();
                let mut k = vec![1, r.hops as u64];
                k.extend(bits(&r.goal.to_array()));
                k.extend(bits(&r.effective_weights().get()));
                k.extend(bits(&[
                    p.gravity,
                    p.gyration_sq,
                    p.leg_length,
                    p.hip_offset,
                    p.friction,
                ]));
                k.extend(bits(&[
                    l.max_abs_alpha,
                    l.min_restitution,
                    l.max_restitution,
                    l.min_flight,
                    l.edge_margin,
                ]));
                for s in r.terrain.stones() {
                    k.extend(bits(&[s.x_left, s.x_right, s.top]));
                }
                k.push(u64::MAX);
                if let Some(f) = r.footholds() {
                    k.extend(f.iter().map(|&s| s as u64));
                }
                k
            }
        }
    }
}

impl SystemPlan {
    /// The controls: (t1, w1, ..., tN+1) for the disk, (alpha_1, e_1, ...)
    /// for the hopper.
    pub fn controls(&self) -> &[f64] {
        match self {
            Self::Disk(p) => &p.controls,
            Self::Hopper(p) => &p.controls,
        }
    }
    /// The objective g.
    pub fn objective(&self) -> f64 {
        match self {
            Self::Disk(p) => p.objective,
            Self::Hopper(p) => p.objective,
        }
    }
    /// Every limit holds.
    pub fn feasible(&self) -> bool {
        match self {
            Self::Disk(p) => p.feasible,
            Self::Hopper(p) => p.feasible,
        }
    }
    /// How the warm start went.
    pub fn warm(&self) -> WarmOutcome {
        match self {
            Self::Disk(p) => p.warm,
            Self::Hopper(p) => p.warm,
        }
    }
    /// The warm start that continues this plan, made for `req`, `elapsed` s
    /// after `req`'s state: for the disk with its final orientation and that
    /// state (see [`WarmStart::final_phi`], [`WarmStart::state`]), for the
    /// hopper with its touchdown times (see [`WarmStart::events`]).
    pub fn warm_start(&self, req: &SystemRequest, elapsed: f64) -> WarmStart {
        match (self, req) {
            (Self::Disk(p), SystemRequest::Disk(r)) => {
                WarmStart::from_plan(p, elapsed).made_from(r.state)
            }
            (Self::Disk(p), _) => WarmStart::from_plan(p, elapsed),
            (Self::Hopper(p), _) => WarmStart::from_hop_plan(p, elapsed),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::limits::{LimitsSpec, TableBounds};
    use crate::plan::PlanRequest;
    use crate::state::DiskState;

    /// A warm start is reused only for the same problem: another table, or
    /// another margin, is another problem.
    #[test]
    fn the_problem_key_names_the_table() {
        let z = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
        let key = |table, table_margin| {
            let mut r = PlanRequest::new(z, z, 1);
            r.limits = LimitsSpec {
                table,
                table_margin,
                ..LimitsSpec::default()
            }
            .validate()
            .unwrap();
            SystemRequest::Disk(r).problem_key()
        };
        let base = key(TableBounds::SIMULATED, 5.0);
        assert_eq!(base, key(TableBounds::SIMULATED, 5.0));
        assert_ne!(base, key(TableBounds::SIMULATED, 4.0));
        assert_ne!(
            base,
            key(
                TableBounds {
                    y_max: 100.0,
                    ..TableBounds::SIMULATED
                },
                5.0
            )
        );
    }

    /// A disk plan's warm start carries its final orientation (so the next
    /// warm search keeps its turn), a hopper plan's its touchdowns.
    #[test]
    fn a_plans_warm_start_carries_what_its_system_needs() {
        let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
        let req = PlanRequest::new(z0, goal, 1);
        let p = crate::plan::plan(&req).unwrap();
        let w = SystemPlan::Disk(p.clone()).warm_start(&SystemRequest::Disk(req), 0.002);
        assert_eq!(w.controls, p.controls);
        assert_eq!((w.elapsed, w.objective), (0.002, p.objective));
        assert_eq!(w.final_phi, Some(p.final_state.phi));
        assert_eq!(w.state, Some(z0));
        assert!(w.events.is_empty());

        let case = crate::plan::benchset::hop_flat(1, 2, 5).remove(0);
        let h = crate::plan::hop::plan_hops(&case.request).unwrap();
        let w = SystemPlan::Hopper(h.clone()).warm_start(&SystemRequest::Hopper(case.request), 0.0);
        assert_eq!(w.controls, h.controls);
        assert_eq!(w.events, h.hops.iter().map(|x| x.time).collect::<Vec<_>>());
        assert_eq!((w.final_phi, w.state), (None, None));
    }
}
