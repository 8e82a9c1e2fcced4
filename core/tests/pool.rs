//! Helper threads change how fast a plan comes, never which plan: the same
//! request gives the same plan, bit for bit, with the same evaluations, on
//! one thread and on a pool, and on a pool that other callers keep busy.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::DiskState;
use flatland_core::plan::{
    Method, Plan, PlanError, PlanRequest, Pool, SystemPlan, SystemRequest, Termination, benchset,
    plan, plan_with,
};

fn requests() -> Vec<PlanRequest> {
    let fig9 = benchset::figure9();
    // Every start runs: nothing gets there, so the rule ends at the last.
    let mut far = fig9.clone();
    far.goal = DiskState::from_array([500.0, 400.0, 0.0, 300.0, 0.0, 50.0]);
    let one = PlanRequest::new(
        DiskState::from_array([20.0, 50.0, 0.0, 0.0, 0.0, 0.0]),
        DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        1,
    );
    let mut out = vec![fig9, far, one];
    out.extend(benchset::reachable(12, 3, 5).into_iter().map(|c| c.request));
    out.extend(benchset::reachable(4, 2, 5).into_iter().map(|c| c.request));
    out
}

/// Everything a plan says, with its numbers as bits.
fn fingerprint(p: &Result<Plan, PlanError>) -> String {
    match p {
        Ok(p) => format!(
            "{:?} {:x} {} {} {:?} {:?} {}",
            p.controls.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            p.objective.to_bits(),
            p.evaluations,
            p.iterations,
            p.termination,
            p.warm,
            p.feasible
        ),
        Err(e) => format!("{e:?}"),
    }
}

#[test]
fn a_pool_plans_exactly_what_one_thread_plans() {
    let pool = Pool::new(3).unwrap();
    assert_eq!(pool.helpers(), 3);
    let mut inexact = 0;
    for (i, r) in requests().iter().enumerate() {
        let one = plan(r);
        let many = plan_with(r, &mut || false, &pool);
        assert_eq!(fingerprint(&one), fingerprint(&many), "request {i}");
        // And warm from the plan, 1 ms on, as the service replans.
        if let Ok(p) = &one {
            if !p.exact {
                inexact += 1;
            }
            let next = benchset::perturbed(r, p, 0.001, 0.1, 1.0);
            assert_eq!(
                fingerprint(&plan(&next)),
                fingerprint(&plan_with(&next, &mut || false, &pool)),
                "request {i}, warm"
            );
        }
    }
    // The unreachable goal ran every start (none got exact): the pooled
    // rule was replayed to the last slot.
    assert!(inexact >= 1);
}

#[test]
fn an_infeasible_request_gives_the_same_error_and_counts_on_a_pool() {
    let pool = Pool::new(1).unwrap();
    let r = PlanRequest::new(
        DiskState::from_array([-30.0, 40.0, 0.0, -50.0, 0.0, 0.0]),
        DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        3,
    );
    let one = plan(&r);
    assert!(matches!(one, Err(PlanError::Infeasible(_))), "{one:?}");
    assert_eq!(
        fingerprint(&one),
        fingerprint(&plan_with(&r, &mut || false, &pool))
    );
}

#[test]
fn callers_sharing_a_busy_pool_all_get_their_one_thread_plans() {
    let pool = Pool::new(1).unwrap();
    let reqs = requests();
    let expected: Vec<String> = reqs.iter().map(|r| fingerprint(&plan(r))).collect();
    std::thread::scope(|s| {
        for t in 0..4 {
            let (pool, reqs, expected) = (&pool, &reqs, &expected);
            s.spawn(move || {
                // Each caller walks the set from its own place.
                for k in 0..reqs.len() {
                    let i = (k + 5 * t) % reqs.len();
                    let got = plan_with(&reqs[i], &mut || false, pool);
                    assert_eq!(fingerprint(&got), expected[i], "caller {t}, request {i}");
                }
            });
        }
    });
}

#[test]
fn a_stop_that_fires_ends_a_pooled_search_with_its_best_so_far() {
    let pool = Pool::new(1).unwrap();
    let mut r = requests()[1].clone();
    r.method = Method::Fast;
    // Stop after a few polls: the search has started and is cut short.
    let mut polls = 0;
    let p = plan_with(
        &r,
        &mut || {
            polls += 1;
            polls > 40
        },
        &pool,
    )
    .unwrap();
    assert!(p.feasible, "{:?}", p.violations);
    assert!(p.objective.is_finite());
    let full = plan(&r).unwrap();
    assert!(p.evaluations < full.evaluations);
    // Stopped at once: no start runs, and the error says why.
    let e = plan_with(&r, &mut || true, &pool);
    assert!(
        e.is_err()
            || e.as_ref()
                .is_ok_and(|p| p.termination == Termination::Stopped)
    );
}

#[test]
fn a_request_with_an_evaluation_budget_plans_as_one_thread_does() {
    let pool = Pool::new(1).unwrap();
    // An unreachable goal: every start runs, then the second round. Its
    // seed tree keeps to the budget too (at 10,000 it once ran over by 698).
    for budget in [2_000, 6_000, 10_000] {
        let mut r = requests()[1].clone();
        r.max_evaluations = Some(budget);
        let one = plan(&r);
        assert_eq!(
            fingerprint(&one),
            fingerprint(&plan_with(&r, &mut || false, &pool))
        );
        let spent = one.unwrap().evaluations;
        assert!(spent <= budget + 100, "{spent} of {budget}");
    }
}

#[test]
fn hopper_plans_are_the_same_on_a_pool() {
    let pool = Pool::new(1).unwrap();
    let bits = |p: &Result<SystemPlan, PlanError>| match p {
        Ok(p) => format!(
            "{:?} {:x}",
            p.controls().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            p.objective().to_bits()
        ),
        Err(e) => format!("{e:?}"),
    };
    let cases = benchset::hop_stones(4, 3, 3)
        .into_iter()
        .chain(benchset::hop_flat(4, 2, 3));
    for (i, c) in cases.enumerate() {
        let req = SystemRequest::Hopper(c.request);
        let one = req.plan_until(&mut || false);
        assert!(one.is_ok(), "hop case {i}: {one:?}");
        assert_eq!(
            bits(&one),
            bits(&req.plan_with(&mut || false, &pool)),
            "hop case {i}"
        );
    }
}

#[test]
fn warm_up_makes_its_plans_on_a_pool_and_alone() {
    // Figure 9, a one-bat cold and warm, a hopper plan: all valid requests.
    assert_eq!(flatland_core::plan::warm_up(&Pool::new(1).unwrap()), 4);
    assert_eq!(flatland_core::plan::warm_up(&Pool::sequential()), 4);
}
