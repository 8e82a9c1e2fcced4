//! The planners against the paper's figures, and their contracts.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::plan::{JuggleOptions, Method, PlanRequest, Termination, juggle, plan};
use flatland_core::{DiskState, Params, Weights, simulate};

fn fig9_request(method: Method) -> PlanRequest {
    let z0 = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
    let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
    let mut r = PlanRequest::new(z0, goal, 3);
    r.weights = Some(Weights::THREE_BAT);
    r.method = method;
    r
}

fn check_fig9(method: Method) {
    let req = fig9_request(method);
    let p = plan(&req).unwrap();
    eprintln!(
        "{method:?}: {:?} g={:e} evals={} iters={} term={:?} viol={:?}",
        p.controls, p.objective, p.evaluations, p.iterations, p.termination, p.violations
    );
    assert!(p.feasible, "{:?}", p.violations);
    assert!(p.exact, "objective {}", p.objective);
    assert_eq!(p.termination, Termination::Exact);
    // The plan's controls, simulated, reach the goal.
    let t = simulate(&Params::paper(), &req.state, &p.controls).unwrap();
    let zf = t.final_state;
    assert!(
        (zf.x - 35.0).abs() < 1e-4 && (zf.y - 35.0).abs() < 1e-4,
        "{zf:?}"
    );
    assert!(
        zf.xd.abs() < 1e-3 && zf.yd.abs() < 1e-3 && (zf.phid - 2.0).abs() < 1e-3,
        "{zf:?}"
    );
    let dphi = flatland_core::wrap_angle(zf.phi);
    assert!(dphi.abs() < 1e-3, "{zf:?}");
}

#[test]
fn figure9_fast_is_exact_and_feasible() {
    check_fig9(Method::Fast);
}

#[test]
fn figure9_paper_is_exact_and_feasible() {
    check_fig9(Method::Paper);
}

#[test]
fn figure7_one_bat_juggle_converges() {
    for method in [Method::Fast, Method::Paper] {
        let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        let r = juggle(
            &z0,
            &JuggleOptions {
                bats: 20,
                method,
                ..Default::default()
            },
        );
        for a in &r.apexes {
            eprintln!(
                "{method:?} bat {} apex ({:.4}, {:.4}) xd {:.4} err {:.2e} warm {:?} evals {}",
                a.bat, a.state[0], a.state[1], a.state[3], a.position_error, a.warm, a.evaluations
            );
        }
        assert_eq!(r.apexes.len(), 20, "{:?}", r.stop);
        let last = r.apexes.last().unwrap();
        assert!(
            last.position_error < 0.1 && last.velocity_error < 0.2,
            "{last:?}"
        );
    }
}

use flatland_core::plan::{Plan, PlanError, WarmOutcome, WarmStart, benchset, doa};
use flatland_core::{Limits, flight_times};
use proptest::prelude::*;

fn fig9_plan() -> flatland_core::plan::Plan {
    plan(&fig9_request(Method::Fast)).unwrap()
}

#[test]
fn bad_requests_get_typed_errors() {
    let ok = fig9_request(Method::Fast);
    let mut r = ok.clone();
    r.state.yd = f64::NAN;
    assert!(matches!(plan(&r), Err(PlanError::InvalidState(_))));
    let mut r = ok.clone();
    r.state = DiskState::from_array([2.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
    let err = plan(&r).unwrap_err();
    assert!(
        matches!(err, PlanError::InvalidState(_)) && err.to_string().contains("inside the batter"),
        "{err}"
    );
    let mut r = ok.clone();
    r.goal.x = f64::INFINITY;
    assert_eq!(plan(&r), Err(PlanError::InvalidGoal(0)));
    let mut r = ok.clone();
    r.max_evaluations = Some(0);
    assert!(matches!(plan(&r), Err(PlanError::EmptyBudget(_))));
    let mut r = ok.clone();
    r.bats = 0;
    assert_eq!(plan(&r), Err(PlanError::InvalidBats(0)));
    r.bats = 9;
    assert_eq!(plan(&r), Err(PlanError::InvalidBats(9)));
    let mut r = ok.clone();
    r.warm = Some(WarmStart {
        events: Vec::new(),
        final_phi: None,
        state: None,
        controls: vec![1.0, 0.5, 1.0],
        elapsed: 0.0,
        objective: 0.0,
    });
    assert!(matches!(plan(&r), Err(PlanError::InvalidWarmStart(_))));
    assert!(Weights::new([1.0, -4.0, 0.0, 0.0, 0.0, 0.0]).is_err());
}

#[test]
fn unreachable_goal_gives_best_feasible_not_exact() {
    // A goal 500 cm away and moving fast: no three bats get there.
    let mut r = fig9_request(Method::Fast);
    r.goal = DiskState::from_array([500.0, 400.0, 0.0, 300.0, 0.0, 50.0]);
    let p = plan(&r).unwrap();
    assert!(p.feasible && !p.exact, "{p:?}");
    assert!(p.objective.is_finite() && p.objective > 1.0);
}

#[test]
fn a_disk_that_can_never_be_batted_is_infeasible_with_the_limit_named() {
    // Thrown hard to the left, far out of the batter's angle range.
    let z0 = DiskState::from_array([-30.0, 40.0, 0.0, -50.0, 0.0, 0.0]);
    let r = PlanRequest::new(
        z0,
        DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        1,
    );
    match plan(&r) {
        Err(PlanError::Infeasible(why)) => {
            assert!(why.to_string().contains("batter angle"), "{why}")
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }
}

#[test]
fn warm_start_one_tick_later_hits_and_stays_exact() {
    // Figure 9, replanned 1 ms later along the predicted flight.
    let cold = fig9_plan();
    let r = benchset::perturbed(&fig9_request(Method::Fast), &cold, 0.001, 0.0, 0.0);
    let warm = plan(&r).unwrap();
    assert_eq!(warm.warm, WarmOutcome::Hit);
    assert!(warm.exact && warm.feasible);
    assert!(
        warm.evaluations < cold.evaluations / 10,
        "warm {} vs cold {}",
        warm.evaluations,
        cold.evaluations
    );
    assert!((warm.controls[0] - (cold.controls[0] - 0.001)).abs() < 1e-3);
}

/// Twenty reachable three-bat goals of seed 11, each with its cold plan and
/// the request 1 ms later with 1 mm of error in x and 1 cm/s in yd,
/// warm-started from that plan.
fn perturbed_three_bats() -> Vec<(benchset::Case, Plan, PlanRequest)> {
    benchset::reachable(20, 3, 11)
        .into_iter()
        .map(|c| {
            let cold = plan(&c.request).unwrap();
            let next = benchset::perturbed(&c.request, &cold, 0.001, 0.1, 1.0);
            (c, cold, next)
        })
        .collect()
}

#[test]
fn warm_starts_after_a_1mm_1cms_perturbation_mostly_hit() {
    // Reachable three-bat goals, replanned 1 ms later with 1 mm of error in
    // x and 1 cm/s in yd. A hit must be feasible, as exact as the plan it
    // continues, and far cheaper; a miss must still return a plan.
    let mut hits = 0;
    for (_, cold, r) in &perturbed_three_bats() {
        let warm = plan(r).unwrap();
        assert!(warm.feasible);
        if warm.warm == WarmOutcome::Hit {
            hits += 1;
            assert!(warm.exact || !cold.exact, "{warm:?}");
            assert!(warm.evaluations * 10 < cold.evaluations);
        } else {
            assert_eq!(warm.warm, WarmOutcome::MissFellBackCold);
        }
    }
    assert!(hits >= 19, "{hits}/20 warm starts hit");
}

#[test]
fn a_warm_start_keeps_the_previous_plans_turn() {
    // A 1 mm, 1 cm/s change of state moves a three-bat's final orientation
    // by up to two turns while the exact plan barely moves. Compared mod
    // 2 pi (no `final_phi`), the local search aims at another turn and
    // misses on some of these goals; on the previous plan's turn it hits,
    // and the plan it gives ends on that turn. (Both without the previous
    // plan's state: with it, the state's continuation follows the plan
    // along its turn mod 2 pi too.)
    let mut turned = 0;
    for (c, cold, with) in &perturbed_three_bats() {
        assert_eq!(
            with.warm.as_ref().unwrap().final_phi,
            Some(cold.final_state.phi)
        );
        let mut with = with.clone();
        with.warm.as_mut().unwrap().state = None;
        let with = &with;
        let mut without = with.clone();
        without.warm.as_mut().unwrap().final_phi = None;
        let wrapped = plan(&without).unwrap();
        if wrapped.warm == WarmOutcome::Hit {
            continue;
        }
        turned += 1;
        let warm = plan(with).unwrap();
        assert_eq!(warm.warm, WarmOutcome::Hit, "{warm:?}");
        assert!(warm.exact && warm.feasible, "{warm:?}");
        let turn = |p: &flatland_core::plan::Plan| {
            ((p.final_state.phi - c.request.goal.phi) / std::f64::consts::TAU).round()
        };
        assert_eq!(turn(&warm), turn(cold));
        assert!(warm.evaluations * 10 < cold.evaluations);
    }
    // The set has such goals (3 of 20 when this was written).
    assert!(turned >= 1, "no warm start missed mod 2 pi");
}

#[test]
fn a_non_finite_warm_state_is_refused() {
    let cold = fig9_plan();
    let mut r = benchset::perturbed(&fig9_request(Method::Fast), &cold, 0.001, 0.0, 0.0);
    for bad in [f64::NAN, f64::INFINITY] {
        r.warm.as_mut().unwrap().state.as_mut().unwrap().yd = bad;
        match plan(&r) {
            Err(PlanError::InvalidWarmStart(why)) => assert!(why.contains("non-finite"), "{why}"),
            other => panic!("expected InvalidWarmStart, got {other:?}"),
        }
    }
}

#[test]
fn a_non_finite_final_orientation_is_refused() {
    let cold = fig9_plan();
    let mut r = benchset::perturbed(&fig9_request(Method::Fast), &cold, 0.001, 0.0, 0.0);
    r.warm.as_mut().unwrap().final_phi = Some(f64::NAN);
    match plan(&r) {
        Err(PlanError::InvalidWarmStart(why)) => assert!(why.contains("non-finite"), "{why}"),
        other => panic!("expected InvalidWarmStart, got {other:?}"),
    }
}

/// A three-bat warm start of the right shape that leads nowhere.
fn nonsense_warm() -> WarmStart {
    WarmStart {
        events: Vec::new(),
        final_phi: None,
        state: None,
        controls: vec![0.3, 2.9, 0.3, 2.9, 0.3, 2.9, 0.3],
        elapsed: 0.0,
        objective: 0.0,
    }
}

#[test]
fn warm_start_that_misses_falls_back_to_cold() {
    // Seeded with nonsense that still has the right shape: the result must be
    // as good as a cold plan, and say it fell back.
    let cold = fig9_plan();
    let mut r = fig9_request(Method::Fast);
    r.warm = Some(nonsense_warm());
    let p = plan(&r).unwrap();
    assert_eq!(p.warm, WarmOutcome::MissFellBackCold);
    assert!(p.exact && p.feasible);
    assert!(p.objective <= cold.objective.max(1e-9));
    // A warm start whose first bat has already passed is a miss too.
    r.warm = Some(WarmStart {
        events: Vec::new(),
        final_phi: None,
        state: None,
        controls: cold.controls.clone(),
        elapsed: 5.0,
        objective: cold.objective,
    });
    assert_eq!(plan(&r).unwrap().warm, WarmOutcome::MissFellBackCold);
}

/// The warm search alone gives, on a hit, the plan the full planner gives
/// bit for bit, and on a miss nothing (with no cold search run: the
/// miss's cost is one local search).
#[test]
fn the_warm_search_alone_gives_the_full_planners_hits_and_nothing_else() {
    let mut cases: Vec<PlanRequest> = perturbed_three_bats()
        .into_iter()
        .map(|(_, _, r)| r)
        .collect();
    // A one-bat juggle replan, a seed whose first bat has passed and a
    // nonsense seed: a hit and two misses.
    let drop = benchset::drops(1, 3).remove(0);
    let first = plan(&drop).unwrap();
    cases.push(benchset::perturbed(&drop, &first, 0.001, 0.0, 0.0));
    let mut passed = benchset::perturbed(&drop, &first, 0.001, 0.0, 0.0);
    passed.warm.as_mut().unwrap().elapsed = 5.0;
    cases.push(passed);
    let mut nonsense = fig9_request(Method::Fast);
    nonsense.warm = Some(nonsense_warm());
    cases.push(nonsense);
    let (mut hits, mut misses) = (0, 0);
    for r in &cases {
        let full = plan(r).unwrap();
        match flatland_core::plan::plan_warm_hit(r, &mut || false).unwrap() {
            Some(hit) => {
                hits += 1;
                assert_eq!(full.warm, WarmOutcome::Hit);
                assert_eq!(hit, full);
            }
            None => {
                misses += 1;
                assert_eq!(full.warm, WarmOutcome::MissFellBackCold);
            }
        }
    }
    assert!(hits >= 19 && misses >= 2, "{hits} hits, {misses} misses");
    // No warm start: nothing, and an invalid request the planner's error.
    assert_eq!(
        flatland_core::plan::plan_warm_hit(&fig9_request(Method::Fast), &mut || false).unwrap(),
        None
    );
    let mut bad = cases[0].clone();
    bad.state.x = f64::NAN;
    assert!(matches!(
        flatland_core::plan::plan_warm_hit(&bad, &mut || false),
        Err(PlanError::InvalidState(_))
    ));
}

#[test]
fn planning_is_deterministic() {
    for m in [Method::Fast, Method::Paper] {
        let mut r = fig9_request(m);
        r.options.paper_grid_times = 6;
        r.options.paper_grid_rates = 4;
        assert_eq!(plan(&r).unwrap(), plan(&r).unwrap());
    }
}

#[test]
fn figure8_fast_converges_everywhere_paper_leaves_small_x_empty() {
    let xs: Vec<f64> = (1..=13).map(|i| 5.0 * i as f64).collect();
    let ys: Vec<f64> = (2..=13).map(|i| 5.0 * i as f64).collect();
    let fast = doa(
        &xs,
        &ys,
        &JuggleOptions {
            bats: 25,
            ..Default::default()
        },
    );
    let failed: Vec<_> = fast.iter().filter(|p| p.converged_at.is_none()).collect();
    assert!(failed.is_empty(), "{failed:?}");
    assert!(fast.iter().all(|p| p.converged_at.is_some_and(|k| k <= 25)));
    let paper = doa(
        &xs,
        &ys,
        &JuggleOptions {
            bats: 25,
            method: Method::Paper,
            ..Default::default()
        },
    );
    let small_x_paper = paper
        .iter()
        .filter(|p| p.x <= 10.0 && p.converged_at.is_some())
        .count();
    assert_eq!(small_x_paper, 0, "the paper's method leaves x <= 10 empty");
    // Each failure is explained.
    assert!(
        paper
            .iter()
            .filter(|p| p.converged_at.is_none())
            .all(|p| p.reason.is_some())
    );
    eprintln!(
        "paper converged {}/{}",
        paper.iter().filter(|p| p.converged_at.is_some()).count(),
        paper.len()
    );
}

fn random_request() -> impl Strategy<Value = PlanRequest> {
    (
        (
            10.0..60.0_f64,
            10.0..65.0_f64,
            -3.0..3.0_f64,
            -20.0..20.0_f64,
            -20.0..30.0_f64,
            -10.0..10.0_f64,
        ),
        (
            10.0..60.0_f64,
            15.0..60.0_f64,
            -3.0..3.0_f64,
            -10.0..10.0_f64,
            -10.0..10.0_f64,
            -5.0..5.0_f64,
        ),
        prop_oneof![Just(1usize), Just(3usize)],
        0.3..1.0_f64,
    )
        .prop_map(|(z, g, bats, tilt)| {
            let mut r = PlanRequest::new(
                DiskState::from_array([z.0, z.1, z.2, z.3, z.4, z.5]),
                DiskState::from_array([g.0, g.1, g.2, g.3, g.4, g.5]),
                bats,
            );
            r.limits = flatland_core::LimitsSpec {
                max_abs_theta: tilt,
                ..Default::default()
            }
            .validate()
            .unwrap();
            r
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Every plan returned as feasible satisfies every limit, checked
    /// independently by simulating its controls.
    #[test]
    fn feasible_plans_satisfy_every_limit(req in random_request()) {
        match plan(&req) {
            Ok(p) => {
                let t = simulate(&req.params, &req.state, &p.controls).unwrap();
                let v = req.limits.violations(flight_times(&p.controls), &t.impacts, &req.params);
                prop_assert_eq!(p.feasible, v.is_empty(), "{:?}", v);
                prop_assert!(p.feasible, "fast plans are feasible by construction: {:?}", v);
                prop_assert_eq!(t.final_state, p.final_state);
                prop_assert!(p.objective.is_finite());
            }
            Err(PlanError::Infeasible(_)) => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }
}

#[test]
fn default_limits_are_the_design_ones() {
    let l = Limits::default().spec();
    assert_eq!(
        (
            l.min_flight,
            l.theta_dot_min,
            l.theta_dot_max,
            l.max_abs_theta,
            l.max_reach
        ),
        (0.2, -0.5, 3.0, 0.6, 70.0)
    );
}

/// The seed-2 loss of `flatland bench demo` (issue 18), replayed. The reach
/// started from the estimate (34.92, 34.94, -10.93, 0.226, -0.450, -0.355):
/// its three-bat stayed low (apex 45 cm). After the first bat, the
/// two-bat stage replanned at t = 20.004 s from the estimate below, and
/// with no table in the model its best plan batted the disk up at
/// 143 cm/s from y = 12 cm: an apex of 132 cm, off the 120 cm table, and
/// the disk was lost at (54.7, 120.0). With the simulated table the
/// planner must keep every flight after a bat inside it, less the margin.
#[test]
fn the_seed_2_replan_that_threw_the_disk_off_the_table_is_replaced() {
    use flatland_core::{LimitsSpec, TableBounds, flight_box};
    let state = DiskState::from_array([
        37.86473050979205,
        17.34037832803695,
        -11.70106486185395,
        15.249704990598763,
        69.15979152505133,
        -2.448345249133129,
    ]);
    let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
    let request = |table| {
        let mut r = PlanRequest::new(state, goal, 2);
        r.weights = Some(Weights::THREE_BAT);
        r.limits = LimitsSpec {
            table,
            ..LimitsSpec::default()
        }
        .validate()
        .unwrap();
        r
    };
    let on_table = Limits::default();
    let params = Params::paper();
    // Without a table: the plan that was sent then went over the top edge.
    // Since the fast method keeps its seeds apart (seeds::SEED_APART) the
    // unbounded plan from this state happens to stay on the table, so what
    // is checked below is the table's guarantee, whatever the seeds.
    let open = plan(&request(TableBounds::UNBOUNDED)).unwrap();
    assert!(open.feasible);
    // With the table: feasible, and every flight after a bat inside it.
    let kept = plan(&request(TableBounds::SIMULATED)).unwrap();
    assert!(kept.feasible, "{:?}", kept.violations);
    let t = simulate(&params, &state, &kept.controls).unwrap();
    assert!(
        on_table
            .violations(flight_times(&kept.controls), &t.impacts, &params)
            .is_empty()
    );
    let edges = on_table.table_edges();
    for (k, imp) in t.impacts.iter().enumerate() {
        let [x_lo, x_hi, y_lo, y_hi] =
            flight_box(&imp.post, kept.controls[2 * k + 2], params.gravity());
        assert!(
            edges.contains(x_lo, y_lo) && edges.contains(x_hi, y_hi),
            "flight {} covers [{x_lo:.1}, {x_hi:.1}] x [{y_lo:.1}, {y_hi:.1}]",
            k + 2
        );
    }
    // And it is no worse a plan for the goal than the one that left.
    assert!(
        kept.objective <= open.objective,
        "{} vs {}",
        kept.objective,
        open.objective
    );
    // The paper's method filters by the same limits: whatever it returns
    // stays on the table.
    let mut paper = request(TableBounds::SIMULATED);
    paper.method = Method::Paper;
    match plan(&paper) {
        Ok(p) => {
            let t = simulate(&params, &state, &p.controls).unwrap();
            let v = on_table.violations(flight_times(&p.controls), &t.impacts, &params);
            assert!(p.feasible && v.is_empty(), "{v:?}");
        }
        Err(PlanError::Infeasible(_)) => {}
        Err(e) => panic!("paper: {e}"),
    }
}

/// A goal above the table's top edge cannot be reached with the table on:
/// like any unreachable goal, the answer is the best feasible plan, not
/// exact, and here it stops at the top edge less the margin (115 cm)
/// instead of throwing the disk away.
#[test]
fn a_goal_off_the_table_gets_the_best_plan_on_it() {
    let state = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
    let goal = DiskState::from_array([35.0, 130.0, 0.0, 0.0, 0.0, 0.0]);
    let p = plan(&PlanRequest::new(state, goal, 1)).unwrap();
    assert!(p.feasible && !p.exact, "{p:?}");
    let top = Limits::default().table_edges().y_max;
    assert!(
        p.final_state.y <= top + 1e-9 && p.final_state.y > top - 1.0,
        "the apex goes to the edge: {:?}",
        p.final_state
    );
}

#[test]
fn a_goal_a_rising_disk_makes_is_reached_by_the_second_round() {
    // Case 100 of the 200-goal set of seed 11 was made by controls whose
    // third bat meets the disk on its way up. No seed of the first round
    // (falling disks only) ends exact there; the second round, with rising
    // times, does, and its plan bats a rising disk.
    let c = benchset::reachable(101, 3, 11).remove(100);
    let truth = simulate(&Params::paper(), &c.request.state, &c.truth).unwrap();
    assert!(truth.impacts.iter().any(|m| m.pre.yd >= 0.0));
    let p = plan(&c.request).unwrap();
    assert!(p.exact && p.feasible, "{p:?}");
    assert!(p.impacts.iter().any(|m| m.pre.yd >= 0.0), "{:?}", p.impacts);
    // The same on a pool.
    let pool = flatland_core::plan::Pool::new(1).unwrap();
    let q = flatland_core::plan::plan_with(&c.request, &mut || false, &pool).unwrap();
    assert_eq!(q.controls, p.controls);
    assert_eq!(q.evaluations, p.evaluations);
}

#[test]
fn a_start_still_falling_after_200_iterations_runs_on_to_an_exact_plan() {
    // Case 144 of the 200-goal set of seed 11: its winning start's polish
    // falls all the way (the plateau test never ends it) and is exact only
    // at its iteration 385, past 200, the bound `max_iterations` had until
    // 2026-12-20; with that bound every start ran and the plan ended at an
    // objective of 4.9e-6 (see `PlannerOptions::max_iterations`).
    let c = benchset::reachable(145, 3, 11).remove(144);
    let p = plan(&c.request).unwrap();
    assert!(p.exact && p.feasible, "{p:?}");
    assert!(p.iterations > 200, "{}", p.iterations);
    let mut bounded = c.request.clone();
    bounded.options.max_iterations = 200;
    let q = plan(&bounded).unwrap();
    assert!(!q.exact && q.objective > 1e-7, "{q:?}");
    assert!(
        q.evaluations > p.evaluations,
        "{} {}",
        q.evaluations,
        p.evaluations
    );
}

/// A one-bat's starts stop when an iteration lowers the merit by less than
/// 1e-8 of it (`stall`): its plans are still minima, no feasible step of
/// 1e-3 or 1e-4 along any control lowering the objective by more than
/// 1e-6 of it.
#[test]
fn one_bat_plans_are_local_minima() {
    for req in flatland_core::plan::benchset::drops(20, 7) {
        let p = plan(&req).unwrap();
        assert!(p.feasible);
        for i in 0..p.controls.len() {
            for h in [1e-3, -1e-3, 1e-4, -1e-4] {
                let mut u = p.controls.clone();
                u[i] += h;
                let Ok(t) = simulate(&req.params, &req.state, &u) else {
                    continue;
                };
                let feasible = t.impacts.len() == 1
                    && req
                        .limits
                        .violations(flight_times(&u), &t.impacts, &req.params)
                        .is_empty();
                if !feasible {
                    continue;
                }
                let g = flatland_core::objective(
                    &p.weights,
                    req.params.gyration_sq(),
                    &t.final_state,
                    &req.goal,
                );
                assert!(
                    g >= p.objective * (1.0 - 1e-6),
                    "control {i} by {h}: {g} below the plan's {}",
                    p.objective
                );
            }
        }
    }
}
