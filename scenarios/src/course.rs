//! The stepping-stone course (`flatland hop`, the view's demo, the tests):
//! a course's stones and start, a seed, the simulated hopper and its
//! controller on a session the caller gives (connected to a planner), until
//! the hopper has stopped on the last stone (judged from the truth, not
//! from what the controller believes), fallen, or run out of time.

use std::sync::Arc;
use std::time::Duration;

use flatland_core::hopper::{HopperParams, apex_after};
use flatland_hopper::{Course, HopGoal, HopperNodeConfig, HopperNodeReport, run_hopper};
use flatland_sim::{HopperLog, HopperSensor, HopperSim, HopperSimConfig};
use serde::Serialize;
use zenoh::Session;

use crate::ScenarioError;

/// How to fly a course.
#[derive(Debug, Clone, PartialEq)]
pub struct CourseOptions {
    /// Noise seed.
    pub seed: u64,
    /// Camera-like estimate noise ([`HopperSensor::noisy`]) or none.
    pub noisy: bool,
    /// Give up after this long, s (hopper time = wall time).
    pub max_time: f64,
    /// The node's settings.
    pub node: HopperNodeConfig,
}

impl Default for CourseOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            noisy: false,
            max_time: 40.0,
            node: HopperNodeConfig::default(),
        }
    }
}

/// One touchdown of a course run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Foothold {
    /// Touchdown time, s.
    pub time: f64,
    /// The stone landed on.
    pub stone: usize,
    /// Where the foot came down, cm.
    pub foot_x: f64,
    /// Foot to the stone's centre, cm.
    pub from_centre: f64,
    /// Foot to the stone's nearer edge, cm.
    pub edge_distance: f64,
    /// It landed on the stone the course wanted at that hop (the first
    /// from the start, then the next one, the last once there).
    pub on_stone: bool,
    /// The apex after it: height above the stone, cm, and forward speed.
    pub apex_height: f64,
    /// cm/s.
    pub apex_speed: f64,
}

/// A course run.
#[derive(Debug, Clone, Serialize)]
pub struct CourseReport {
    /// The course's name.
    pub course: String,
    /// The seed.
    pub seed: u64,
    /// Touchdowns.
    pub hops: usize,
    /// Every touchdown.
    pub footholds: Vec<Foothold>,
    /// Stopped on the last stone: an apex over it (within 3 cm of its
    /// centre) at under 3 cm/s, from the truth.
    pub finished: bool,
    /// Falls (at most one: a fall ends the run), with why.
    pub falls: Vec<String>,
    /// The controller's side.
    pub controller: HopperNodeReport,
    /// Hopper time flown, s.
    pub time: f64,
    /// The true path (for figures).
    #[serde(skip)]
    pub log: HopperLog,
    /// The simulated hopper's model (for figures).
    #[serde(skip)]
    pub params: HopperParams,
    /// Its body's radius, cm.
    #[serde(skip)]
    pub body_radius: f64,
}

/// Whether the log shows the hopper stopped on stone `last`.
fn stopped_on(log: &HopperLog, course: &Course, last: usize) -> bool {
    let s = &course.stones[last];
    let centre = 0.5 * (s.x_left + s.x_right);
    let Some(td) = log.touchdowns.last() else {
        return false;
    };
    td.stone == last
        && log
            .apexes
            .last()
            .is_some_and(|(t, a)| *t > td.time && (a.x - centre).abs() <= 3.0 && a.xd.abs() <= 3.0)
}

/// Fly `course` with the controller on `session` (which must reach a
/// planner), the simulated hopper in this process.
pub async fn fly_course(
    session: Session,
    course: &Course,
    opts: &CourseOptions,
) -> Result<CourseReport, ScenarioError> {
    course.check()?;
    let sim = HopperSim::new(HopperSimConfig {
        seed: opts.seed,
        stones: course.stones.clone(),
        initial: course.start,
        sensor: if opts.noisy {
            HopperSensor::noisy()
        } else {
            HopperSensor::default()
        },
        ..HopperSimConfig::default()
    })?;
    let log = sim.log();
    let body_radius = sim.config().body_radius;
    let terrain = sim.terrain().clone();
    let params = *sim.params();
    let last = course.stones.len() - 1;
    let watch = Arc::clone(&log);
    let course_c = course.clone();
    let max_time = opts.max_time;
    let done = async move {
        let mut extra = None;
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let Ok(l) = watch.lock() else { return };
            if l.fall.is_some() || l.time > max_time {
                return;
            }
            // Stopped on the last stone: one more hop there, then end.
            if stopped_on(&l, &course_c, last) {
                let n = l.touchdowns.len();
                if extra.is_some_and(|k| n > k) {
                    return;
                }
                extra.get_or_insert(n);
            }
        }
    };
    let goal = HopGoal::Course {
        height: course.height,
        speed: course.speed,
    };
    let controller =
        run_hopper(session, opts.node.clone(), sim, terrain, params, goal, done).await?;
    // The sim was dropped with the loop: the log is complete.
    let log = log.lock().map(|l| l.clone()).unwrap_or_default();
    let g = params.gravity();
    let mut footholds = Vec::with_capacity(log.touchdowns.len());
    let mut want = 0usize;
    for td in &log.touchdowns {
        let s = &course.stones[td.stone];
        let (apex, _) = apex_after(g, &td.post, td.time);
        footholds.push(Foothold {
            time: td.time,
            stone: td.stone,
            foot_x: td.foot_x,
            from_centre: td.foot_x - 0.5 * (s.x_left + s.x_right),
            edge_distance: td.edge_distance,
            on_stone: td.stone == want,
            apex_height: apex.y - s.top,
            apex_speed: apex.xd,
        });
        if td.stone == want && want < last {
            want += 1;
        }
    }
    Ok(CourseReport {
        course: course.name.clone(),
        seed: opts.seed,
        hops: footholds.len(),
        finished: stopped_on(&log, course, last),
        falls: log
            .fall
            .iter()
            .map(|(t, w)| format!("{w} at {t:.2} s"))
            .collect(),
        footholds,
        controller,
        time: log.time,
        log,
        params,
        body_radius,
    })
}

/// Fly `course` against a planner in this process
/// ([`crate::harness::LocalPlanner`]): what `flatland hop` runs. The first
/// request waits for the planner's liveliness, so no time is lost to a
/// planner not yet up.
pub async fn fly_local(
    course: &Course,
    opts: &CourseOptions,
) -> Result<CourseReport, ScenarioError> {
    let local = crate::harness::LocalPlanner::start().await?;
    let alive = format!("{}/planner/alive/*", opts.node.prefix);
    let r =
        match crate::harness::wait_alive(&local.robot_session, &alive, crate::harness::BRIDGE_WAIT)
            .await
        {
            Ok(()) => fly_course(local.robot_session.clone(), course, opts).await,
            Err(e) => Err(e),
        };
    local.stop().await?;
    r
}
