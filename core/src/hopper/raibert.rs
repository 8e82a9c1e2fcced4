//! A local one-hop law in the spirit of Raibert's hoppers: place the foot
//! from the speed error, thrust from the height error. A hopper controller
//! falls back to it when no plan is in hand in time.
//!
//! With the model's impulsive stance the law can be exact, not a gain to
//! tune. The strut pushes along n = (-sin alpha, cos alpha), so the
//! velocity change at touchdown, dv = lambda n, must be the difference
//! between the liftoff velocity that gives the wanted apex (forward speed
//! v, vertical speed sqrt(2 |g| (h - y_td))) and the touchdown velocity of
//! the fall. Its direction gives the leg angle, tan alpha = (xd - v) /
//! (yd+ - yd-) (the foot goes ahead of the body to slow it down, as in
//! Raibert's foot placement), and its length the impulse lambda, hence
//! e = lambda / (-c_n) - 1. The touchdown height y_td = top + L cos alpha
//! depends on alpha, so the two are iterated a few times (it converges in
//! three or four; the change of y_td with alpha is second order for small
//! alpha).
//!
//! Decision: the law takes the hip offset d into the touchdown height but
//! not into the impulse (exact for d = 0, the default; with d != 0 the
//! hip's lever arm turns part of the impulse into spin, and the apex
//! misses by a few percent of the wanted change). The
//! answer is clamped into the limits' box (|alpha|, e) and to the friction
//! cone, and says when it was: a clamped answer goes toward the goal but
//! does not reach it in one hop.

use super::{BodyState, HopLimits, HopperParams, body_flight};

/// The law's answer for the next hop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaibertHop {
    /// Leg angle, rad.
    pub alpha: f64,
    /// Restitution (cocking).
    pub restitution: f64,
    /// The wanted apex needed more than the limits or the friction allow.
    pub clamped: bool,
}

/// The next hop's (alpha, e) from `z` (rising, at the apex or falling)
/// onto a stone with top `top`, for an apex at height `want_y` (the
/// centre of mass, cm) with forward speed `want_xd` after it.
pub fn raibert_hop(
    params: &HopperParams,
    limits: &HopLimits,
    z: &BodyState,
    top: f64,
    want_y: f64,
    want_xd: f64,
) -> RaibertHop {
    let g = -params.gravity();
    let l = params.leg_length();
    let d = params.hip_offset();
    let s = limits.spec();
    let max_alpha = s.max_abs_alpha.min(params.friction().atan());
    let vertical = RaibertHop {
        alpha: 0.0,
        restitution: 1.0f64.clamp(s.min_restitution, s.max_restitution),
        clamped: true,
    };
    if !(z.to_array().iter().all(|v| v.is_finite()) && top.is_finite()) {
        return vertical;
    }
    // Where the leg is set: the apex, or now if already falling.
    let set = if z.yd > 0.0 {
        body_flight(params.gravity(), z, z.yd / g)
    } else {
        *z
    };
    let mut alpha: f64 = 0.0;
    let mut clamped = false;
    let mut lambda = 0.0;
    let mut c_n = -1.0;
    for _ in 0..5 {
        // The hip sits d above the centre of mass along the body's axis
        // (its angle at the set, the spin during the fall ignored).
        let y_td = top + l * alpha.cos() - d * set.phi.cos();
        let drop = set.y - y_td;
        if !(drop > 0.0) {
            return vertical;
        }
        let yd_minus = -(set.yd * set.yd + 2.0 * g * drop).sqrt();
        let yd_plus = (2.0 * g * (want_y - y_td).max(0.0)).sqrt();
        let (dx, dy) = (want_xd - set.xd, yd_plus - yd_minus);
        let wanted = (-dx).atan2(dy);
        alpha = wanted.clamp(-max_alpha, max_alpha);
        clamped = alpha != wanted;
        let (sa, ca) = alpha.sin_cos();
        // The impulse along n that best gives the wanted change.
        lambda = (-dx * sa + dy * ca).max(0.0);
        c_n = -set.xd * sa + yd_minus * ca;
    }
    if !(c_n < 0.0) {
        return vertical;
    }
    let wanted_e = lambda / -c_n - 1.0;
    let e = wanted_e.clamp(s.min_restitution, s.max_restitution);
    RaibertHop {
        alpha,
        restitution: e,
        clamped: clamped || e != wanted_e,
    }
}

/// Raibert's foot placement taken literally: the leg angle that puts the
/// foot down at `target_x` on a stone with top `top` (by bisection: the
/// landing point grows with alpha over the leg's range), and the e that
/// gives an apex at `want_y` after it. None when no angle in the limits
/// reaches `target_x` or the body is too low for the leg. A controller
/// that has lost its plans uses it to keep the foot on a stone.
pub fn place_foot(
    params: &HopperParams,
    limits: &HopLimits,
    z: &BodyState,
    top: f64,
    target_x: f64,
    want_y: f64,
) -> Option<RaibertHop> {
    let g = -params.gravity();
    let l = params.leg_length();
    let d = params.hip_offset();
    let s = limits.spec();
    let max_alpha = s.max_abs_alpha.min(params.friction().atan());
    if !(z.to_array().iter().all(|v| v.is_finite()) && top.is_finite() && target_x.is_finite()) {
        return None;
    }
    let set = if z.yd > 0.0 {
        body_flight(params.gravity(), z, z.yd / g)
    } else {
        *z
    };
    // Touchdown for a leg at alpha: (foot x, vertical speed before).
    let land = |alpha: f64| {
        let drop = set.y + d * set.phi.cos() - l * alpha.cos() - top;
        if !(drop > 0.0) {
            return None;
        }
        let yd = -(set.yd * set.yd + 2.0 * g * drop).sqrt();
        let t = (yd - set.yd) / -g;
        Some((set.x + set.xd * t - d * set.phi.sin() + l * alpha.sin(), yd))
    };
    let (lo, hi) = (land(-max_alpha)?, land(max_alpha)?);
    if !(lo.0 <= target_x && target_x <= hi.0) {
        return None;
    }
    let (mut a, mut b) = (-max_alpha, max_alpha);
    for _ in 0..60 {
        let m = 0.5 * (a + b);
        if land(m)?.0 < target_x {
            a = m;
        } else {
            b = m;
        }
    }
    let alpha = 0.5 * (a + b);
    let (_, yd_minus) = land(alpha)?;
    let (sa, ca) = alpha.sin_cos();
    let y_td = top + l * ca - d * set.phi.cos();
    let yd_plus = (2.0 * g * (want_y - y_td).max(0.0)).sqrt();
    let c_n = -set.xd * sa + yd_minus * ca;
    if !(c_n < 0.0) {
        return None;
    }
    let wanted_e = ((yd_plus - yd_minus) / ca) / -c_n - 1.0;
    let e = wanted_e.clamp(s.min_restitution, s.max_restitution);
    Some(RaibertHop {
        alpha,
        restitution: e,
        clamped: e != wanted_e,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::hopper::{HopperParamsSpec, Terrain, apex_after, hop_step};

    fn apex_of(params: &HopperParams, z: &BodyState, h: RaibertHop) -> BodyState {
        let hop = hop_step(params, &Terrain::flat(), z, 0.0, h.alpha, h.restitution, 1).unwrap();
        apex_after(params.gravity(), &hop.post, hop.time).0
    }

    #[test]
    fn exact_in_one_hop_when_inside_the_limits() {
        let p = HopperParams::default();
        let lim = HopLimits::default();
        // From an apex, from a rising and from a falling state.
        for z in [
            [0.0, 30.0, 0.0, 10.0, 0.0, 0.0],
            [0.0, 25.0, 0.0, 4.0, 12.0, 0.0],
            [0.0, 28.0, 0.0, -6.0, -9.0, 0.0],
        ] {
            let z = BodyState::from_array(z);
            for (want_y, want_xd) in [(30.0, 10.0), (32.0, 0.0), (27.0, -5.0)] {
                let h = raibert_hop(&p, &lim, &z, 0.0, want_y, want_xd);
                assert!(!h.clamped, "{z:?} -> {want_y} {want_xd}: {h:?}");
                let a = apex_of(&p, &z, h);
                assert!((a.y - want_y).abs() < 1e-9, "{a:?}");
                assert!((a.xd - want_xd).abs() < 1e-9, "{a:?}");
            }
        }
    }

    #[test]
    fn clamped_into_the_limits_and_toward_the_goal() {
        let p = HopperParams::default();
        let lim = HopLimits::default();
        let z = BodyState::from_array([0.0, 30.0, 0.0, 10.0, 0.0, 0.0]);
        // Stop from 10 cm/s and jump far higher: more than e = 1.3 gives.
        let h = raibert_hop(&p, &lim, &z, 0.0, 80.0, 0.0);
        assert!(h.clamped && h.restitution == 1.3);
        let a = apex_of(&p, &z, h);
        assert!(a.y > 30.0 && a.xd.abs() < 10.0, "{a:?}");
        // A speed change beyond the leg's range: alpha at its bound.
        let h = raibert_hop(&p, &lim, &z, 0.0, 30.0, 200.0);
        assert!(h.clamped && (h.alpha + 0.6).abs() < 1e-12, "{h:?}");
        // Bad input gets the vertical leg, not NaN.
        let bad = BodyState::from_array([f64::NAN, 30.0, 0.0, 0.0, 0.0, 0.0]);
        let h = raibert_hop(&p, &lim, &bad, 0.0, 30.0, 0.0);
        assert!(h.clamped && h.alpha == 0.0 && h.restitution == 1.0);
        // A body too low for the leg: the vertical leg, flagged.
        let low = BodyState::from_array([0.0, 5.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(raibert_hop(&p, &lim, &low, 0.0, 30.0, 0.0).clamped);
    }

    #[test]
    fn the_foot_goes_where_it_is_placed() {
        let p = HopperParams::default();
        let lim = HopLimits::default();
        let terrain = crate::hopper::Terrain::new(vec![crate::hopper::Stone {
            x_left: -20.0,
            x_right: 40.0,
            top: 2.0,
        }])
        .unwrap();
        let z = BodyState::from_array([0.0, 25.0, 0.0, 9.0, 10.0, 0.0]);
        for target in [5.0, 6.0, 9.0, 12.0] {
            let h = place_foot(&p, &lim, &z, 2.0, target, 30.0).unwrap();
            let hop = hop_step(&p, &terrain, &z, 0.0, h.alpha, h.restitution, 1).unwrap();
            assert!((hop.foot_x - target).abs() < 1e-9, "{target}: {hop:?}");
            let apex = apex_after(p.gravity(), &hop.post, hop.time).0;
            // Far ahead (or behind) the leg brakes (pushes) hard and wants
            // more than e = 1.3.
            assert_eq!(h.clamped, target >= 12.0, "{target}: {h:?}");
            if !h.clamped {
                assert!((apex.y - 30.0).abs() < 1e-6, "{apex:?}");
            }
        }
        // Out of the leg's reach.
        assert!(place_foot(&p, &lim, &z, 2.0, 40.0, 30.0).is_none());
        assert!(place_foot(&p, &lim, &z, 2.0, -20.0, 30.0).is_none());
    }

    #[test]
    fn with_a_hip_offset_it_is_close() {
        let p = HopperParamsSpec {
            hip_offset: 2.0,
            ..HopperParamsSpec::default()
        }
        .validate()
        .unwrap();
        let z = BodyState::from_array([0.0, 30.0, 0.0, 8.0, 0.0, 0.0]);
        let h = raibert_hop(&p, &HopLimits::default(), &z, 0.0, 30.0, 4.0);
        let a = apex_of(&p, &z, h);
        assert!(
            (a.y - 30.0).abs() < 1.5 && (a.xd - 4.0).abs() < 1.0,
            "{a:?}"
        );
    }
}
