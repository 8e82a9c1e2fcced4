//! The bow-leg hopper's forward map (DESIGN.md, "The hopper"), generic over
//! [`Real`] so that the planner gets exact derivatives, through the
//! touchdown time included.
//!
//! One hop, from a state z (the given one, or the liftoff of the hop before):
//!
//! 1. Flight to the apex (yd = 0), where the leg is set at alpha (world
//!    frame, from the downward vertical, positive toward +x). If the body is
//!    already falling (yd <= 0) the leg is set at z itself. The foot, at
//!    hip + L (sin alpha, -cos alpha), must then be above the top of any
//!    stone under it, or the hop is refused ([`HopError::LegBlocked`]).
//!    The leg keeps its world angle while the body falls (the leg servo
//!    holds it against the body's spin: a bow leg is light).
//! 2. Touchdown: the first time the foot comes down onto a stone's top
//!    (foot height = top while falling, foot x on the top, edges included);
//!    the stones' sides are ignored. With d = 0 the foot falls on a
//!    parabola and the time is the falling root of a quadratic, in closed
//!    form. With d != 0 the foot's height is y(t) + d cos phi(t) - L cos
//!    alpha: the root is found in f64 (bracketed scan, bisection, Newton),
//!    and its derivatives come from the implicit function theorem, which is
//!    one Newton step taken in the scalar type from the f64 root:
//!    t = t0 - F(t0) / F'(t0) has value t0 and derivative -F_p / F_t.
//! 3. Stance is an impulse lambda n along the leg, n = (-sin alpha,
//!    cos alpha), through a torque-free hip: with b = hip - CoM and c the
//!    hip's velocity, c_n = c . n < 0 (the leg compresses), K_nn = 1 +
//!    (b x n)^2 / rho^2, lambda = -(1 + e) c_n / K_nn; v+ = v + lambda n,
//!    phid+ = phid + lambda (b x n) / rho^2. Position does not change. The
//!    foot holds iff |tan alpha| <= mu: that is a limit
//!    ([`super::HopViolation::Slip`]), not a model refusal, so the model
//!    can still say where a slipping hop would go.
//! 4. The body must rise after the hop (yd+ > 0), or there is no apex to set
//!    the next leg at, nor to end the plan at ([`HopError::NoApex`]).
//!
//! A plan ends at the apex after its last hop.

use super::params::HopperParams;
use super::terrain::Terrain;
use crate::model::Input;
use crate::real::Real;
use crate::state::DiskState;

/// The hopper body's centre-of-mass state z = (x, y, phi, xd, yd, phid),
/// the same six numbers and frame as the disk's.
pub type BodyState<T = f64> = DiskState<T>;

/// The most hops one plan may have.
pub const MAX_HOPS: usize = 6;

/// Why the hopper model cannot evaluate a state and controls. Hops are
/// numbered from 1.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HopError {
    /// A state component or control is NaN or infinite.
    #[error("{what} is not a finite number")]
    NonFinite {
        /// Which input.
        what: Input,
    },
    /// The controls do not have the shape (alpha_1, e_1, ..., alpha_N, e_N).
    #[error(
        "hopper controls must be alpha1,e1,...,alphaN,eN (an even count >= 2), got {len} numbers"
    )]
    ControlsShape {
        /// How many numbers were given.
        len: usize,
    },
    /// When the leg is set, its foot is at or below the top of the stone
    /// under it.
    #[error(
        "hop {hop}: the leg cannot be set: its foot would be at height {foot_y:.4} cm, at or below the top ({top} cm) of stone {stone} under it"
    )]
    LegBlocked {
        /// Which hop.
        hop: usize,
        /// The foot's height when set, cm.
        foot_y: f64,
        /// The stone's top, cm.
        top: f64,
        /// The stone, 0-based.
        stone: usize,
    },
    /// The foot comes down on no stone.
    #[error("hop {hop}: the foot lands on no stone")]
    NoStone {
        /// Which hop.
        hop: usize,
    },
    /// At touchdown the hip moves away from the foot along the leg.
    #[error(
        "hop {hop}: the leg is not compressing at touchdown (hip velocity along the leg {normal_velocity:.6} cm/s >= 0)"
    )]
    NotCompressing {
        /// Which hop.
        hop: usize,
        /// c . n, cm/s.
        normal_velocity: f64,
    },
    /// After the hop the body does not rise.
    #[error("hop {hop}: the body does not rise after the hop (yd = {yd:.6} cm/s): no apex")]
    NoApex {
        /// Which hop.
        hop: usize,
        /// Vertical velocity after the hop, cm/s.
        yd: f64,
    },
}

/// One hop as the model saw it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hop<T = f64> {
    /// When the leg was set (the apex before the hop), s since t = 0.
    pub set_time: T,
    /// Touchdown, s since t = 0.
    pub time: T,
    /// The flight before this touchdown, from the given state or the last
    /// liftoff, s.
    pub flight: T,
    /// Leg angle, rad.
    pub alpha: T,
    /// The leg's restitution e.
    pub restitution: T,
    /// Foot x at touchdown, cm.
    pub foot_x: T,
    /// The stone landed on, 0-based.
    pub stone: usize,
    /// The foot's distance from the nearer edge of its stone, cm (infinite
    /// on an unbounded stone).
    pub edge_distance: f64,
    /// Height of the foot when the leg was set, cm.
    pub foot_set_y: f64,
    /// The hip's height when the leg was set above the highest stone top
    /// within a leg's length of it either side, cm (infinite over none):
    /// the room the leg has to swing in (see
    /// [`super::HopViolation::Swing`]).
    pub swing_room: f64,
    /// Hip velocity along the leg at touchdown, cm/s (< 0).
    pub compression: T,
    /// The stance impulse lambda (unit mass: cm/s).
    pub impulse: T,
    /// The body just before touchdown.
    pub pre: BodyState<T>,
    /// The body just after liftoff.
    pub post: BodyState<T>,
}

impl<T: Real> Hop<T> {
    /// The value part.
    pub fn re(&self) -> Hop<f64> {
        Hop {
            set_time: self.set_time.re(),
            time: self.time.re(),
            flight: self.flight.re(),
            alpha: self.alpha.re(),
            restitution: self.restitution.re(),
            foot_x: self.foot_x.re(),
            stone: self.stone,
            edge_distance: self.edge_distance,
            foot_set_y: self.foot_set_y,
            swing_room: self.swing_room,
            compression: self.compression.re(),
            impulse: self.impulse.re(),
            pre: self.pre.re(),
            post: self.post.re(),
        }
    }
}

/// The result of [`hop_forward`]: each hop, and the apex after the last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HopForward<T, const N: usize> {
    /// The hops.
    pub hops: [Hop<T>; N],
    /// The apex after the last hop.
    pub apex: BodyState<T>,
    /// When it is reached, s since t = 0.
    pub apex_time: T,
}

/// Ballistic flight of the body for `t` s.
#[inline(always)]
pub fn body_flight<T: Real>(gravity: f64, z: &BodyState<T>, t: T) -> BodyState<T> {
    z.ballistic(gravity, t)
}

/// The hip's offset from the centre of mass, b = (-d sin phi, d cos phi).
#[inline(always)]
fn hip_offset<T: Real>(d: f64, phi: T) -> (T, T) {
    if d == 0.0 {
        return (T::cst(0.0), T::cst(0.0));
    }
    let (s, c) = phi.sin_cos();
    (s * (-d), c * d)
}

/// Foot height above `top` after falling `tau` s from the set state, and
/// its rate, in f64 (the root search's function).
#[inline(always)]
fn foot_gap(g: f64, d: f64, zs: &BodyState<f64>, cos_a: f64, top: f64, tau: f64) -> (f64, f64) {
    let (s, c) = (zs.phi + zs.phid * tau).sin_cos();
    let y = zs.y + zs.yd * tau + 0.5 * g * tau * tau + d * c - cos_a - top;
    let rate = zs.yd + g * tau - d * zs.phid * s;
    (y, rate)
}

/// The first touchdown on any stone, in f64: (tau after the set, stone).
fn touchdown(
    params: &HopperParams,
    terrain: &Terrain,
    zs: &BodyState<f64>,
    sin_a: f64,
    cos_a: f64,
    foot_set_y: f64,
) -> Option<(f64, usize)> {
    let g = params.gravity();
    let l = params.leg_length();
    let d = params.hip_offset();
    let mut best: Option<(f64, usize)> = None;
    let foot_x = |tau: f64| {
        let phi = zs.phi + zs.phid * tau;
        zs.x + zs.xd * tau - d * phi.sin() + l * sin_a
    };
    for (i, stone) in terrain.stones().iter().enumerate() {
        if d == 0.0 {
            if stone.top >= foot_set_y {
                continue;
            }
            let a = foot_set_y - stone.top;
            let b = zs.yd;
            let tau = (-b - (b * b - 2.0 * g * a).sqrt()) / g;
            if tau.is_finite()
                && stone.contains(zs.x + zs.xd * tau + l * sin_a)
                && best.is_none_or(|(t, _)| tau < t)
            {
                best = Some((tau, i));
            }
            continue;
        }
        // d != 0: the foot's height is the parabola q(tau) = y + yd tau + g
        // tau^2 / 2 - L cos alpha plus d cos phi, within d of q. A downward
        // crossing of the top lies where |q - top| <= |d|; q falls
        // monotonically (yd <= 0 at the set), so that is one window.
        let ad = d.abs();
        let q0 = zs.y - l * cos_a - stone.top;
        let fall_to = |level: f64| {
            // Falling root of q0 - level + yd tau + g tau^2 / 2 = 0.
            let a = q0 - level;
            if a <= 0.0 {
                return 0.0;
            }
            (-zs.yd - (zs.yd * zs.yd - 2.0 * g * a).sqrt()) / g
        };
        // Padded: with phi = 0 the crossing is exactly at an end (d cos phi
        // = d), and rounding there would lose it.
        let pad = 1e-9 * (1.0 + ad + q0.abs());
        let (lo, hi) = (fall_to(ad + pad), fall_to(-ad - pad));
        if !(hi > 0.0) || !hi.is_finite() {
            continue;
        }
        let span = hi - lo;
        let steps = 16 + ((zs.phid.abs() * span) / 0.2).ceil().min(4096.0) as usize;
        let gap = |tau| foot_gap(g, d, zs, l * cos_a, stone.top, tau);
        let mut t_prev = lo;
        let mut f_prev = gap(lo).0;
        for k in 1..=steps {
            let t = lo + span * k as f64 / steps as f64;
            let f = gap(t).0;
            if f_prev > 0.0 && f <= 0.0 {
                // Bisect, then polish with Newton.
                let (mut a, mut b) = (t_prev, t);
                for _ in 0..60 {
                    let m = 0.5 * (a + b);
                    if gap(m).0 > 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                    if b - a < 1e-13 {
                        break;
                    }
                }
                let mut tau = 0.5 * (a + b);
                for _ in 0..2 {
                    let (y, rate) = gap(tau);
                    if rate < 0.0 {
                        let next = tau - y / rate;
                        if next >= a - 1e-12 && next <= b + 1e-12 {
                            tau = next;
                        }
                    }
                }
                if tau > 0.0 && stone.contains(foot_x(tau)) && best.is_none_or(|(tb, _)| tau < tb) {
                    best = Some((tau, i));
                }
                if best.is_some_and(|(tb, _)| tb <= t) {
                    break;
                }
            }
            t_prev = t;
            f_prev = f;
        }
    }
    best
}

/// The stance of one touchdown.
#[derive(Debug, Clone, Copy)]
pub struct Stance<T = f64> {
    /// The body just after liftoff.
    pub post: BodyState<T>,
    /// lambda, cm/s (unit mass).
    pub impulse: T,
    /// c_n, the hip's velocity along the leg before (< 0: compressing).
    pub compression: T,
}

/// The strut impulse through a torque-free hip (DESIGN.md): the leg at
/// angle alpha (given by its sine and cosine), restitution `e`, body state
/// `pre` at touchdown. A `compression` >= 0 means the leg is not
/// compressing and the stance does not happen (the caller decides what
/// that is; [`hop_step`] refuses the hop).
#[inline]
pub fn stance<T: Real>(
    params: &HopperParams,
    pre: &BodyState<T>,
    sin_a: T,
    cos_a: T,
    e: T,
) -> Stance<T> {
    let (bx, by) = hip_offset(params.hip_offset(), pre.phi);
    let (nx, ny) = (-sin_a, cos_a);
    let cx = pre.xd - pre.phid * by;
    let cy = pre.yd + pre.phid * bx;
    let c_n = cx * nx + cy * ny;
    let rho2 = params.gyration_sq();
    let b_cross_n = bx * ny - by * nx;
    let k_nn = b_cross_n * b_cross_n * (1.0 / rho2) + 1.0;
    let lambda = -(e + 1.0) * c_n / k_nn;
    Stance {
        post: BodyState {
            xd: pre.xd + lambda * nx,
            yd: pre.yd + lambda * ny,
            phid: pre.phid + lambda * b_cross_n * (1.0 / rho2),
            ..*pre
        },
        impulse: lambda,
        compression: c_n,
    }
}

/// One hop from `z` at time `t`; `hop` numbers it from 1 for errors.
pub fn hop_step<T: Real>(
    params: &HopperParams,
    terrain: &Terrain,
    z: &BodyState<T>,
    t: T,
    alpha: T,
    e: T,
    hop: usize,
) -> Result<Hop<T>, HopError> {
    let g = params.gravity();
    let l = params.leg_length();
    let d = params.hip_offset();
    // 1. To the apex, where the leg is set (or now, if already falling).
    let (tau_a, zs) = if z.yd.re() > 0.0 {
        let ta = z.yd * (-1.0 / g);
        (ta, body_flight(g, z, ta))
    } else {
        (T::cst(0.0), *z)
    };
    let (sin_a, cos_a) = alpha.sin_cos();
    let (bx, by) = hip_offset(d, zs.phi);
    let foot_set_x = (zs.x + bx + sin_a * l).re();
    let foot_set_y = (zs.y + by - cos_a * l).re();
    let (hip_x, hip_y) = ((zs.x + bx).re(), (zs.y + by).re());
    let swing_room = hip_y - terrain.highest_within(hip_x, l);
    if let Some((stone, s)) = terrain.under(foot_set_x) {
        if !(foot_set_y > s.top) {
            return Err(HopError::LegBlocked {
                hop,
                foot_y: foot_set_y,
                top: s.top,
                stone,
            });
        }
    }
    // 2. Touchdown.
    let zs_re = zs.re();
    let (tau0, stone) = touchdown(params, terrain, &zs_re, sin_a.re(), cos_a.re(), foot_set_y)
        .ok_or(HopError::NoStone { hop })?;
    let top = terrain.stones()[stone].top;
    let tau = if d == 0.0 {
        // Falling root of (g/2) tau^2 + yd tau + (foot_y - top) = 0.
        let a = zs.y - cos_a * l - top;
        let b = zs.yd;
        (-b - (b * b - a * (2.0 * g)).sqrt()) * (1.0 / g)
    } else {
        // Implicit function theorem: one Newton step in T from the f64 root.
        let t0 = T::cst(tau0);
        let (s, c) = (zs.phi + zs.phid * t0).sin_cos();
        let f = zs.y + zs.yd * t0 + t0 * t0 * (0.5 * g) + c * d - cos_a * l - top;
        let rate = zs.yd + t0 * g - zs.phid * s * d;
        t0 - f / rate
    };
    let pre = body_flight(g, &zs, tau);
    let (bx, _) = hip_offset(d, pre.phi);
    let foot_x = pre.x + bx + sin_a * l;
    let edge_distance = terrain.stones()[stone].edge_distance(foot_x.re());
    // 3. Stance impulse along the leg, through the hip.
    let Stance {
        post,
        impulse: lambda,
        compression: c_n,
    } = stance(params, &pre, sin_a, cos_a, e);
    if !(c_n.re() < 0.0) {
        return Err(HopError::NotCompressing {
            hop,
            normal_velocity: c_n.re(),
        });
    }
    // 4. It must rise.
    if !(post.yd.re() > 0.0) {
        return Err(HopError::NoApex {
            hop,
            yd: post.yd.re(),
        });
    }
    let flight = tau_a + tau;
    Ok(Hop {
        set_time: t + tau_a,
        time: t + flight,
        flight,
        alpha,
        restitution: e,
        foot_x,
        stone,
        edge_distance,
        foot_set_y,
        swing_room,
        compression: c_n,
        impulse: lambda,
        pre,
        post,
    })
}

/// The apex after a liftoff at time `t`: (apex, its time).
#[inline]
pub fn apex_after<T: Real>(gravity: f64, post: &BodyState<T>, t: T) -> (BodyState<T>, T) {
    let ta = post.yd * (-1.0 / gravity);
    (body_flight(gravity, post, ta), t + ta)
}

/// N hops with controls (alpha_k, e_k), allocation-free.
///
/// ```
/// use flatland_core::hopper::{hop_forward, BodyState, HopperParams, Terrain};
/// let z0 = BodyState::from_array([0.0, 30.0, 0.0, 10.0, 0.0, 0.0]);
/// let out = hop_forward(&HopperParams::default(), &Terrain::flat(), &z0,
///     &[(0.1, 1.0), (0.05, 1.0), (0.0, 1.0)]).unwrap();
/// assert!((out.hops[0].time - 0.6848).abs() < 1e-4);
/// assert!((out.apex.x - -11.6819).abs() < 1e-4);
/// ```
pub fn hop_forward<T: Real, const N: usize>(
    params: &HopperParams,
    terrain: &Terrain,
    z0: &BodyState<T>,
    controls: &[(T, T); N],
) -> Result<HopForward<T, N>, HopError> {
    let mut hops = [Hop::<T>::default(); N];
    let mut z = *z0;
    let mut t = T::cst(0.0);
    for (k, &(alpha, e)) in controls.iter().enumerate() {
        let h = hop_step(params, terrain, &z, t, alpha, e, k + 1)?;
        z = h.post;
        t = h.time;
        hops[k] = h;
    }
    let (apex, apex_time) = apex_after(params.gravity(), &z, t);
    Ok(HopForward {
        hops,
        apex,
        apex_time,
    })
}

/// A hopper run of any number of hops, for the CLI and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct HopTrajectory {
    /// The hops.
    pub hops: Vec<Hop>,
    /// The apex after the last hop.
    pub apex: BodyState,
    /// When, s since t = 0.
    pub apex_time: f64,
}

/// Simulate controls (alpha_1, e_1, ..., alpha_N, e_N), N >= 1.
pub fn simulate_hops(
    params: &HopperParams,
    terrain: &Terrain,
    z0: &BodyState,
    u: &[f64],
) -> Result<HopTrajectory, HopError> {
    if u.len() < 2 || u.len() % 2 != 0 {
        return Err(HopError::ControlsShape { len: u.len() });
    }
    if let Some(i) = z0.to_array().iter().position(|v| !v.is_finite()) {
        return Err(HopError::NonFinite {
            what: Input::State(i),
        });
    }
    if let Some(i) = u.iter().position(|v| !v.is_finite()) {
        return Err(HopError::NonFinite {
            what: Input::Control(i + 1),
        });
    }
    let mut hops = Vec::with_capacity(u.len() / 2);
    let mut z = *z0;
    let mut t = 0.0;
    for (k, c) in u.chunks_exact(2).enumerate() {
        let h = hop_step(params, terrain, &z, t, c[0], c[1], k + 1)?;
        z = h.post;
        t = h.time;
        hops.push(h);
    }
    let (apex, apex_time) = apex_after(params.gravity(), &z, t);
    Ok(HopTrajectory {
        hops,
        apex,
        apex_time,
    })
}
