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
