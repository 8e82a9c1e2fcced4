//! The hopper controller's logic, without I/O: what to ask the planner at
//! each flight, what to command when its answer comes, and the local law
//! to fall back on when it does not come in time.
//!
//! Receding horizon, one flight at a time. After each touchdown (the foot
//! switch), the first estimate of the new flight is the state of a request
//! for the next hops to the goal (up to [`HopControllerConfig::hops`]; on a
//! course, the next stones as footholds); the plan's first hop (alpha, e)
//! is commanded and the rest is thrown away: the next flight asks again
//! from its own estimate. The request's deadline leaves the leg time to
//! swing: the earliest touchdown the flight can have (a vertical leg onto
//! the highest stone in reach) less the worst swing time and a margin. A
//! plan that has not come by then is late, and the flight is flown on
//! [`raibert_hop`] (and counted and said so). The leg is only swung once
//! the foot clears every stone near it, or from the deadline on (the body
//! is then falling, its foot high), so a swing never digs the foot in.
//! The planning model sets the leg at the apex; the servo may set it
//! later, which changes nothing as long as it is set by the touchdown.
//!
//! Decisions:
//! - The course's stones are planned with a wider edge margin than the
//!   planner's default (1 cm, [`HopControllerConfig::edge_margin`]): the
//!   estimate's noise, the quantised cocking and the leg still swinging
//!   move the real touchdown by a few millimetres from the planned one.
//! - Which stone a touchdown was on is read from the estimate and the
//!   commanded angle (where the foot must be), not told by the simulator:
//!   a real robot knows no more.
//! - With no plan on a course, the fallback stops: of the stop law's hop
//!   ([`raibert_hop`] with no forward speed) and of hops that place the
//!   foot (Raibert's foot placement taken literally, [`place_foot`]) at
//!   points across the stone it stands on and the next, it flies the one
//!   that lands the margin inside a stone and leaves the least forward
//!   speed (a stop may take two hops). It does not go on along the course
//!   alone: when a plan comes again, the course resumes from wherever it
//!   stands.
//! - From rest (the start, or after a stop) the next stone is out of the
//!   leg's reach; the plan's first foothold is then the stone the hopper
//!   stands on, one hop to get going. When the planner refuses a flight's
//!   request (no feasible plan from this estimate to the next stones), the
//!   controller asks again in the same flight: with the planner's own edge
//!   margin (the plans put feet at the margin, so a state a little slower
//!   than planned may reach the next stone only inside the wider one),
//!   then for a first hop on the stone it stands on, so that a stop is
//!   planned rather than flown on the fallback law.

use flatland_core::hopper::{
    BodyState, Hop, HopLimits, HopLimitsSpec, HopperParams, RaibertHop, Stone, Terrain, apex_after,
    body_flight, hop_step, place_foot, raibert_hop, swing_gap,
};
use flatland_proto as pb;
use serde::{Deserialize, Serialize};

use crate::BodyEstimate;

/// A course: stones, a start and what to do on them (a JSON file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Course {
    /// For reports.
    #[serde(default)]
    pub name: String,
    /// The stones, left to right; the hopper starts over the first and
    /// stops on the last.
    pub stones: Vec<Stone>,
    /// The body's state at the start (x, y, phi, xd, yd, phid).
    pub start: [f64; 6],
    /// Apex height of the centre of mass above the stone it leaves, cm.
    pub height: f64,
    /// Forward speed between stones, cm/s.
    pub speed: f64,
}

/// Why a course was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CourseError {
    /// Not a course's JSON.
    #[error("bad course: {0}")]
    Json(String),
    /// Fewer than two stones.
    #[error("a course needs at least two stones")]
    TooFewStones,
    /// The start is not over the first stone.
    #[error("bad course: the start must be over the first stone")]
    StartOffFirstStone,
    /// The stones do not make a terrain.
    #[error("bad course: {0}")]
    Terrain(#[from] flatland_core::hopper::TerrainError),
    /// A number out of range.
    #[error("bad course: start, height and speed must be finite, height > 0")]
    Numbers,
}

impl Course {
    /// Parse and check a course.
    pub fn from_json(text: &str) -> Result<Self, CourseError> {
        let c: Self = serde_json::from_str(text).map_err(|e| CourseError::Json(e.to_string()))?;
        c.check()?;
        Ok(c)
    }

    /// The stones make a terrain, there are at least two, the start is
    /// over the first (its first touchdown), the numbers are finite and the
    /// height and speed sensible.
    pub fn check(&self) -> Result<(), CourseError> {
        if self.stones.len() < 2 {
            return Err(CourseError::TooFewStones);
        }
        if !self.stones[0].contains(self.start[0]) {
            return Err(CourseError::StartOffFirstStone);
        }
        Terrain::new(self.stones.clone())?;
        if !(self.start.iter().all(|v| v.is_finite())
            && self.height.is_finite()
            && self.height > 0.0
            && self.speed.is_finite())
        {
            return Err(CourseError::Numbers);
        }
        Ok(())
    }
}

/// What the hopper is to do.
#[derive(Debug, Clone, PartialEq)]
pub enum HopGoal {
    /// Hop in place, the apex `height` cm above the stone under it.
    InPlace {
        /// cm above the stone's top.
        height: f64,
    },
    /// Hop at a forward speed.
    Speed {
        /// cm above the stone's top.
        height: f64,
        /// cm/s.
        speed: f64,
    },
    /// Cross the stones in order and stop on the last (apex at rest over
    /// it); they must be the terrain's, left to right, and the first
    /// touchdown is on the first (the start is over it).
    Course {
        /// cm above the stone left.
        height: f64,
        /// cm/s between stones.
        speed: f64,
    },
}

/// The controller's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HopControllerConfig {
    /// Hops per plan on a course (1..=6); the first is flown.
    pub hops: usize,
    /// Edge margin asked of the planner on a course, cm.
    pub edge_margin: f64,
    /// The leg's worst swing (|alpha| bound to bound), s: the commands
    /// must be set this long before the earliest touchdown.
    pub swing_time: f64,
    /// And this much more, s.
    pub margin: f64,
    /// Foot clearance over nearby stones before the leg may swing, cm.
    pub clearance: f64,
    /// Within this of the last stone's centre and this slow (cm, cm/s), a
    /// course is finished.
    pub finish_x: f64,
    /// cm/s.
    pub finish_speed: f64,
}

impl Default for HopControllerConfig {
    fn default() -> Self {
        Self {
            hops: 3,
            edge_margin: 1.0,
            swing_time: 0.2,
            margin: 0.02,
            clearance: 1.0,
            finish_x: 3.0,
            finish_speed: 3.0,
        }
    }
}

/// A request the controller wants sent.
#[derive(Debug, Clone, PartialEq)]
pub struct HopAsk {
    /// For this flight (touchdowns so far).
    pub flight: u64,
    /// The request.
    pub request: pb::PlanRequest,
    /// How long the answer is worth waiting for, s.
    pub deadline: f64,
}

/// The controller.
#[derive(Debug, Clone)]
pub struct HopController {
    cfg: HopControllerConfig,
    params: HopperParams,
    limits: HopLimits,
    terrain: Terrain,
    goal: HopGoal,
    flight: u64,
    contact_at: f64,
    asked: Option<u64>,
    retried: Option<(u64, u32)>,
    set: Option<(u64, pb::HopSource)>,
    alpha: f64,
    e: f64,
    due: Option<f64>,
    stone: Option<usize>,
    next_stone: Option<usize>,
    finished: bool,
    plans: u64,
    fallbacks: u64,
    last: Option<BodyEstimate>,
    request_id: u64,
    wanted_stones: Vec<(u64, Option<usize>)>,
    aims: Vec<Aim>,
}

/// Where a flight was flown to put the foot: the plan's first hop, or the
/// fallback's own prediction (the model, from the estimate it fell back
/// on). The figure draws these against the flown footholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Aim {
    /// The flight (the touchdowns before it).
    pub flight: u64,
    /// `"plan"` or `"fallback"`.
    pub source: &'static str,
    /// The stone the foot was to land on.
    pub stone: usize,
    /// Where on it, cm.
    pub foot_x: f64,
}

/// What to command the leg now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegCommand {
    /// rad.
    pub alpha: f64,
    /// Restitution.
    pub restitution: f64,
}

impl HopController {
    /// A controller for a hopper with these parameters on this terrain.
    pub fn new(
        cfg: HopControllerConfig,
        params: HopperParams,
        terrain: Terrain,
        goal: HopGoal,
        alpha0: f64,
    ) -> Self {
        // From rest over the first stone the first touchdown is on it.
        let first = matches!(goal, HopGoal::Course { .. }).then_some(0);
        Self {
            cfg,
            params,
            limits: HopLimits::default(),
            terrain,
            goal,
            flight: 0,
            contact_at: f64::NEG_INFINITY,
            asked: None,
            retried: None,
            set: None,
            alpha: alpha0,
            e: 1.0,
            due: None,
            stone: None,
            next_stone: first,
            finished: false,
            plans: 0,
            fallbacks: 0,
            last: None,
            request_id: 0,
            wanted_stones: Vec::new(),
            aims: Vec::new(),
        }
    }

    /// Touchdowns so far.
    pub fn flight(&self) -> u64 {
        self.flight
    }

    /// Flights flown on a plan and on the fallback.
    pub fn counts(&self) -> (u64, u64) {
        (self.plans, self.fallbacks)
    }

    /// On the course's last stone, at rest over it.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The stone last landed on and the course's next foothold.
    pub fn stones(&self) -> (Option<usize>, Option<usize>) {
        (self.stone, self.next_stone)
    }

    /// For each flight, the stone the course wanted it to land on.
    pub fn wanted_stones(&self) -> &[(u64, Option<usize>)] {
        &self.wanted_stones
    }

    /// Where each flight was to put the foot.
    pub fn aims(&self) -> &[Aim] {
        &self.aims
    }

    /// The status message.
    pub fn status(&self, stamp: f64, sequence: u64, fallen: bool) -> pb::HopperStatus {
        let idx = |s: Option<usize>| s.map_or(-1, |i| i64::try_from(i).unwrap_or(-1));
        pb::HopperStatus {
            sequence,
            stamp,
            touchdowns: self.flight,
            stone: idx(self.stone),
            next_stone: idx(self.next_stone),
            source: self
                .set
                .filter(|(f, _)| *f == self.flight)
                .map_or(pb::HopSource::Unspecified, |(_, s)| s) as i32,
            alpha: self.alpha,
            restitution: self.e,
            plans: self.plans,
            fallbacks: self.fallbacks,
            finished: self.finished,
            fallen,
            faults: if self
                .set
                .is_some_and(|(f, s)| f == self.flight && s == pb::HopSource::Fallback)
            {
                vec!["no plan in time: this flight is on the fallback law".into()]
            } else {
                Vec::new()
            },
            terrain: flatland_proto::stones_to_wire(self.terrain.stones()),
            leg_length: Some(self.params.leg_length()),
            hip_offset: Some(self.params.hip_offset()),
        }
    }

    /// The foot switch closed at `t`: a touchdown. Which stone it was on
    /// follows from the last estimate and the leg's angle.
    pub fn on_contact(&mut self, t: f64) {
        self.flight += 1;
        self.contact_at = t;
        self.due = None;
        let Some(est) = self.last else { return };
        // The last estimate is a few ms old: the foot moved less than a
        // millimetre since.
        let z = est.state;
        let l = self.params.leg_length();
        let foot_x = z.x - self.params.hip_offset() * z.phi.sin() + l * self.alpha.sin();
        self.stone = self.terrain.under(foot_x).map(|(i, _)| i);
        if let (HopGoal::Course { .. }, Some(s)) = (&self.goal, self.stone) {
            let last = self.terrain.stones().len() - 1;
            self.next_stone = (s < last).then_some(s + 1);
        }
    }

    /// A new estimate: remember it, and for the first one of a flight,
    /// return the plan request to send.
    pub fn on_estimate(&mut self, est: BodyEstimate, now: f64) -> Option<HopAsk> {
        self.last = Some(est);
        if est.stamp <= self.contact_at {
            // Measured before the touchdown, delivered after: not this
            // flight's state.
            return None;
        }
        let z = est.state;
        let due = match self.due {
            Some(d) => d,
            None => *self.due.insert(self.due_at(est)),
        };
        if self.asked == Some(self.flight) {
            return None;
        }
        self.check_finished(&z);
        self.asked = Some(self.flight);
        let deadline = (due - now).max(0.0);
        let request = self.request(&est, deadline)?;
        Some(HopAsk {
            flight: self.flight,
            request,
            deadline,
        })
    }

    /// Requests this flight asked again.
    fn retries_now(&self) -> u32 {
        match self.retried {
            Some((f, n)) if f == self.flight => n,
            _ => 0,
        }
    }

    /// When this flight's commands must be set: the earliest touchdown (a
    /// vertical leg onto the highest stone within the leg's reach of the
    /// apex) less the swing time and the margin.
    fn due_at(&self, est: BodyEstimate) -> f64 {
        let z = est.state;
        let g = -self.params.gravity();
        let l = self.params.leg_length();
        let rise = (z.yd / g).max(0.0);
        let apex = body_flight(self.params.gravity(), &z, rise);
        let top = self.terrain.highest_within(apex.x, l);
        let drop = (apex.y + self.params.hip_offset() - l - top).max(0.0);
        let fall = if top.is_finite() {
            (2.0 * drop / g).sqrt()
        } else {
            0.0
        };
        est.stamp + rise + fall - self.cfg.swing_time - self.cfg.margin
    }

    /// The first stone the next touchdown can reach from this flight: the
    /// course's next, or the one it stands on if the next is beyond the
    /// leg's reach (a hop from rest, or after a stop).
    fn first_foothold(&self, z: &BodyState, next: usize) -> usize {
        let Some(here) = self.stone else { return next };
        if here + 1 != next {
            return next;
        }
        let g = -self.params.gravity();
        let l = self.params.leg_length();
        let rise = (z.yd / g).max(0.0);
        let apex = body_flight(self.params.gravity(), z, rise);
        let s = self.terrain.stones()[next];
        let fall = (2.0 * (apex.y - l - s.top).max(0.0) / g).sqrt();
        let reach = apex.x + apex.xd * fall + l * self.limits.spec().max_abs_alpha.sin();
        if reach < s.x_left + self.cfg.edge_margin + 1.0 {
            here
        } else {
            next
        }
    }

    fn check_finished(&mut self, z: &BodyState) {
        if let (HopGoal::Course { .. }, Some(s)) = (&self.goal, self.stone) {
            let stones = self.terrain.stones();
            if s == stones.len() - 1 {
                let c = 0.5 * (stones[s].x_left + stones[s].x_right);
                // At rest over it: judged at the apex this flight reaches.
                if (z.x + z.xd * (z.yd / -self.params.gravity()).max(0.0) - c).abs()
                    <= self.cfg.finish_x
                    && z.xd.abs() <= self.cfg.finish_speed
                {
                    self.finished = true;
                }
            }
        }
    }

    fn top_under(&self, x: f64) -> f64 {
        self.terrain.under(x).map_or_else(
            || self.stone.map_or(0.0, |i| self.terrain.stones()[i].top),
            |(_, s)| s.top,
        )
    }

    fn request(&mut self, est: &BodyEstimate, deadline: f64) -> Option<pb::PlanRequest> {
        let stones = self.terrain.stones().to_vec();
        let centre = |s: &Stone| 0.5 * (s.x_left + s.x_right);
        let z = est.state;
        let (hops, footholds, goal, weights) = match self.goal {
            HopGoal::InPlace { height } => {
                let top = self.top_under(z.x);
                (
                    1,
                    Vec::new(),
                    [z.x, top + height, 0.0, 0.0, 0.0, 0.0],
                    Vec::new(),
                )
            }
            HopGoal::Speed { height, speed } => {
                let top = self.top_under(z.x);
                (
                    1,
                    Vec::new(),
                    [z.x, top + height, 0.0, speed, 0.0, 0.0],
                    Vec::new(),
                )
            }
            HopGoal::Course { height, speed } => {
                let last = stones.len() - 1;
                let next = self.next_stone.unwrap_or(last);
                let next = match self.stone {
                    Some(here) if self.retries_now() >= 2 => here,
                    _ => self.first_foothold(&z, next),
                };
                let n = self.cfg.hops.clamp(1, 6).min(last + 1 - next);
                let fh: Vec<usize> = (next..next + n).collect();
                let end = fh[n - 1];
                let goal = if end == last {
                    let s = &stones[last];
                    [centre(s), s.top + height, 0.0, 0.0, 0.0, 0.0]
                } else {
                    let (a, b) = (&stones[end], &stones[end + 1]);
                    [
                        0.5 * (centre(a) + centre(b)),
                        a.top + height,
                        0.0,
                        speed,
                        0.0,
                        0.0,
                    ]
                };
                (n, fh, goal, vec![4.0, 4.0, 0.0, 1.0, 0.0, 0.0])
            }
        };
        if self.retries_now() == 0 {
            self.wanted_stones
                .push((self.flight, footholds.first().copied()));
        }
        self.request_id += 1;
        let mut limits: HopLimitsSpec = self.limits.spec();
        if matches!(self.goal, HopGoal::Course { .. }) && self.retries_now() == 0 {
            limits.edge_margin = self.cfg.edge_margin;
        }
        Some(pb::PlanRequest {
            request_id: self.request_id,
            state: Some(pb::state_to_wire(&z)),
            state_stamp: est.stamp,
            goal: Some(pb::state_to_wire(&BodyState::from_array(goal))),
            weights,
            deadline_us: (deadline * 1e6) as u64,
            system: pb::System::Hopper as i32,
            hopper: Some(pb::hopper_problem_to_wire(
                &self.params.spec(),
                &limits,
                if self.terrain.is_flat() { &[] } else { &stones },
                hops,
                &footholds,
            )),
            ..Default::default()
        })
    }

    /// The request for `flight` failed (refused as infeasible, timed out):
    /// while there is time, ask again, first with the planner's own edge
    /// margin (a plan that keeps the course's wider margin may not exist
    /// from a state a little off the last plan), then for a first hop on
    /// the stone it stands on (a stop, then on), from the latest estimate.
    /// None: nothing more to ask; the fallback flies it.
    pub fn on_refused(&mut self, flight: u64, now: f64) -> Option<HopAsk> {
        let tried = match self.retried {
            Some((f, n)) if f == flight => n,
            _ => 0,
        };
        if flight != self.flight
            || self.set.is_some_and(|(f, _)| f == flight)
            || tried >= 2
            || !matches!(self.goal, HopGoal::Course { .. })
        {
            return None;
        }
        self.retried = Some((flight, tried + 1));
        let (est, due) = (self.last?, self.due?);
        let deadline = due - now;
        if !(deadline > 0.0) {
            return None;
        }
        let request = self.request(&est, deadline)?;
        Some(HopAsk {
            flight,
            request,
            deadline,
        })
    }

    /// A plan for `flight` came: fly its first hop if it is still this
    /// flight's and nothing is set yet. Returns whether it was taken.
    pub fn on_plan(&mut self, flight: u64, plan: &pb::Plan) -> bool {
        if flight != self.flight || self.set.is_some_and(|(f, _)| f == flight) {
            return false;
        }
        let Some(h) = plan.hops.first() else {
            return false;
        };
        if !(h.alpha.is_finite() && h.restitution.is_finite()) {
            return false;
        }
        self.alpha = h.alpha;
        self.e = h.restitution;
        self.set = Some((flight, pb::HopSource::Plan));
        if let Ok(stone) = usize::try_from(h.stone) {
            self.aims.push(Aim {
                flight,
                source: "plan",
                stone,
                foot_x: h.foot_x,
            });
        }
        self.plans += 1;
        true
    }

    /// The command at hopper time `now`; falls back when the apex is near
    /// and no plan is set.
    pub fn tick(&mut self, now: f64, leg_now: f64) -> LegCommand {
        let due = self.due.is_some_and(|a| now >= a);
        if due && self.set.is_none_or(|(f, _)| f != self.flight) {
            if let Some(est) = self.last {
                self.fall_back(&est.state);
            }
        }
        // Swing only when the sweep from the leg's angle now to the
        // command keeps the foot clear of every stone within a leg of the
        // hip (at the estimated hip: the body rises toward the apex, so
        // a sweep clear now stays clear until then).
        let swing = self
            .last
            .is_some_and(|e| self.sweep_clear(&e.state, leg_now, self.alpha));
        LegCommand {
            alpha: if swing { self.alpha } else { leg_now },
            restitution: self.e,
        }
    }

    fn sweep_clear(&self, z: &BodyState, from: f64, to: f64) -> bool {
        let l = self.params.leg_length();
        let hip_x = z.x - self.params.hip_offset() * z.phi.sin();
        let hip_y = z.y + self.params.hip_offset() * z.phi.cos();
        self.swings(from, to, hip_y - self.terrain.highest_within(hip_x, l))
    }

    /// The leg can swing from `from` to `to` with the hip `room` cm above
    /// the stones it could touch (no swing at all always can).
    fn swings(&self, from: f64, to: f64, room: f64) -> bool {
        let l = self.params.leg_length();
        (from - to).abs() < 1e-9 || swing_gap(l, from, to, room) > self.cfg.clearance
    }

    /// On a course with no plan: of the stop law's hop and of the foot
    /// placed at points across the stone it stands on and the next (the
    /// margin inside their edges), the hop that lands there, the leg able
    /// to swing to it, with the slowest forward speed after it and after
    /// the slowest such hop that can follow it (one hop of lookahead: a
    /// stop on a narrow stone that drifts toward its edge leaves only a
    /// fast hop off it). Hops with no such follower, then hops the leg
    /// cannot swing to, rank after the others.
    /// None if none lands inside a stone's margin.
    fn course_fallback(&self, z: &BodyState, height: f64, stop: RaibertHop) -> Option<RaibertHop> {
        let here = self.stone.unwrap_or(0);
        let mut best: Option<(f64, RaibertHop)> = None;
        self.fallback_candidates(z, here, self.alpha, height, Some(stop), |h, hop, swings| {
            // The slowest safe hop after this one.
            let mut onward = f64::INFINITY;
            if swings {
                let (apex, _) = apex_after(self.params.gravity(), &hop.post, 0.0);
                self.fallback_candidates(&apex, hop.stone, h.alpha, height, None, |_, next, s| {
                    if s {
                        onward = onward.min(next.post.xd.abs());
                    }
                });
            }
            let rank = hop.post.xd.abs() + onward.min(1e3) + if swings { 0.0 } else { 1e6 };
            if best.is_none_or(|(b, _)| rank < b) {
                best = Some((rank, h));
            }
        });
        best.map(|(_, h)| h)
    }

    /// Call `f(hop's controls, the hop, the leg can swing to it)` for each
    /// fallback candidate from `z` standing on stone `here` with the leg at
    /// `leg`: `extra`, then Raibert foot placements across this stone and
    /// the next, each landing inside the edge margin.
    fn fallback_candidates(
        &self,
        z: &BodyState,
        here: usize,
        leg: f64,
        height: f64,
        extra: Option<RaibertHop>,
        mut f: impl FnMut(RaibertHop, &Hop, bool),
    ) {
        let stones = self.terrain.stones();
        let m = self.cfg.edge_margin;
        let mut consider = |h: RaibertHop| {
            let Ok(hop) = hop_step(
                &self.params,
                &self.terrain,
                z,
                0.0,
                h.alpha,
                h.restitution,
                1,
            ) else {
                return;
            };
            if hop.edge_distance < m {
                return;
            }
            f(h, &hop, self.swings(leg, h.alpha, hop.swing_room));
        };
        if let Some(h) = extra {
            consider(h);
        }
        for s in &stones[here.min(stones.len())..(here + 2).min(stones.len())] {
            let (lo, hi) = (s.x_left + m, s.x_right - m);
            for k in 0..=8 {
                let x = lo + (hi - lo) * f64::from(k) / 8.0;
                if let Some(h) = place_foot(&self.params, &self.limits, z, s.top, x, s.top + height)
                {
                    consider(h);
                }
            }
        }
    }

    fn fall_back(&mut self, z: &BodyState) {
        let (height, speed) = match self.goal {
            HopGoal::InPlace { height } | HopGoal::Course { height, .. } => (height, 0.0),
            HopGoal::Speed { height, speed } => (height, speed),
        };
        let here = self
            .stone
            .map_or_else(|| self.top_under(z.x), |i| self.terrain.stones()[i].top);
        let mut top = here;
        let mut h = raibert_hop(&self.params, &self.limits, z, top, here + height, speed);
        // Land where the foot will be: with that stone's top, once more.
        let g = -self.params.gravity();
        let apex_y = z.y + z.yd.max(0.0).powi(2) / (2.0 * g);
        let l = self.params.leg_length();
        let fall = (2.0 * (apex_y - top - l * h.alpha.cos()).max(0.0) / g).sqrt();
        let apex_x = z.x + z.xd * (z.yd / g).max(0.0);
        let lands = apex_x + z.xd * fall + l * h.alpha.sin();
        if let Some((_, s)) = self.terrain.under(lands) {
            if s.top != top {
                top = s.top;
                h = raibert_hop(&self.params, &self.limits, z, top, here + height, speed);
            }
        }
        // On a course the hop must land on a stone, the margin inside it.
        if matches!(self.goal, HopGoal::Course { .. }) {
            if let Some(p) = self.course_fallback(z, height, h) {
                h = p;
            }
        }
        tracing::warn!(
            flight = self.flight,
            alpha = h.alpha,
            e = h.restitution,
            "no plan in time: one hop on the fallback law"
        );
        if let Ok(hop) = hop_step(
            &self.params,
            &self.terrain,
            z,
            0.0,
            h.alpha,
            h.restitution,
            1,
        ) {
            self.aims.push(Aim {
                flight: self.flight,
                source: "fallback",
                stone: hop.stone,
                foot_x: hop.foot_x,
            });
        }
        self.alpha = h.alpha;
        self.e = h.restitution;
        self.set = Some((self.flight, pb::HopSource::Fallback));
        self.fallbacks += 1;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn easy() -> Course {
        Course::from_json(include_str!("../../examples/courses/easy.json")).unwrap()
    }

    fn controller(c: &Course) -> HopController {
        HopController::new(
            HopControllerConfig::default(),
            HopperParams::default(),
            Terrain::new(c.stones.clone()).unwrap(),
            HopGoal::Course {
                height: c.height,
                speed: c.speed,
            },
            0.0,
        )
    }

    fn est(stamp: f64, z: [f64; 6]) -> BodyEstimate {
        BodyEstimate {
            stamp,
            state: BodyState::from_array(z),
        }
    }

    fn footholds(a: &HopAsk) -> Vec<u32> {
        a.request.hopper.as_ref().unwrap().footholds.clone()
    }

    #[test]
    fn a_course_asks_for_the_next_stones_once_per_flight() {
        let c = easy();
        let mut k = controller(&c);
        // From rest over stone 0: the first hop is on it.
        let a = k.on_estimate(est(0.0, c.start), 0.005).unwrap();
        assert_eq!((a.flight, footholds(&a)), (0, vec![0, 1, 2]));
        assert!(a.deadline > 0.3, "{a:?}");
        assert!(k.on_estimate(est(0.005, c.start), 0.01).is_none());
        // Touchdown on stone 0, rising at 9 cm/s: on to stones 1, 2, 3. An
        // estimate measured before the touchdown is not this flight's.
        k.on_contact(0.65);
        assert_eq!(k.stones(), (Some(0), Some(1)));
        assert!(
            k.on_estimate(est(0.645, [0.0, 10.0, 0.0, 0.0, -55.0, 0.0]), 0.651)
                .is_none()
        );
        let a = k
            .on_estimate(est(0.655, [0.05, 10.3, 0.0, 9.0, 55.0, 0.0]), 0.66)
            .unwrap();
        assert_eq!((a.flight, footholds(&a)), (1, vec![1, 2, 3]));
        // Refused: again with the planner's margin, then a stop on stone
        // 0 first; then nothing.
        let margin = |a: &HopAsk| {
            let h = a.request.hopper.as_ref().unwrap();
            h.limits.as_ref().unwrap().edge_margin.unwrap()
        };
        assert_eq!(margin(&a), 1.0);
        let r = k.on_refused(1, 0.67).unwrap();
        assert_eq!((footholds(&r), margin(&r)), (vec![1, 2, 3], 0.5));
        let r = k.on_refused(1, 0.68).unwrap();
        assert_eq!((footholds(&r), margin(&r)), (vec![0, 1, 2], 0.5));
        assert!(k.on_refused(1, 0.69).is_none());
        // A plan for an older flight is not taken; this flight's is.
        let plan = |alpha| pb::Plan {
            hops: vec![pb::Hop {
                alpha,
                restitution: 1.1,
                ..Default::default()
            }],
            ..Default::default()
        };
        assert!(!k.on_plan(0, &plan(0.2)));
        assert!(k.on_plan(1, &plan(-0.1)));
        assert!(!k.on_plan(1, &plan(0.3)));
        assert_eq!(k.counts(), (1, 0));
        assert_eq!(k.status(0.7, 1, false).source, pb::HopSource::Plan as i32);
    }

    #[test]
    fn no_plan_by_the_deadline_flies_the_fallback_and_says_so() {
        let c = easy();
        let mut k = controller(&c);
        let a = k.on_estimate(est(0.0, c.start), 0.005).unwrap();
        // Before the deadline nothing is flown on the fallback.
        k.tick(0.1, 0.0);
        assert_eq!(k.counts(), (0, 0));
        let due = 0.005 + a.deadline;
        let cmd = k.tick(due + 1e-3, 0.0);
        assert_eq!(k.counts(), (0, 1));
        // Hopping in place from rest: a vertical leg, e for the height.
        assert!(
            cmd.alpha.abs() < 1e-9 && (cmd.restitution - 1.0).abs() < 0.05,
            "{cmd:?}"
        );
        let s = k.status(due, 2, false);
        assert_eq!(s.source, pb::HopSource::Fallback as i32);
        assert!(s.faults[0].contains("fallback"));
        // A plan after that is late.
        assert!(!k.on_plan(0, &pb::Plan::default()));
    }

    #[test]
    fn bad_courses_are_refused() {
        let ok = include_str!("../../examples/courses/easy.json");
        assert!(Course::from_json(ok).is_ok());
        assert!(Course::from_json("{").is_err());
        let mut c = easy();
        c.start[0] = 30.0; // not over the first stone
        assert!(c.check().is_err());
        let mut c = easy();
        c.stones.truncate(1);
        assert!(c.check().is_err());
        let mut c = easy();
        c.height = f64::NAN;
        assert!(c.check().is_err());
        let mut c = easy();
        c.stones[1].x_left = 0.0; // overlaps stone 0
        assert!(c.check().is_err());
    }
}
