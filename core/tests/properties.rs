//! Physics invariants of the impact and the forward maps, over random
//! states, batter velocities and parameters.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::{
    BatOutcome, ContactGeometry, ContactMode, Controls, DiskState, Params, ParamsSpec, bat, forward,
};
use proptest::prelude::*;

/// Random valid parameters: any disk-like body (uniform disk up to a ring),
/// any restitution in (0, 1], friction from none to very rough.
fn params() -> impl Strategy<Value = Params> {
    (
        -200.0..-10.0_f64,
        0.5..8.0_f64,
        0.1..1.0_f64,
        0.0..5.0_f64,
        0.05..=1.0_f64,
        prop_oneof![Just(0.0), 0.0..1.5_f64],
    )
        .prop_map(|(g, r, gyr, h, e, mu)| {
            ParamsSpec {
                gravity: g,
                radius: r,
                gyration_sq: Some(gyr * r * r),
                batter_offset: h,
                restitution: e,
                friction: mu,
            }
            .validate()
            .unwrap()
        })
}

/// A pre-impact state somewhere the batter could meet it.
fn pre_state() -> impl Strategy<Value = DiskState> {
    (
        15.0..65.0_f64,
        -10.0..60.0_f64,
        -6.0..6.0_f64,
        -60.0..60.0_f64,
        -120.0..40.0_f64,
        -30.0..30.0_f64,
    )
        .prop_map(|(x, y, phi, xd, yd, phid)| DiskState {
            x,
            y,
            phi,
            xd,
            yd,
            phid,
        })
}

/// Velocity (v, w) of the disk relative to the batter, in F_c, computed here
/// independently of the model: v_c = Rot(-theta)(v - thetad k x p).
fn in_contact(z: &DiskState, cos: f64, sin: f64, thetad: f64) -> ([f64; 2], f64) {
    let (a, b) = (z.xd + thetad * z.y, z.yd - thetad * z.x);
    ([cos * a + sin * b, -sin * a + cos * b], z.phid - thetad)
}

fn energy(rho2: f64, v: [f64; 2], w: f64) -> f64 {
    0.5 * (v[0] * v[0] + v[1] * v[1]) + 0.5 * rho2 * w * w
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, max_global_rejects: 100_000, ..ProptestConfig::default() })]

    #[test]
    fn energy_in_the_batter_frame_never_increases(p in params(), z in pre_state(), thetad in -0.5..3.0_f64) {
        let Ok(BatOutcome { pose, post, .. }) = bat(&p, &z, thetad, 1) else { return Err(TestCaseError::reject("no impact")) };
        let (v0, w0) = in_contact(&z, pose.cos, pose.sin, thetad);
        let (v1, w1) = in_contact(&post, pose.cos, pose.sin, thetad);
        let (e0, e1) = (energy(p.gyration_sq(), v0, w0), energy(p.gyration_sq(), v1, w1));
        prop_assert!(e1 <= e0 * (1.0 + 1e-12) + 1e-12, "energy rose {e0} -> {e1}");
        // And the disk leaves the batter: normal velocity after >= 0.
        prop_assert!(v1[1] >= -1e-9 * (1.0 + v0[1].abs()));
    }

    #[test]
    fn frictionless_bat_is_newtons_law(mut p in params(), z in pre_state(), thetad in -0.5..3.0_f64) {
        p = ParamsSpec { friction: 0.0, ..p.spec() }.validate().unwrap();
        let Ok(BatOutcome { pose, post, .. }) = bat(&p, &z, thetad, 1) else { return Err(TestCaseError::reject("no impact")) };
        let (v0, w0) = in_contact(&z, pose.cos, pose.sin, thetad);
        let (v1, w1) = in_contact(&post, pose.cos, pose.sin, thetad);
        let tol = 1e-9 * (1.0 + v0[0].abs() + v0[1].abs());
        prop_assert!((v1[1] + p.restitution() * v0[1]).abs() < tol, "normal {} vs -e {}", v1[1], v0[1]);
        prop_assert!((v1[0] - v0[0]).abs() < tol);
        prop_assert!((w1 - w0).abs() < tol);
    }

    #[test]
    fn sticking_leaves_no_slip_and_sliding_opposes_it(p in params(), z in pre_state(), thetad in -0.5..3.0_f64) {
        let Ok(BatOutcome { pose, post, impulse, mode }) = bat(&p, &z, thetad, 1) else { return Err(TestCaseError::reject("no impact")) };
        let geom = p.contact();
        let (v0, w0) = in_contact(&z, pose.cos, pose.sin, thetad);
        let (v1, w1) = in_contact(&post, pose.cos, pose.sin, thetad);
        let slip0 = geom.contact_velocity(v0, w0)[0];
        let slip1 = geom.contact_velocity(v1, w1)[0];
        let tol = 1e-9 * (1.0 + v0[0].abs() + v0[1].abs() + w0.abs() * p.radius());
        // The impulse always lies inside the friction cone.
        prop_assert!(impulse[1] > 0.0);
        prop_assert!(impulse[0].abs() <= p.friction() * impulse[1] + tol);
        match mode {
            ContactMode::Stick => prop_assert!(slip1.abs() < tol, "slip {slip1} after sticking"),
            ContactMode::Slide => {
                // Friction on the cone's edge, against the slip, which never reverses.
                prop_assert!((impulse[0] + slip0.signum() * p.friction() * impulse[1]).abs() < tol);
                prop_assert!(slip1 * slip0 >= -tol * tol, "slip reversed {slip0} -> {slip1}");
            }
            ContactMode::ReverseSlide => prop_assert!(false, "a disk never reverses"),
        }
    }

    #[test]
    fn any_body_frictionless_is_newton_and_loses_energy(
        rx in -5.0..5.0_f64, ry in 0.1..5.0_f64, rho2 in 0.1..20.0_f64,
        vx in -30.0..30.0_f64, vy in -30.0..30.0_f64, w in -10.0..10.0_f64, e in 0.05..=1.0_f64,
    ) {
        let g = ContactGeometry::new([rx, ry], rho2);
        let c0 = g.contact_velocity([vx, vy], w);
        prop_assume!(c0[1] < -1e-6);
        let out = g.impact([vx, vy], w, e, 0.0).unwrap();
        let c1 = g.contact_velocity(out.velocity, out.angular_velocity);
        let tol = 1e-9 * (1.0 + c0[0].abs() + c0[1].abs());
        prop_assert!((c1[1] + e * c0[1]).abs() < tol);
        prop_assert!(g.kinetic_energy(out.velocity, out.angular_velocity) <= g.kinetic_energy([vx, vy], w) * (1.0 + 1e-12));
    }

    #[test]
    fn any_body_sticking_has_zero_slip(
        rx in -5.0..5.0_f64, ry in 0.1..5.0_f64, rho2 in 0.1..20.0_f64,
        vx in -30.0..30.0_f64, vy in -30.0..30.0_f64, w in -10.0..10.0_f64,
        e in 0.05..=1.0_f64, mu in 0.0..2.0_f64,
    ) {
        let g = ContactGeometry::new([rx, ry], rho2);
        let c0 = g.contact_velocity([vx, vy], w);
        prop_assume!(c0[1] < -1e-6);
        let Ok(out) = g.impact([vx, vy], w, e, mu) else { return Err(TestCaseError::reject("jam")) };
        let c1 = g.contact_velocity(out.velocity, out.angular_velocity);
        let tol = 1e-9 * (1.0 + c0[0].abs() + c0[1].abs());
        prop_assert!(c1[1] >= -tol, "still approaching after impact: {c1:?}");
        if out.mode == ContactMode::Stick {
            prop_assert!(c1[0].abs() < tol);
        }
    }

    #[test]
    fn n_one_bats_compose_to_the_n_bat(
        p in params(),
        z0 in (20.0..55.0_f64, 20.0..60.0_f64, -3.0..3.0_f64, -10.0..10.0_f64, -10.0..25.0_f64, -10.0..10.0_f64),
        u in prop::array::uniform7(0.0..1.0_f64),
        split in (0.01..0.99_f64, 0.01..0.99_f64),
    ) {
        let z0 = DiskState::from_array([z0.0, z0.1, z0.2, z0.3, z0.4, z0.5]);
        let flight = |s: f64| 0.2 + 1.5 * s;
        let rate = |s: f64| -0.4 + 3.2 * s;
        let u3 = [flight(u[0]), rate(u[1]), flight(u[2]), rate(u[3]), flight(u[4]), rate(u[5]), flight(u[6])];
        let Ok(three) = forward(&p, &z0, &Controls::<f64, 3>::from_slice(&u3).unwrap()) else {
            return Err(TestCaseError::reject("no impact"));
        };
        let (a, b) = split;
        let one = |z: &DiskState, t: f64, w: f64, t2: f64| {
            forward(&p, z, &Controls::<f64, 1> { bats: [(t, w)], final_flight: t2 }).unwrap().final_state
        };
        let z1 = one(&z0, u3[0], u3[1], a * u3[2]);
        let z2 = one(&z1, (1.0 - a) * u3[2], u3[3], b * u3[4]);
        let z3 = one(&z2, (1.0 - b) * u3[4], u3[5], u3[6]);
        let (x, y) = (z3.to_array(), three.final_state.to_array());
        for i in 0..6 {
            prop_assert!((x[i] - y[i]).abs() <= 1e-8 * (1.0 + y[i].abs()), "component {i}: {} vs {}", x[i], y[i]);
        }
        // And the dynamic-N path agrees bit for bit with the const-N one.
        let traj = flatland_core::simulate(&p, &z0, &u3).unwrap();
        prop_assert_eq!(traj.final_state, three.final_state);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 5000, ..ProptestConfig::default() })]

    /// The disk's closed form is the general impulse walk, exactly.
    #[test]
    fn disk_closed_form_equals_the_general_walk(
        r in 0.5..8.0_f64, gyr in 0.1..1.0_f64,
        vx in -50.0..50.0_f64, vy in -50.0..-0.01_f64, w in -20.0..20.0_f64,
        e in 0.05..=1.0_f64, mu in prop_oneof![Just(0.0), 0.0..2.0_f64],
    ) {
        let g = ContactGeometry::disk(r, gyr * r * r);
        let fast = g.impact([vx, vy], w, e, mu).unwrap();
        let walk = g.impact_general([vx, vy], w, e, mu).unwrap();
        let tol = 1e-9 * (1.0 + vx.abs() + vy.abs() + w.abs() * r);
        prop_assert_eq!(fast.mode, walk.mode);
        for (a, b) in fast.velocity.iter().chain(&fast.impulse).zip(walk.velocity.iter().chain(&walk.impulse)) {
            prop_assert!((a - b).abs() < tol, "{fast:?} vs {walk:?}");
        }
        prop_assert!((fast.angular_velocity - walk.angular_velocity).abs() < tol / r);
    }
}
