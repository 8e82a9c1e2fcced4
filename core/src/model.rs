//! The forward batting model of paper section 2: ballistic flight, the
//! batter's angle at impact, the contact-frame transform and the impact.
//!
//! Frames: F_w is the world frame at the batter pivot; F_c is attached to
//! the batter at the contact, x_c along the batter and y_c its normal toward
//! the disk. With the batter at angle theta turning at thetad,
//!
//! ```text
//! v_in_contact   = Rot(-theta) (v - thetad k x p),   phid_c = phid - thetad
//! v_in_world     = Rot(theta) v_in_contact + thetad k x p
//! ```
//!
//! where p = (x, y) is the disk centre in F_w: the velocity relative to the
//! batter's own material point under the disk centre. This is the paper's
//! transform read with r_xc, r_yc = (x, y) (see DESIGN.md: with r = (0, R)
//! in the transform the Figure 9 table does not reproduce); the impulse
//! equations use r = (0, R) as section 2.3 says.
//!
//! The batter's sine and cosine follow from the geometry without trig: with
//! d^2 = x^2 + y^2 and L = sqrt(d^2 - (R+h)^2) the distance from the pivot to
//! the contact along the batter, the disk centre is L b + (R+h) n for the
//! batter direction b = (cos, sin) and normal n = (-sin, cos), so
//! cos = (L x + (R+h) y) / d^2 and sin = (L y - (R+h) x) / d^2. This is the
//! paper's theta = atan2(y, x) - atan2(R + h, L).

use crate::impact::{ContactMode, ImpactError};
use crate::params::Params;
use crate::real::Real;
use crate::state::DiskState;

/// Why the model cannot evaluate a state and controls. Bats and flights
/// are numbered from 1, as in the paper.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A state component or control is NaN or infinite.
    #[error("{what} is not a finite number")]
    NonFinite {
        /// Which input.
        what: Input,
    },
    /// A flight time is zero or negative.
    #[error("flight {flight} lasts {value} s; flight times must be > 0")]
    NonPositiveFlight {
        /// Which flight, from 1.
        flight: usize,
        /// The time given, s.
        value: f64,
    },
    /// The controls do not have the shape (t1, w1, ..., tN, wN, tN+1), N >= 1.
    #[error("controls must be t1,w1,...,tN,wN,tN+1 (an odd count >= 3), got {len} numbers")]
    ControlsShape {
        /// How many numbers were given.
        len: usize,
    },
    /// At a bat the disk centre is within R + h of the pivot: no batter
    /// angle puts the batter's surface tangent to the disk.
    #[error(
        "at bat {bat} the disk centre is {distance:.4} cm from the pivot, within R + h = {standoff} cm"
    )]
    InsideBatter {
        /// Which bat, from 1.
        bat: usize,
        /// Distance of the disk centre from the pivot, cm.
        distance: f64,
        /// R + h, cm.
        standoff: f64,
    },
    /// At a bat the disk is not moving toward the batter's surface.
    #[error(
        "at bat {bat} the disk is not approaching the batter (normal velocity {normal_velocity:.6} cm/s >= 0)"
    )]
    NotApproaching {
        /// Which bat, from 1.
        bat: usize,
        /// Normal velocity of the contact point relative to the batter, cm/s.
        normal_velocity: f64,
    },
    /// Frictional jam at a bat (never for a disk).
    #[error("at bat {bat} the impact jams (sliding friction prevents compression from ending)")]
    Jam {
        /// Which bat, from 1.
        bat: usize,
    },
}

/// Names an input in [`ModelError::NonFinite`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Input {
    /// Component `i` (0-based: x, y, phi, xd, yd, phid) of the initial state.
    State(usize),
    /// Control number `i`, 1-based as in (t1, w1, t2, ...).
    Control(usize),
}

impl core::fmt::Display for Input {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        const NAMES: [&str; 6] = ["x", "y", "phi", "xd", "yd", "phid"];
        match *self {
            Input::State(i) => write!(f, "state component {}", NAMES.get(i).unwrap_or(&"?")),
            Input::Control(i) => write!(f, "control {i}"),
        }
    }
}

impl ModelError {
    fn at_bat(e: ImpactError, bat: usize) -> Self {
        match e {
            ImpactError::NotApproaching { normal_velocity } => Self::NotApproaching {
                bat,
                normal_velocity,
            },
            ImpactError::Jam => Self::Jam { bat },
        }
    }
}

/// The disk's state after a ballistic flight of `t` seconds (section 2.2.1).
///
/// ```
/// use flatland_core::{flight, DiskState, Params};
/// let z = flight(&Params::paper(), &DiskState::from_array([0.0, 10.0, 0.0, 1.0, 0.0, 2.0]), 1.0);
/// assert_eq!(z.to_array(), [1.0, 10.0 - 42.75, 2.0, 1.0, -85.5, 2.0]);
/// ```
#[inline(always)]
pub fn flight<T: Real>(params: &Params, z: &DiskState<T>, t: T) -> DiskState<T> {
    z.ballistic(params.gravity(), t)
}

/// Where the batter must be to touch a disk centred at (x, y).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatterPose<T> {
    /// cos theta.
    pub cos: T,
    /// sin theta.
    pub sin: T,
    /// Distance from the pivot to the contact point along the batter, cm.
    pub reach: T,
}

impl<T: Real> BatterPose<T> {
    /// The batter angle theta, rad, in (-pi, pi]. Uses atan2: for reports.
    pub fn theta(&self) -> f64 {
        self.sin.re().atan2(self.cos.re())
    }
}

/// The batter pose that touches a disk centred at (x, y), or `None` when the
/// centre is within R + h of the pivot (or exactly at R + h, where the pose
/// degenerates).
///
/// ```
/// use flatland_core::{batter_pose, Params};
/// let p = Params::paper();
/// let pose = batter_pose(&p, 40.0_f64, 6.0).unwrap();
/// let paper = 6.0_f64.atan2(40.0) - 6.0_f64.atan2((40.0_f64 * 40.0 + 36.0 - 36.0).sqrt());
/// assert!((pose.theta() - paper).abs() < 1e-12);
/// assert!(batter_pose(&p, 3.0_f64, 4.0).is_none());
/// ```
#[inline(always)]
pub fn batter_pose<T: Real>(params: &Params, x: T, y: T) -> Option<BatterPose<T>> {
    let d2 = x * x + y * y;
    let l2 = d2 - params.standoff_sq();
    // Written so that NaN falls through to None as well.
    if !(l2.re() > 0.0) {
        return None;
    }
    let reach = l2.sqrt();
    let inv_d2 = d2.recip();
    let rh = params.standoff();
    Some(BatterPose {
        cos: (reach * x + y * rh) * inv_d2,
        sin: (reach * y - x * rh) * inv_d2,
        reach,
    })
}

/// One bat: where and how the disk met the batter, and what came of it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Impact<T = f64> {
    /// Time of the impact since t = 0 of the plan, s.
    pub time: T,
    /// Batter angular velocity at impact, rad/s (a control).
    pub theta_dot: T,
    /// Batter pose at impact.
    pub pose: BatterPose<T>,
    /// Disk state just before the impact, F_w.
    pub pre: DiskState<T>,
    /// Disk state just after the impact, F_w.
    pub post: DiskState<T>,
    /// Impulse (P_x, P_y) in F_c, unit mass so cm/s.
    pub impulse: [T; 2],
    /// Slip mode at separation.
    pub mode: ContactMode,
}

impl<T: Real> Impact<T> {
    /// Batter angle at impact, rad.
    pub fn theta(&self) -> f64 {
        self.pose.theta()
    }
    /// The value part of every field.
    pub fn re(&self) -> Impact<f64> {
        Impact {
            time: self.time.re(),
            theta_dot: self.theta_dot.re(),
            pose: BatterPose {
                cos: self.pose.cos.re(),
                sin: self.pose.sin.re(),
                reach: self.pose.reach.re(),
            },
            pre: self.pre.re(),
            post: self.post.re(),
            impulse: self.impulse.map(Real::re),
            mode: self.mode,
        }
    }
}

/// Bat the disk in state `pre` (at the moment of contact) with the batter
/// turning at `theta_dot` (section 2.2.2). `bat` numbers the bat in errors.
#[inline(always)]
pub fn bat<T: Real>(
    params: &Params,
    pre: &DiskState<T>,
    theta_dot: T,
    bat: usize,
) -> Result<BatOutcome<T>, ModelError> {
    let Some(pose) = batter_pose(params, pre.x, pre.y) else {
        return Err(ModelError::InsideBatter {
            bat,
            distance: (pre.x.re().powi(2) + pre.y.re().powi(2)).sqrt(),
            standoff: params.standoff(),
        });
    };
    let (c, s) = (pose.cos, pose.sin);
    // Velocity relative to the batter's material point under the centre:
    // v - thetad k x p = (xd + thetad y, yd - thetad x).
    let rel_x = pre.xd + theta_dot * pre.y;
    let rel_y = pre.yd - theta_dot * pre.x;
    let v_in_contact = [c * rel_x + s * rel_y, c * rel_y - s * rel_x];
    let w_in_contact = pre.phid - theta_dot;
    let out = params
        .contact()
        .impact(
            v_in_contact,
            w_in_contact,
            params.restitution(),
            params.friction(),
        )
        .map_err(|e| ModelError::at_bat(e, bat))?;
    let [vcx, vcy] = out.velocity;
    let post = DiskState {
        x: pre.x,
        y: pre.y,
        phi: pre.phi,
        xd: c * vcx - s * vcy - theta_dot * pre.y,
        yd: s * vcx + c * vcy + theta_dot * pre.x,
        phid: out.angular_velocity + theta_dot,
    };
    Ok(BatOutcome {
        pose,
        post,
        impulse: out.impulse,
        mode: out.mode,
    })
}

/// What [`bat`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatOutcome<T> {
    /// Batter pose at contact.
    pub pose: BatterPose<T>,
    /// Disk state just after the impact, F_w.
    pub post: DiskState<T>,
    /// Impulse (P_x, P_y) in F_c.
    pub impulse: [T; 2],
    /// Slip mode at separation.
    pub mode: ContactMode,
}

/// The controls of an N-bat: flight time to each bat, the batter's angular
/// velocity at it, and the final flight, u = (t1, w1, ..., tN, wN, tN+1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controls<T, const N: usize> {
    /// (flight time since the previous event s, batter velocity rad/s) per bat.
    pub bats: [(T, T); N],
    /// Flight after the last bat, s.
    pub final_flight: T,
}

impl<T: Real, const N: usize> Controls<T, N> {
    /// From the flat form (t1, w1, ..., tN, wN, tN+1); `None` unless the
    /// slice has exactly 2N + 1 numbers.
    pub fn from_slice(u: &[T]) -> Option<Self> {
        if u.len() != 2 * N + 1 {
            return None;
        }
        let mut bats = [(T::cst(0.0), T::cst(0.0)); N];
        for (i, b) in bats.iter_mut().enumerate() {
            *b = (u[2 * i], u[2 * i + 1]);
        }
        Some(Self {
            bats,
            final_flight: u[2 * N],
        })
    }
    /// Write the flat form into `out` (length 2N + 1).
    pub fn write_flat(&self, out: &mut [T]) {
        for (i, &(t, w)) in self.bats.iter().enumerate() {
            out[2 * i] = t;
            out[2 * i + 1] = w;
        }
        out[2 * N] = self.final_flight;
    }
}

/// The result of a forward map: each impact, and the final state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forward<T, const N: usize> {
    /// The N impacts in order.
    pub impacts: [Impact<T>; N],
    /// z_f, the state after the final flight.
    pub final_state: DiskState<T>,
}

#[inline(always)]
fn check_state(z0: &[f64; 6]) -> Result<(), ModelError> {
    for (i, v) in z0.iter().enumerate() {
        if !v.is_finite() {
            return Err(ModelError::NonFinite {
                what: Input::State(i),
            });
        }
    }
    Ok(())
}

/// Control `i` (0-based in the flat vector; even indices are flight times).
#[inline(always)]
fn check_control(i: usize, v: f64) -> Result<(), ModelError> {
    if !v.is_finite() {
        return Err(ModelError::NonFinite {
            what: Input::Control(i + 1),
        });
    }
    if i % 2 == 0 && v <= 0.0 {
        return Err(ModelError::NonPositiveFlight {
            flight: i / 2 + 1,
            value: v,
        });
    }
    Ok(())
}

#[inline(always)]
fn step<T: Real>(
    params: &Params,
    z: &DiskState<T>,
    now: T,
    t: T,
    w: T,
    index: usize,
) -> Result<Impact<T>, ModelError> {
    let pre = flight(params, z, t);
    let BatOutcome {
        pose,
        post,
        impulse,
        mode,
    } = bat(params, &pre, w, index)?;
    Ok(Impact {
        time: now + t,
        theta_dot: w,
        pose,
        pre,
        post,
        impulse,
        mode,
    })
}

/// The N-bat forward map z_f = f(z0, u) (section 1.2), with every impact.
/// The one-bat is `N = 1`, the three-bat `N = 3`. Allocation-free.
///
/// ```
/// use flatland_core::{forward, Controls, DiskState, Params};
/// let z0 = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
/// let u = Controls::<f64, 3>::from_slice(&[1.189, 0.70019, 2.521, -0.27374, 1.278, 0.50980, 0.87]).unwrap();
/// let out = forward(&Params::paper(), &z0, &u).unwrap();
/// assert!((out.impacts[0].theta() + 0.0580).abs() < 1e-3);
/// assert!((out.final_state.x - 35.0).abs() < 1.0);
/// ```
#[inline]
pub fn forward<T: Real, const N: usize>(
    params: &Params,
    z0: &DiskState<T>,
    u: &Controls<T, N>,
) -> Result<Forward<T, N>, ModelError> {
    let mut impacts = [Impact::default(); N];
    let final_state = forward_each(params, z0, u, |i, imp| impacts[i] = *imp)?;
    Ok(Forward {
        impacts,
        final_state,
    })
}

/// The forward map of [`forward`], handing each impact to `visit` as it
/// happens instead of keeping them, and returning z_f. The optimiser's
/// derivative pass uses it: there an array of N dual-number impacts (1.2 kB
/// each for a three-bat) cost more to clear and copy than the margins that
/// read them.
#[inline]
pub fn forward_each<T: Real, const N: usize>(
    params: &Params,
    z0: &DiskState<T>,
    u: &Controls<T, N>,
    mut visit: impl FnMut(usize, &Impact<T>),
) -> Result<DiskState<T>, ModelError> {
    check_state(&z0.re().to_array())?;
    for (i, &(t, w)) in u.bats.iter().enumerate() {
        check_control(2 * i, t.re())?;
        check_control(2 * i + 1, w.re())?;
    }
    check_control(2 * N, u.final_flight.re())?;
    let mut z = *z0;
    let mut now = T::cst(0.0);
    for (i, &(t, w)) in u.bats.iter().enumerate() {
        let imp = step(params, &z, now, t, w, i + 1)?;
        now = imp.time;
        z = imp.post;
        visit(i, &imp);
    }
    Ok(flight(params, &z, u.final_flight))
}

/// A trajectory of any number of bats, for callers that do not know N at
/// compile time (the CLI, the wire).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Each impact in order.
    pub impacts: Vec<Impact<f64>>,
    /// z_f.
    pub final_state: DiskState<f64>,
    /// Total duration, s (the sum of the flight times).
    pub duration: f64,
}

/// The forward map for a flat control vector (t1, w1, ..., tN, wN, tN+1)
/// of any N >= 1. Same model as [`forward`]; allocates the impact list.
pub fn simulate(params: &Params, z0: &DiskState<f64>, u: &[f64]) -> Result<Trajectory, ModelError> {
    if u.len() < 3 || u.len() % 2 == 0 {
        return Err(ModelError::ControlsShape { len: u.len() });
    }
    check_state(&z0.to_array())?;
    for (i, &v) in u.iter().enumerate() {
        check_control(i, v)?;
    }
    let n = u.len() / 2;
    let mut impacts = Vec::with_capacity(n);
    let mut z = *z0;
    let mut now = 0.0;
    for i in 0..n {
        let imp = step(params, &z, now, u[2 * i], u[2 * i + 1], i + 1)?;
        now = imp.time;
        z = imp.post;
        impacts.push(imp);
    }
    let t_final = u[2 * n];
    Ok(Trajectory {
        impacts,
        final_state: flight(params, &z, t_final),
        duration: now + t_final,
    })
}

/// The state at time `t` (s, since t = 0) along a simulated trajectory:
/// flight from the last impact before `t`. For plotting and simulators.
pub fn state_at(params: &Params, z0: &DiskState<f64>, traj: &Trajectory, t: f64) -> DiskState<f64> {
    let last = traj.impacts.iter().rev().find(|imp| imp.time <= t);
    match last {
        Some(imp) => flight(params, &imp.post, t - imp.time),
        None => flight(params, z0, t),
    }
}
