//! The feasible region of DESIGN.md: what the rig can actually do.

use serde::{Deserialize, Serialize};

use crate::model::{BatterPose, Impact};
use crate::params::Params;
use crate::real::Real;
use crate::state::DiskState;

/// Why a set of limits was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LimitsError {
    /// A limit is NaN, or a bound that must be positive is not.
    #[error("limit {name} must be finite and > 0, got {value}")]
    NotPositive {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The batter velocity range is empty or not finite.
    #[error("batter velocity range ({min}, {max}) rad/s is empty or not finite")]
    EmptyRange {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// The table's bounds are NaN, or empty once the margin is taken off.
    #[error(
        "table [{x_min}, {x_max}] x [{y_min}, {y_max}] cm with a margin of {margin} cm leaves no room: \
         bounds must not be NaN, the margin must be finite and >= 0, and each side less the margin must be a non-empty range"
    )]
    Table {
        /// cm.
        x_min: f64,
        /// cm.
        x_max: f64,
        /// cm.
        y_min: f64,
        /// cm.
        y_max: f64,
        /// cm.
        margin: f64,
    },
}

/// The part of the table the disk's centre may cover, in the frame the plan
/// is made in (the batter's), cm: the disk is lost once its centre leaves
/// it, as the simulated table loses it. An infinite bound is no edge on
/// that side ([`TableBounds::UNBOUNDED`] is no table at all).
///
/// The default is the simulated table of the demo and the tests, seen from
/// the paper's batter at its origin: x in [-30, 120], y in [-40, 120].
/// A batter elsewhere on the table sees it through its pose
/// ([`crate::table::TablePose::bounds_to_batter`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableBounds {
    /// Left edge, cm.
    pub x_min: f64,
    /// Right edge, cm.
    pub x_max: f64,
    /// Bottom edge, cm.
    pub y_min: f64,
    /// Top edge, cm.
    pub y_max: f64,
}

impl Default for TableBounds {
    fn default() -> Self {
        Self::SIMULATED
    }
}

impl TableBounds {
    /// The simulated table, from the paper's batter at the origin.
    pub const SIMULATED: Self = Self {
        x_min: -30.0,
        x_max: 120.0,
        y_min: -40.0,
        y_max: 120.0,
    };

    /// No edges.
    pub const UNBOUNDED: Self = Self {
        x_min: f64::NEG_INFINITY,
        x_max: f64::INFINITY,
        y_min: f64::NEG_INFINITY,
        y_max: f64::INFINITY,
    };

    /// `[x_min, x_max, y_min, y_max]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.x_min, self.x_max, self.y_min, self.y_max]
    }

    /// From `[x_min, x_max, y_min, y_max]`.
    pub fn from_array([x_min, x_max, y_min, y_max]: [f64; 4]) -> Self {
        Self {
            x_min,
            x_max,
            y_min,
            y_max,
        }
    }

    /// Check bounds read from a file or the wire: no NaN, and each side a
    /// non-empty range (infinite sides allowed).
    ///
    /// ```
    /// use flatland_core::TableBounds;
    /// assert!(TableBounds::SIMULATED.validate().is_ok());
    /// assert!(TableBounds::UNBOUNDED.validate().is_ok());
    /// assert!(TableBounds { x_min: 10.0, x_max: 10.0, ..TableBounds::SIMULATED }.validate().is_err());
    /// assert!(TableBounds { y_max: f64::NAN, ..TableBounds::SIMULATED }.validate().is_err());
    /// ```
    pub fn validate(self) -> Result<Self, LimitsError> {
        self.validate_with_margin(0.0).map(|_| self)
    }

    fn validate_with_margin(&self, margin: f64) -> Result<Self, LimitsError> {
        let edges = self.shrunk(margin);
        if self.to_array().iter().any(|v| v.is_nan())
            || !(margin.is_finite() && margin >= 0.0)
            || !(edges.x_min < edges.x_max && edges.y_min < edges.y_max)
        {
            return Err(LimitsError::Table {
                x_min: self.x_min,
                x_max: self.x_max,
                y_min: self.y_min,
                y_max: self.y_max,
                margin,
            });
        }
        Ok(edges)
    }

    /// The bounds moved `margin` inward on every side.
    pub fn shrunk(&self, margin: f64) -> Self {
        Self {
            x_min: self.x_min + margin,
            x_max: self.x_max - margin,
            y_min: self.y_min + margin,
            y_max: self.y_max - margin,
        }
    }

    /// True when (x, y) is inside (edges included).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_min && x <= self.x_max && y >= self.y_min && y <= self.y_max
    }
}

/// Which edge of the table a path crosses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableEdge {
    /// x below x_min.
    Left,
    /// x above x_max.
    Right,
    /// y below y_min.
    Bottom,
    /// y above y_max: the apex of a flight batted too high.
    Top,
}

impl core::fmt::Display for TableEdge {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Left => "left",
            Self::Right => "right",
            Self::Bottom => "bottom",
            Self::Top => "top",
        })
    }
}

/// The box the disk's centre covers over a flight of `t` from `z`, in
/// closed form: `[x_lo, x_hi, y_lo, y_hi]`. x moves linearly, so its extent
/// is the flight's ends; y is a parabola opening down (`gravity` < 0), so its
/// top is the apex when the apex falls inside the flight and an end
/// otherwise, and its bottom is an end. Generic so the planner's margin
/// rows get exact derivatives (branches on the value part).
#[inline]
pub fn flight_box<T: Real>(z: &DiskState<T>, t: T, gravity: f64) -> [T; 4] {
    let end = z.ballistic(gravity, t);
    let (x_lo, x_hi) = if end.x.re() < z.x.re() {
        (end.x, z.x)
    } else {
        (z.x, end.x)
    };
    let (y_lo, y_end_hi) = if end.y.re() < z.y.re() {
        (end.y, z.y)
    } else {
        (z.y, end.y)
    };
    // Apex time yd / -g, inside (0, t) when rising at the start and falling
    // at the end.
    let y_hi = if gravity < 0.0 && z.yd.re() > 0.0 && end.yd.re() < 0.0 {
        z.y + z.yd * z.yd * (-0.5 / gravity)
    } else {
        y_end_hi
    };
    [x_lo, x_hi, y_lo, y_hi]
}

/// Limits as a user writes them, with DESIGN.md's defaults. Turn them into
/// [`Limits`] with [`LimitsSpec::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSpec {
    /// Every flight time must be at least this, s (the paper's 0.2).
    pub min_flight: f64,
    /// Batter velocity at impact must exceed this, rad/s (strict).
    pub theta_dot_min: f64,
    /// Batter velocity at impact must be below this, rad/s (strict).
    pub theta_dot_max: f64,
    /// |theta| at impact at most this, rad.
    pub max_abs_theta: f64,
    /// Contact point at most this far from the pivot along the batter, cm.
    pub max_reach: f64,
    /// Where the disk's centre may go, in the plan's frame (DESIGN.md: the
    /// disk's whole path stays on the table, with a margin).
    pub table: TableBounds,
    /// Every flight a plan decides stays at least this far inside the
    /// table's edges, cm: room for the estimate's error and the model's
    /// (apex errors in the simulated loop run to 3 cm; 5 cm is the default).
    pub table_margin: f64,
}

impl Default for LimitsSpec {
    fn default() -> Self {
        Self {
            min_flight: 0.2,
            theta_dot_min: -0.5,
            theta_dot_max: 3.0,
            max_abs_theta: 0.6,
            max_reach: 70.0,
            table: TableBounds::SIMULATED,
            table_margin: 5.0,
        }
    }
}

impl LimitsSpec {
    /// Check the limits and precompute the trig-free angle bound.
    ///
    /// ```
    /// use flatland_core::LimitsSpec;
    /// assert!(LimitsSpec::default().validate().is_ok());
    /// assert!(LimitsSpec { theta_dot_min: 4.0, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<Limits, LimitsError> {
        let s = *self;
        for (name, value) in [
            ("min_flight", s.min_flight),
            ("max_abs_theta", s.max_abs_theta),
            ("max_reach", s.max_reach),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LimitsError::NotPositive { name, value });
            }
        }
        if !(s.theta_dot_min.is_finite() && s.theta_dot_max.is_finite())
            || s.theta_dot_min >= s.theta_dot_max
        {
            return Err(LimitsError::EmptyRange {
                min: s.theta_dot_min,
                max: s.theta_dot_max,
            });
        }
        let edges = s.table.validate_with_margin(s.table_margin)?;
        let cos_max_theta = if s.max_abs_theta >= core::f64::consts::PI {
            -2.0
        } else {
            s.max_abs_theta.cos()
        };
        Ok(Limits {
            spec: s,
            cos_max_theta,
            edges,
        })
    }
}

/// A validated feasible region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The limits as given.
    spec: LimitsSpec,
    /// cos(max_abs_theta): |theta| <= max iff cos theta >= this, so the check
    /// needs no atan2 (theta lies in (-pi, pi]).
    cos_max_theta: f64,
    /// The table less its margin: the hard edges of every planned flight.
    edges: TableBounds,
}

impl Default for Limits {
    fn default() -> Self {
        match LimitsSpec::default().validate() {
            Ok(l) => l,
            Err(_) => unreachable!("default limits are valid"),
        }
    }
}

/// One limit that one flight or bat breaks. Bats and flights count from 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "limit", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Violation {
    /// A flight shorter than the minimum.
    MinFlight {
        /// Which flight (flight k ends at bat k; flight N+1 is the final one).
        flight: usize,
        /// Its duration, s.
        value: f64,
        /// The minimum, s.
        bound: f64,
    },
    /// Batter velocity outside (theta_dot_min, theta_dot_max).
    ThetaDot {
        /// Which bat.
        bat: usize,
        /// The velocity, rad/s.
        value: f64,
        /// The range, rad/s.
        bound: [f64; 2],
    },
    /// Batter angle beyond +-max_abs_theta.
    Theta {
        /// Which bat.
        bat: usize,
        /// The angle, rad.
        value: f64,
        /// The bound on |theta|, rad.
        bound: f64,
    },
    /// Contact point beyond the batter's reach.
    Reach {
        /// Which bat.
        bat: usize,
        /// Distance from the pivot along the batter, cm.
        value: f64,
        /// The maximum, cm.
        bound: f64,
    },
    /// A flight's path goes past an edge of the table less its margin.
    Table {
        /// Which flight (2 to N + 1: the flights the plan decides).
        flight: usize,
        /// The edge crossed.
        edge: TableEdge,
        /// The path's extreme coordinate toward that edge, cm.
        value: f64,
        /// The edge less the margin, cm.
        bound: f64,
    },
}

impl core::fmt::Display for Violation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::MinFlight {
                flight,
                value,
                bound,
            } => {
                write!(f, "flight {flight} lasts {value:.4} s < {bound} s")
            }
            Self::ThetaDot { bat, value, bound } => {
                write!(
                    f,
                    "bat {bat}: batter velocity {value:.5} rad/s outside ({}, {})",
                    bound[0], bound[1]
                )
            }
            Self::Theta { bat, value, bound } => {
                write!(f, "bat {bat}: batter angle {value:.5} rad beyond +-{bound}")
            }
            Self::Reach { bat, value, bound } => {
                write!(
                    f,
                    "bat {bat}: contact {value:.3} cm along the batter > {bound} cm"
                )
            }
            Self::Table {
                flight,
                edge,
                value,
                bound,
            } => {
                let (x_or_y, cmp) = match edge {
                    TableEdge::Left => ("x", "<"),
                    TableEdge::Right => ("x", ">"),
                    TableEdge::Bottom => ("y", "<"),
                    TableEdge::Top => ("y", ">"),
                };
                write!(
                    f,
                    "flight {flight} leaves the table at its {edge} edge: {x_or_y} = {value:.2} cm {cmp} {bound} cm (the edge less the margin)"
                )
            }
        }
    }
}

impl Limits {
    /// The limits as given.
    pub fn spec(&self) -> LimitsSpec {
        self.spec
    }

    /// True when a batter pose is within the angle and reach limits
    /// (trig-free).
    #[inline]
    pub fn pose_ok(&self, pose: &BatterPose<f64>) -> bool {
        pose.cos >= self.cos_max_theta && pose.reach <= self.spec.max_reach
    }

    /// The table less its margin: the edges every planned flight keeps
    /// inside.
    pub fn table_edges(&self) -> TableBounds {
        self.edges
    }

    /// Call `report` for each table edge that a flight of `t` from `z`
    /// (flight number `flight`) crosses.
    #[inline]
    pub fn for_each_table_violation(
        &self,
        flight: usize,
        z: &DiskState,
        t: f64,
        gravity: f64,
        mut report: impl FnMut(Violation),
    ) {
        let e = &self.edges;
        let [x_lo, x_hi, y_lo, y_hi] = flight_box(z, t, gravity);
        for (edge, value, bound, inside) in [
            (TableEdge::Left, x_lo, e.x_min, x_lo >= e.x_min),
            (TableEdge::Right, x_hi, e.x_max, x_hi <= e.x_max),
            (TableEdge::Bottom, y_lo, e.y_min, y_lo >= e.y_min),
            (TableEdge::Top, y_hi, e.y_max, y_hi <= e.y_max),
        ] {
            if !inside {
                report(Violation::Table {
                    flight,
                    edge,
                    value,
                    bound,
                });
            }
        }
    }

    /// True when a flight of `t` from `z` stays inside the table less its
    /// margin.
    ///
    /// [`Self::for_each_table_violation`] reporting nothing, written out:
    /// the planner asks it of every trial step, and the report's closure
    /// and array of edges cost more than the four comparisons.
    #[inline]
    pub fn flight_on_table(&self, z: &DiskState, t: f64, gravity: f64) -> bool {
        let e = &self.edges;
        let [x_lo, x_hi, y_lo, y_hi] = flight_box(z, t, gravity);
        x_lo >= e.x_min && x_hi <= e.x_max && y_lo >= e.y_min && y_hi <= e.y_max
    }

    /// Call `report` for every limit the plan breaks; `flights` are the N + 1
    /// flight times and `impacts` the N impacts the model computed for them
    /// with `params`. Allocation-free and trig-free unless something is
    /// violated.
    ///
    /// The table is checked on flights 2 to N + 1, from each bat's outgoing
    /// state: those are the flights the plan decides. The first flight is
    /// the disk's own, from the state it is in; a plan cannot change its
    /// path (only where it ends, at bat 1, which the reach and angle limits
    /// keep by the batter), and refusing every plan because the disk's
    /// present flight passes near an edge would leave the batter without a
    /// plan at the moment it most needs one.
    pub fn for_each_violation(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
        params: &Params,
        mut report: impl FnMut(Violation),
    ) {
        let s = &self.spec;
        for (i, t) in flights.into_iter().enumerate() {
            if !(t >= s.min_flight) {
                report(Violation::MinFlight {
                    flight: i + 1,
                    value: t,
                    bound: s.min_flight,
                });
            }
            if let Some(from) = i.checked_sub(1).and_then(|k| impacts.get(k)) {
                self.for_each_table_violation(i + 1, &from.post, t, params.gravity(), &mut report);
            }
        }
        for (i, imp) in impacts.iter().enumerate() {
            let bat = i + 1;
            let w = imp.theta_dot;
            if !(w > s.theta_dot_min && w < s.theta_dot_max) {
                report(Violation::ThetaDot {
                    bat,
                    value: w,
                    bound: [s.theta_dot_min, s.theta_dot_max],
                });
            }
            if !(imp.pose.cos >= self.cos_max_theta) {
                report(Violation::Theta {
                    bat,
                    value: imp.theta(),
                    bound: s.max_abs_theta,
                });
            }
            if !(imp.pose.reach <= s.max_reach) {
                report(Violation::Reach {
                    bat,
                    value: imp.pose.reach,
                    bound: s.max_reach,
                });
            }
        }
    }

    /// Every violation, collected.
    pub fn violations(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
        params: &Params,
    ) -> Vec<Violation> {
        let mut out = Vec::new();
        self.for_each_violation(flights, impacts, params, |v| out.push(v));
        out
    }

    /// True when nothing is violated: [`Self::for_each_violation`]
    /// reporting nothing, written out with an early return. The planner
    /// asks it of every trial step; through the report's closure it took 6 %
    /// of a tail plan's sampled time (seed 11's case73, 2026-12-23).
    #[inline]
    pub fn is_feasible(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
        params: &Params,
    ) -> bool {
        let s = &self.spec;
        for imp in impacts {
            let w = imp.theta_dot;
            // Written so that NaN fails, as the reports' tests do.
            let inside = w > s.theta_dot_min
                && w < s.theta_dot_max
                && imp.pose.cos >= self.cos_max_theta
                && imp.pose.reach <= s.max_reach;
            if !inside {
                return false;
            }
        }
        for (i, t) in flights.into_iter().enumerate() {
            if !(t >= s.min_flight) {
                return false;
            }
            if let Some(from) = i.checked_sub(1).and_then(|k| impacts.get(k)) {
                if !self.flight_on_table(&from.post, t, params.gravity()) {
                    return false;
                }
            }
        }
        true
    }
}

/// The flight times (t1, ..., tN+1) of a flat control vector.
pub fn flight_times(u: &[f64]) -> impl Iterator<Item = f64> + '_ {
    u.iter().step_by(2).copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dual::Dual;
    use crate::model::simulate;

    const G: f64 = -85.0;

    #[test]
    fn a_flights_box_is_its_ends_or_its_apex() {
        // Rising through the apex at t = 1: y peaks at 10 + 85 / 2.
        let z = DiskState::from_array([0.0, 10.0, 0.0, 20.0, 85.0, 0.0]);
        let [x_lo, x_hi, y_lo, y_hi] = flight_box(&z, 1.5, G);
        assert_eq!((x_lo, x_hi), (0.0, 30.0));
        assert!((y_hi - 52.5).abs() < 1e-12);
        assert!(
            (y_lo - 10.0).abs() < 1e-12,
            "the start is lower than the end"
        );
        // Cut before the apex: the top is the end.
        let [_, _, _, y_hi] = flight_box(&z, 0.5, G);
        assert!((y_hi - (10.0 + 42.5 - 0.25 * 42.5)).abs() < 1e-12);
        // Falling throughout, moving left: top the start, x reversed.
        let z = DiskState::from_array([0.0, 50.0, 0.0, -10.0, -5.0, 0.0]);
        let [x_lo, x_hi, y_lo, y_hi] = flight_box(&z, 1.0, G);
        assert_eq!((x_lo, x_hi, y_hi), (-10.0, 0.0, 50.0));
        assert!((y_lo - (50.0 - 5.0 - 42.5)).abs() < 1e-12);
    }

    #[test]
    fn the_apex_height_has_exact_derivatives() {
        // d/dyd (y + yd^2 / 2|g|) = yd / |g|; the flight time does not enter.
        let z = DiskState {
            x: Dual::<2>::cst(0.0),
            y: Dual::cst(10.0),
            phi: Dual::cst(0.0),
            xd: Dual::cst(3.0),
            yd: Dual::var(85.0, 0),
            phid: Dual::cst(0.0),
        };
        let [_, x_hi, _, y_hi] = flight_box(&z, Dual::var(1.5, 1), G);
        assert!((y_hi.re - 52.5).abs() < 1e-12);
        assert!((y_hi.eps[0] - 1.0).abs() < 1e-12 && y_hi.eps[1] == 0.0);
        assert!(x_hi.eps[0] == 0.0 && (x_hi.eps[1] - 3.0).abs() < 1e-12);
    }

    /// The written-out checks (`is_feasible`, `flight_on_table`) say what
    /// the reports say: on random plans of one to four bats, feasible and
    /// not, under the default limits, tighter reach and angle limits, and
    /// no table; and for each flight after a bat at its full, half and
    /// zero length.
    #[test]
    fn the_quick_checks_agree_with_the_reports() {
        let params = Params::paper();
        let mut rng = crate::rng::Rng::new(17);
        let tight = LimitsSpec {
            max_reach: 45.0,
            max_abs_theta: 0.6,
            ..LimitsSpec::default()
        };
        let open = LimitsSpec {
            table: TableBounds::UNBOUNDED,
            ..LimitsSpec::default()
        };
        let (mut feasible, mut refused, mut edges) = (0, 0, 0);
        for spec in [LimitsSpec::default(), tight, open] {
            let limits = spec.validate().unwrap();
            for case in 0..3000 {
                let bats = 1 + case % 4;
                let z0 = DiskState::from_array([
                    rng.range(10.0, 60.0),
                    rng.range(20.0, 80.0),
                    0.0,
                    rng.range(-20.0, 20.0),
                    rng.range(-30.0, 30.0),
                    rng.range(-5.0, 5.0),
                ]);
                let u: Vec<f64> = (0..2 * bats + 1)
                    .map(|i| {
                        if i % 2 == 0 {
                            rng.range(0.1, 1.6)
                        } else {
                            rng.range(-1.0, 3.5)
                        }
                    })
                    .collect();
                let Ok(t) = simulate(&params, &z0, &u) else {
                    continue;
                };
                let reported = limits.violations(flight_times(&u), &t.impacts, &params);
                let quick = limits.is_feasible(flight_times(&u), &t.impacts, &params);
                assert_eq!(quick, reported.is_empty(), "{u:?}: {reported:?}");
                if quick {
                    feasible += 1;
                } else {
                    refused += 1;
                }
                // Each flight after a bat on its own, whole, halved and
                // of no length.
                for (k, imp) in t.impacts.iter().enumerate() {
                    let flight = u[2 * (k + 1)];
                    for tf in [flight, 0.5 * flight, 0.0] {
                        let mut any = false;
                        limits.for_each_table_violation(0, &imp.post, tf, params.gravity(), |_| {
                            any = true;
                        });
                        let on = limits.flight_on_table(&imp.post, tf, params.gravity());
                        assert_eq!(on, !any, "{imp:?} for {tf}");
                        edges += usize::from(!on);
                    }
                }
            }
        }
        assert!(
            feasible > 300 && refused > 300 && edges > 300,
            "{feasible} {refused} {edges}"
        );
    }

    #[test]
    fn bad_tables_are_refused() {
        let bad = |table, table_margin| {
            LimitsSpec {
                table,
                table_margin,
                ..LimitsSpec::default()
            }
            .validate()
        };
        let t = TableBounds::SIMULATED;
        assert!(bad(t, 5.0).is_ok());
        assert!(bad(TableBounds::UNBOUNDED, 5.0).is_ok());
        for (table, margin) in [
            (
                TableBounds {
                    x_min: f64::NAN,
                    ..t
                },
                5.0,
            ),
            (TableBounds { y_max: -50.0, ..t }, 5.0),
            (t, f64::NAN),
            (t, -1.0),
            (t, f64::INFINITY),
            // 150 cm wide: a margin of 75 leaves nothing.
            (t, 75.0),
        ] {
            assert!(
                matches!(bad(table, margin), Err(LimitsError::Table { .. })),
                "{table:?} {margin}"
            );
        }
    }

    /// A bat that sends the disk over the top edge is a typed violation of
    /// flight 2; the same flight before the bat (flight 1, the disk's own)
    /// is not checked.
    #[test]
    fn a_flight_over_the_top_edge_is_named() {
        let params = Params::paper();
        let limits = Limits::default();
        let z0 = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
        // A hard bat (2.5 rad/s) sends it high.
        let u = [0.8, 2.5, 1.0];
        let t = simulate(&params, &z0, &u).unwrap();
        let post = t.impacts[0].post;
        let apex = flight_box(&post, u[2], params.gravity())[3];
        let v = limits.violations(flight_times(&u), &t.impacts, &params);
        let top: Vec<_> = v
            .iter()
            .filter(|v| matches!(v, Violation::Table { .. }))
            .collect();
        if apex > 115.0 {
            assert!(
                matches!(top[..], [Violation::Table { flight: 2, edge: TableEdge::Top, value, bound: 115.0 }] if (value - apex).abs() < 1e-9),
                "{v:?}"
            );
            assert!(top[0].to_string().contains("top edge"));
        } else {
            panic!("the test's bat should send the disk over 115 cm: apex {apex}");
        }
        // Unbounded: nothing about the table.
        let open = LimitsSpec {
            table: TableBounds::UNBOUNDED,
            ..LimitsSpec::default()
        }
        .validate()
        .unwrap();
        assert!(
            open.violations(flight_times(&u), &t.impacts, &params)
                .iter()
                .all(|v| !matches!(v, Violation::Table { .. }))
        );
        // A disk whose own flight starts above the edge: flight 1 is not
        // the plan's, so only what follows the bat counts.
        let high = DiskState::from_array([35.0, 118.0, 0.0, 0.0, 0.0, 0.0]);
        let t = simulate(&params, &high, &[2.9, 0.3, 0.6]).unwrap();
        assert!(
            limits
                .violations(flight_times(&[2.9, 0.3, 0.6]), &t.impacts, &params)
                .iter()
                .all(|v| !matches!(v, Violation::Table { flight: 1, .. })),
        );
    }
}
