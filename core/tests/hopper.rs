//! The hopper model and planner: DESIGN.md's check values, physics
//! invariants, derivatives through the touchdown, the terrain's edges,
//! typed errors, and the planner on the bench sets.

use flatland_core::hopper::{
    BodyState, HopError, HopLimits, HopperParams, HopperParamsSpec, Stone, Terrain, TerrainError,
    hop_forward, simulate_hops,
};
use flatland_core::plan::PlanError;
use flatland_core::plan::benchset::{hop_flat, hop_perturbed, hop_stones};
use flatland_core::plan::hop::{HopRequest, plan_hops};
use flatland_core::{Dual, Real};
use proptest::prelude::*;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn design_check_values_d0() {
    let z0 = BodyState::from_array([0.0, 30.0, 0.0, 10.0, 0.0, 0.0]);
    let t = simulate_hops(
        &HopperParams::default(),
        &Terrain::flat(),
        &z0,
        &[0.1, 1.0, 0.05, 1.0, 0.0, 1.0],
    )
    .unwrap();
    let times: Vec<f64> = t.hops.iter().map(|h| h.time).collect();
    let feet: Vec<f64> = t.hops.iter().map(|h| h.foot_x).collect();
    for (got, want) in times.iter().zip([0.6848, 2.0731, 3.4492]) {
        assert!(close(*got, want, 1e-4), "{times:?}");
    }
    for (got, want) in feet.iter().zip([7.8467, 4.8047, -6.3535]) {
        assert!(close(*got, want, 1e-4), "{feet:?}");
    }
    let want = [-11.6819, 30.2340, 0.0, -7.7451, 0.0, 0.0];
    for (got, w) in t.apex.to_array().iter().zip(want) {
        assert!(close(*got, w, 1e-4), "{:?}", t.apex);
    }
}

#[test]
fn design_check_values_d2() {
    let params = HopperParamsSpec {
        hip_offset: 2.0,
        ..Default::default()
    }
    .validate()
    .unwrap();
    let z0 = BodyState::from_array([0.0, 30.0, 0.2, 10.0, 0.0, 0.0]);
    let t = simulate_hops(&params, &Terrain::flat(), &z0, &[0.1, 1.0, -0.1, 1.1]).unwrap();
    assert!(close(t.hops[0].time, 0.7175, 1e-4));
    assert!(close(t.hops[1].time, 2.1452, 1e-4));
    let want = [9.5964, 26.5375, 3.4099, 9.1230, 0.0, 7.2689];
    for (got, w) in t.apex.to_array().iter().zip(want) {
        assert!(close(*got, w, 1e-4), "{:?}", t.apex);
    }
}

fn energy(z: &BodyState, g: f64, rho2: f64) -> f64 {
    0.5 * (z.xd * z.xd + z.yd * z.yd + rho2 * z.phid * z.phid) - g * z.y
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// e = 1, d = 0: the strut's impulse is elastic, so a hop keeps the
    /// energy (kinetic plus potential), for any leg angle.
    #[test]
    fn elastic_hop_keeps_energy(
        x in -20.0..20.0f64, y in 15.0..50.0f64, xd in -20.0..20.0f64,
        yd in -10.0..10.0f64, alpha in -0.6..0.6f64,
    ) {
        let p = HopperParams::default();
        let z0 = BodyState::from_array([x, y, 0.0, xd, yd, 0.0]);
        if let Ok(t) = simulate_hops(&p, &Terrain::flat(), &z0, &[alpha, 1.0]) {
            let e0 = energy(&z0, p.gravity(), p.gyration_sq());
            let e1 = energy(&t.apex, p.gravity(), p.gyration_sq());
            prop_assert!((e0 - e1).abs() <= 1e-9 * e0.abs().max(1.0), "{e0} vs {e1}");
        }
    }

    /// alpha = 0, e = 1, d = 0: a vertical elastic hop returns the body to
    /// its apex height with its forward speed.
    #[test]
    fn vertical_elastic_hop_keeps_height_and_speed(
        y in 12.0..60.0f64, xd in -30.0..30.0f64,
    ) {
        let z0 = BodyState::from_array([0.0, y, 0.0, xd, 0.0, 0.0]);
        let t = simulate_hops(&HopperParams::default(), &Terrain::flat(), &z0, &[0.0, 1.0]).unwrap();
        prop_assert!((t.apex.y - y).abs() < 1e-9);
        prop_assert!((t.apex.xd - xd).abs() < 1e-12);
    }

    /// The dual-number Jacobian of the apex (through the touchdown time:
    /// the quadratic root for d = 0, the implicit function theorem for
    /// d != 0) matches Richardson-extrapolated central differences.
    ///
    /// Near a hop that barely compresses or barely rises the apex is
    /// steep and curved, and a step of 1e-4 carries a truncation error
    /// above the tolerance (CI, 2026-12-15: d apex.x / d alpha1 = -511.962
    /// by the dual; -511.944 at h = 1e-4, -511.9618 at h = 1e-6). So the
    /// differences are taken at h = 1e-4, 1e-5 and 1e-6 (each against its
    /// half step), and the test asks that they reach the dual's value at
    /// one of them: a wrong derivative stays wrong at every step, while
    /// the rounding error at 1e-6 (about 1e-16 |apex| / h, 1e-8 here) is
    /// far under the tolerance.
    #[test]
    fn jacobian_through_touchdown_matches_differences(
        d in prop_oneof![Just(0.0), -3.0..3.0f64],
        phid in -3.0..3.0f64,
        y in 20.0..40.0f64,
        xd in -10.0..10.0f64,
        a1 in -0.4..0.4f64, e1 in 0.7..1.2f64,
        a2 in -0.4..0.4f64, e2 in 0.7..1.2f64,
    ) {
        let params = HopperParamsSpec { hip_offset: d, ..Default::default() }.validate().unwrap();
        let terrain = Terrain::new(vec![
            Stone { x_left: f64::NEG_INFINITY, x_right: 6.0, top: 0.0 },
            Stone { x_left: 6.0, x_right: f64::INFINITY, top: 1.5 },
        ]).unwrap();
        let z0 = BodyState::from_array([0.0, y, 0.1, xd, 0.0, phid]);
        let u = [a1, e1, a2, e2];
        let f = |u: &[f64; 4]| {
            hop_forward(&params, &terrain, &z0, &[(u[0], u[1]), (u[2], u[3])])
                .map(|o| (o.apex.to_array(), [o.hops[0].stone, o.hops[1].stone]))
        };
        let Ok((_, stones)) = f(&u) else { return Ok(()) };
        let ud: [Dual<4>; 4] = core::array::from_fn(|i| Dual::var(u[i], i));
        let zd = BodyState::<Dual<4>>::lift(&z0);
        let out = hop_forward(&params, &terrain, &zd, &[(ud[0], ud[1]), (ud[2], ud[3])]).unwrap();
        let apex = out.apex.to_array();
        for i in 0..4 {
            let diff = |h: f64| -> Option<[f64; 6]> {
                let (mut up, mut dn) = (u, u);
                up[i] += h;
                dn[i] -= h;
                let (a, sa) = f(&up).ok()?;
                let (b, sb) = f(&dn).ok()?;
                // Only where the same stones are landed on both sides.
                (sa == stones && sb == stones).then(|| core::array::from_fn(|k| (a[k] - b[k]) / (2.0 * h)))
            };
            let richardson = |h: f64| -> Option<[f64; 6]> {
                let (d1, d2) = (diff(h)?, diff(0.5 * h)?);
                Some(core::array::from_fn(|k| (4.0 * d2[k] - d1[k]) / 3.0))
            };
            let estimates: Vec<[f64; 6]> = [1e-4, 1e-5, 1e-6].into_iter().filter_map(richardson).collect();
            if estimates.is_empty() {
                continue;
            }
            for k in 0..6 {
                let exact = apex[k].eps[i];
                let tol = 1e-5 * (1.0 + exact.abs());
                let rich: Vec<f64> = estimates.iter().map(|e| e[k]).collect();
                prop_assert!(
                    rich.iter().any(|r| (r - exact).abs() <= tol),
                    "d apex[{k}] / d u[{i}]: dual {exact}, differences {rich:?} at h = 1e-4, 1e-5, 1e-6 (d = {d})"
                );
            }
        }
        prop_assert!(apex.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn a_foot_exactly_on_a_stone_edge_lands_and_breaks_the_margin() {
    // alpha = 0, d = 0, no forward speed: the foot comes straight down at
    // x = 0; a stone whose left edge is exactly 0 takes it.
    let terrain = Terrain::new(vec![
        Stone {
            x_left: -10.0,
            x_right: -2.0,
            top: 0.0,
        },
        Stone {
            x_left: 0.0,
            x_right: 5.0,
            top: 1.0,
        },
    ])
    .unwrap();
    let z0 = BodyState::from_array([0.0, 30.0, 0.0, 0.0, 0.0, 0.0]);
    let t = simulate_hops(&HopperParams::default(), &terrain, &z0, &[0.0, 1.0]).unwrap();
    let h = &t.hops[0];
    assert_eq!(h.stone, 1);
    assert_eq!(h.foot_x, 0.0);
    assert_eq!(h.edge_distance, 0.0);
    let v = HopLimits::default().violations(&t.hops, &HopperParams::default(), None);
    assert!(
        matches!(
            v.as_slice(),
            [flatland_core::hopper::HopViolation::Edge { hop: 1, .. }]
        ),
        "{v:?}"
    );
    // Just past the edge, the foot misses the stone and falls to nothing.
    let z0 = BodyState::from_array([-1e-9, 30.0, 0.0, 0.0, 0.0, 0.0]);
    let err = simulate_hops(&HopperParams::default(), &terrain, &z0, &[0.0, 1.0]).unwrap_err();
    assert_eq!(err, HopError::NoStone { hop: 1 });
}

#[test]
fn typed_errors() {
    let p = HopperParams::default();
    let flat = Terrain::flat();
    let z = BodyState::from_array([0.0, 5.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(matches!(
        simulate_hops(&p, &flat, &z, &[0.0, 1.0]),
        Err(HopError::LegBlocked { hop: 1, .. })
    ));
    let z = BodyState::from_array([0.0, 30.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(matches!(
        simulate_hops(&p, &flat, &z, &[0.0, 1.0, 0.1]),
        Err(HopError::ControlsShape { len: 3 })
    ));
    assert!(matches!(
        simulate_hops(&p, &flat, &z, &[f64::NAN, 1.0]),
        Err(HopError::NonFinite { .. })
    ));
    // e = -1: no impulse, the body does not rise.
    assert!(matches!(
        simulate_hops(&p, &flat, &z, &[0.0, -1.0]),
        Err(HopError::NoApex { hop: 1, .. })
    ));
    assert!(matches!(
        Terrain::new(vec![Stone {
            x_left: 3.0,
            x_right: 1.0,
            top: 0.0
        }]),
        Err(TerrainError::Inverted { stone: 0, .. })
    ));
    assert!(matches!(
        Terrain::new(vec![
            Stone {
                x_left: 0.0,
                x_right: 4.0,
                top: 0.0
            },
            Stone {
                x_left: 3.0,
                x_right: 9.0,
                top: 1.0
            },
        ]),
        Err(TerrainError::Overlap { a: 0, b: 1 })
    ));
    // Planner: NaN state, footholds naming no stone, fewer footholds than
    // hops, a body too low to set its leg, too many hops.
    let goal = BodyState::from_array([0.0, 30.0, 0.0, 0.0, 0.0, 0.0]);
    let mut r = HopRequest::new(
        BodyState::from_array([f64::NAN, 30.0, 0.0, 0.0, 0.0, 0.0]),
        goal,
        1,
    );
    assert!(matches!(plan_hops(&r), Err(PlanError::InvalidState(_))));
    r.state = z;
    r.footholds = Some(vec![3]);
    assert!(matches!(plan_hops(&r), Err(PlanError::InvalidFootholds(_))));
    r.hops = 2;
    r.footholds = Some(vec![0]);
    assert!(matches!(plan_hops(&r), Err(PlanError::InvalidFootholds(_))));
    r.footholds = None;
    r.hops = 7;
    assert!(matches!(plan_hops(&r), Err(PlanError::InvalidHops(7))));
    r.hops = 1;
    r.state = BodyState::from_array([0.0, 5.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(
        matches!(plan_hops(&r), Err(PlanError::InvalidState(m)) if m.contains("cannot be set"))
    );
}

#[test]
fn one_hop_is_exact_on_height_and_speed() {
    for c in hop_flat(50, 1, 11) {
        let p = plan_hops(&c.request).unwrap();
        assert!(p.exact && p.feasible, "{:?}: {p:?}", c.request);
        assert!((p.apex.y - c.request.goal.y).abs() < 1e-4);
        assert!((p.apex.xd - c.request.goal.xd).abs() < 1e-4);
    }
}

#[test]
fn bench_sets_plan_exact_and_feasible() {
    // Measured on these 40 cases: 40 flat, 39 stones (on 200-case sets of
    // seeds 7 to 10: flat 99.5 to 100 %, stones 99 to 100 %). The floors
    // are what is measured.
    for (name, cases, floor) in [
        ("3 hops flat", hop_flat(40, 3, 5), 40),
        ("4 hops stones", hop_stones(40, 4, 5), 39),
    ] {
        let mut exact = 0;
        for c in &cases {
            if let Ok(p) = plan_hops(&c.request) {
                if p.exact && p.feasible {
                    exact += 1;
                    if let Some(f) = c.request.footholds() {
                        let landed: Vec<usize> = p.hops.iter().map(|h| h.stone).collect();
                        assert_eq!(landed, f);
                    }
                }
            }
        }
        println!("{name}: {exact} of {} exact and feasible", cases.len());
        assert!(
            exact >= floor,
            "{name}: {exact} of {} exact and feasible",
            cases.len()
        );
    }
}

#[test]
fn warm_replan_keeps_the_plan_and_a_passed_hop_is_dropped() {
    let c = &hop_flat(1, 3, 3)[0];
    let p = plan_hops(&c.request).unwrap();
    let next = hop_perturbed(&c.request, &p, 0.001, 0.1, 1.0);
    let w = plan_hops(&next).unwrap();
    assert_eq!(w.warm, flatland_core::plan::WarmOutcome::Hit);
    assert!(w.exact && w.feasible);
    // After the first touchdown the warm start is shifted by one hop.
    let mut late = next.clone();
    if let Some(ws) = &mut late.warm {
        ws.elapsed = p.hops[0].time + 0.01;
    }
    let l = plan_hops(&late).unwrap();
    assert_ne!(l.warm, flatland_core::plan::WarmOutcome::Cold);
}

/// The hopper's warm search alone: a hit is the full planner's plan, bit
/// for bit; a request with no warm start is nothing.
#[test]
fn the_hoppers_warm_search_alone_gives_the_full_planners_hit() {
    use flatland_core::plan::hop::plan_hops_warm_hit;
    let mut hits = 0;
    for c in &hop_flat(5, 3, 3) {
        assert_eq!(plan_hops_warm_hit(&c.request, &mut || false).unwrap(), None);
        let p = plan_hops(&c.request).unwrap();
        let next = hop_perturbed(&c.request, &p, 0.001, 0.1, 1.0);
        let full = plan_hops(&next).unwrap();
        match plan_hops_warm_hit(&next, &mut || false).unwrap() {
            Some(hit) => {
                hits += 1;
                assert_eq!(hit, full);
            }
            None => assert_ne!(full.warm, flatland_core::plan::WarmOutcome::Hit),
        }
    }
    assert!(hits >= 4, "{hits} of 5 warm hits");
}

#[test]
fn real_sin_cos_derivative() {
    let x = Dual::<1>::var(0.3, 0);
    let (s, c) = x.sin_cos();
    assert!((s.eps[0] - 0.3f64.cos()).abs() < 1e-15);
    assert!((c.eps[0] + 0.3f64.sin()).abs() < 1e-15);
    assert_eq!(s.re(), 0.3f64.sin());
}

/// With a hip offset and the body upright and not spinning, the foot's
/// crossing of the top falls exactly at an end of the touchdown search's
/// window (d cos phi = d); it used to be missed (NoStone) for any leg
/// angle but 0. The touchdown must agree with the d = 0 body shifted by d.
#[test]
fn an_upright_body_with_a_hip_offset_lands() {
    for d in [2.0, -2.0] {
        let p = HopperParamsSpec {
            hip_offset: d,
            ..HopperParamsSpec::default()
        }
        .validate()
        .unwrap();
        let z = BodyState::from_array([0.0, 30.0, 0.0, 8.0, 0.0, 0.0]);
        for alpha in [-0.3, 0.03, 0.1, 0.5] {
            let t = simulate_hops(&p, &Terrain::flat(), &z, &[alpha, 1.0]).unwrap();
            // The hip is d above the CoM: the CoM falls to L cos alpha - d.
            let drop = 30.0 - (10.0 * f64::cos(alpha) - d);
            let want = (2.0 * drop / 85.5).sqrt();
            assert!(
                close(t.hops[0].time, want, 1e-9),
                "d {d} alpha {alpha}: {t:?}"
            );
        }
    }
}

/// The swing limit: between two hops the leg sweeps from the angle it
/// landed at to the next; at a low apex a sweep through the vertical digs
/// the foot into the stone below, one that keeps to one side does not.
#[test]
fn a_leg_that_cannot_swing_clear_between_hops_is_a_violation() {
    use flatland_core::hopper::{HopLimitsSpec, HopViolation, swing_gap};
    // The sweep's lowest point: the vertical across signs, else the
    // smaller |angle|.
    assert!((swing_gap(10.0, -0.3, 0.2, 12.0) - 2.0).abs() < 1e-12);
    assert!((swing_gap(10.0, 0.3, 0.5, 12.0) - (12.0 - 10.0 * 0.3f64.cos())).abs() < 1e-12);
    let p = HopperParams::default();
    let terrain = Terrain::flat();
    let z0 = BodyState::from_array([0.0, 13.0, 0.0, 0.0, 0.0, 0.0]);
    // A low hop (the hip 10.9 cm above the ground at the apex after the
    // first): through the vertical the foot passes 0.9 cm above it, inside
    // the 1 cm clearance.
    let low = simulate_hops(&p, &terrain, &z0, &[-0.2, 0.65, 0.2, 0.65]).unwrap();
    let room = low.hops[1].swing_room;
    assert!(room > 10.0 && room < 11.0, "{room}");
    let limits = HopLimitsSpec::default().validate().unwrap();
    let v = limits.violations(&low.hops, &p, None);
    assert!(
        v.iter()
            .any(|x| matches!(x, HopViolation::Swing { hop: 2, value, .. } if *value < 1.0)),
        "{v:?}"
    );
    // The same first hop, the leg kept behind for the second: the sweep
    // goes no lower than the first hop's angle, 1.1 cm above the ground.
    let side = simulate_hops(&p, &terrain, &z0, &[-0.2, 0.65, -0.3, 0.65]).unwrap();
    let v = limits.violations(&side.hops, &p, None);
    assert!(
        !v.iter().any(|x| matches!(x, HopViolation::Swing { .. })),
        "{v:?}"
    );
    // A clearance of zero takes the low hop: its sweep stays above.
    let zero = HopLimitsSpec {
        swing_clearance: 0.0,
        ..HopLimitsSpec::default()
    }
    .validate()
    .unwrap();
    assert!(
        !zero
            .violations(&low.hops, &p, None)
            .iter()
            .any(|x| matches!(x, HopViolation::Swing { .. }))
    );
    assert!(
        HopLimitsSpec {
            swing_clearance: -1.0,
            ..HopLimitsSpec::default()
        }
        .validate()
        .is_err()
    );
}
