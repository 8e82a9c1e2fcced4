//! Validation of the rig messages: what the bridge and the per-rig loop
//! accept from the wire. Each `decode_*` refuses oversized payloads unread,
//! then checks every number it hands on.

use flatland_core::table::TablePose as CorePose;
use flatland_core::{DiskState as CoreState, TableBounds as CoreTableBounds, Weights};

use crate::{
    CameraFrame, Estimate, JointReading, RigGoal, RigMode, RigPlan, TablePose, WireError, decode,
    plan_error::Code, state_in, weights_in,
};

/// A pose from the wire: unset is the origin facing +x, facing 0 reads as
/// +1; a pivot that is not finite or a facing other than +-1 is refused.
pub fn pose_from_wire(p: Option<&TablePose>) -> Result<CorePose, WireError> {
    let Some(p) = p else {
        return Ok(CorePose::ORIGIN);
    };
    let facing = if p.facing == 0 { 1 } else { p.facing };
    CorePose::new(p.x, p.y, f64::from(facing))
        .map_err(|e| WireError::new(Code::BadRequest, e.to_string()))
}

/// A pose for the wire.
pub fn pose_to_wire(p: &CorePose) -> TablePose {
    TablePose {
        x: p.x,
        y: p.y,
        facing: if p.facing < 0.0 { -1 } else { 1 },
    }
}

/// What a RALLY goal adds: the partner and where to pass.
#[derive(Debug, Clone, PartialEq)]
pub struct RallyGoal {
    /// The partner rig's name.
    pub partner: String,
    /// Its batter on the table.
    pub partner_pose: CorePose,
    /// The pass's apex, table frame, cm: the partner's reception point.
    pub pass_to: (f64, f64),
}

/// A goal that passed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGoal {
    /// The sender's counter.
    pub sequence: u64,
    /// What the rig should do.
    pub mode: RigMode,
    /// The goal state (JUGGLE reads only x and y).
    pub goal: CoreState,
    /// Explicit weights, or `None` for the mode's default.
    pub weights: Option<Weights>,
    /// RALLY: the partner and the pass.
    pub rally: Option<RallyGoal>,
    /// The message as received, to echo in estimates.
    pub wire: RigGoal,
}

/// Check a RigGoal. STOP needs no goal state; the other modes need a finite one.
pub fn validate_goal(g: &RigGoal) -> Result<ValidGoal, WireError> {
    let mode = RigMode::try_from(g.mode)
        .map_err(|_| WireError::new(Code::BadRequest, format!("unknown rig mode {}", g.mode)))?;
    let goal = match mode {
        RigMode::Unspecified | RigMode::Stop => g
            .goal
            .as_ref()
            .map(crate::state_from_wire)
            .filter(CoreState::is_finite)
            .unwrap_or_default(),
        RigMode::Juggle | RigMode::Reach | RigMode::Rally => {
            state_in(g.goal.as_ref(), Code::InvalidGoal, "goal")?
        }
    };
    let weights = weights_in(&g.weights)?;
    let rally = if mode == RigMode::Rally {
        if g.partner.is_empty()
            || g.partner.len() > 64
            || g.partner.contains(['/', '*', '$', '?', '#'])
        {
            return Err(WireError::new(
                Code::InvalidGoal,
                format!(
                    "rally partner {:?} must be a rig name (one plain key chunk)",
                    g.partner
                ),
            ));
        }
        let pass_to = g
            .pass_to
            .as_ref()
            .map(|p| (p.x, p.y))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .ok_or_else(|| {
                WireError::new(Code::InvalidGoal, "rally needs a finite pass_to place")
            })?;
        Some(RallyGoal {
            partner: g.partner.clone(),
            partner_pose: pose_from_wire(g.partner_pose.as_ref())?,
            pass_to,
        })
    } else {
        None
    };
    Ok(ValidGoal {
        sequence: g.sequence,
        mode,
        goal,
        weights,
        rally,
        wire: g.clone(),
    })
}

/// A JUGGLE, REACH or STOP goal from a mode's name and its numbers, as
/// `flatland goal` and `flatland view` send it: juggle takes the apex
/// (x, y) (or six numbers, of which x and y count), reach the full state
/// (x, y, phi, xd, yd, phid), stop none; `weights` empty for the mode's
/// default, else six. RALLY needs more than numbers: see [`RigGoal`]'s
/// fields. Checked as a bridge would check it.
///
/// ```
/// use flatland_proto::rig::goal_from_numbers;
/// let g = goal_from_numbers("reach", &[35.0, 35.0, 0.0, 0.0, 0.0, 2.0], &[], 7).unwrap();
/// assert_eq!(g.sequence, 7);
/// assert!(goal_from_numbers("juggle", &[f64::NAN, 35.0], &[], 1).is_err());
/// assert!(goal_from_numbers("reach", &[35.0, 35.0], &[], 1).is_err());
/// assert!(goal_from_numbers("dance", &[], &[], 1).is_err());
/// ```
pub fn goal_from_numbers(
    mode: &str,
    numbers: &[f64],
    weights: &[f64],
    sequence: u64,
) -> Result<RigGoal, WireError> {
    let (mode, need) = match mode {
        "juggle" => (RigMode::Juggle, 2),
        "reach" => (RigMode::Reach, 6),
        "stop" => (RigMode::Stop, 0),
        m => {
            return Err(WireError::new(
                Code::InvalidGoal,
                format!("the mode must be juggle, reach or stop, got {m:?}"),
            ));
        }
    };
    if need > 0 && !(numbers.len() == need || numbers.len() == 6) {
        return Err(WireError::new(
            Code::InvalidGoal,
            format!(
                "the goal needs {need} numbers for this mode, got {}",
                numbers.len()
            ),
        ));
    }
    let mut a = [0.0; 6];
    let n = numbers.len().min(6);
    a[..n].copy_from_slice(&numbers[..n]);
    let g = RigGoal {
        sequence,
        mode: mode as i32,
        goal: (need > 0).then(|| crate::state_to_wire(&CoreState::from_array(a))),
        weights: weights.to_vec(),
        ..RigGoal::default()
    };
    validate_goal(&g)?;
    Ok(g)
}

/// Decode and check a RigGoal.
pub fn decode_goal(bytes: &[u8]) -> Result<ValidGoal, WireError> {
    validate_goal(&decode::<RigGoal>(bytes)?)
}

/// An estimate that passed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidEstimate {
    /// The bridge's counter.
    pub sequence: u64,
    /// Bridge clock, s.
    pub stamp: f64,
    /// The disk's state at `stamp`.
    pub state: CoreState,
    /// s since the last camera frame.
    pub measurement_age: f64,
    /// Impacts registered by the bridge.
    pub bats: u64,
    /// The bridge's run.
    pub bridge_epoch: u64,
    /// The rig's goal (mode UNSPECIFIED when the estimate carries none).
    pub goal: ValidGoal,
    /// The rig's batter on the table; `state` is in its frame.
    pub pose: CorePose,
    /// The table the disk flies on, table frame (checked: no NaN, each
    /// side a non-empty range).
    pub table: CoreTableBounds,
    /// The planner whose plan the bridge applied last ("" before the
    /// first): the rig's incumbent planner.
    pub planner_id: String,
    /// The bridge held for want of the incumbent's plans since its last.
    pub planner_silent: bool,
}

/// Decode and check an Estimate.
pub fn decode_estimate(bytes: &[u8]) -> Result<ValidEstimate, WireError> {
    let e = decode::<Estimate>(bytes)?;
    let state = state_in(e.state.as_ref(), Code::InvalidState, "state")?;
    if !(e.stamp.is_finite() && e.measurement_age.is_finite() && e.measurement_age >= 0.0) {
        return Err(WireError::new(
            Code::BadRequest,
            "stamp and measurement_age must be finite, measurement_age >= 0",
        ));
    }
    let goal = match &e.goal {
        Some(g) => validate_goal(g)?,
        None => validate_goal(&RigGoal::default())?,
    };
    Ok(ValidEstimate {
        sequence: e.sequence,
        stamp: e.stamp,
        state,
        measurement_age: e.measurement_age,
        bats: e.bats,
        bridge_epoch: e.bridge_epoch,
        goal,
        pose: pose_from_wire(e.pose.as_ref())?,
        table: match &e.table {
            Some(t) => crate::table_from_wire(t)
                .validate()
                .map_err(|e| WireError::new(Code::BadRequest, format!("table: {e}")))?,
            None => CoreTableBounds::SIMULATED,
        },
        planner_id: e.planner_id,
        planner_silent: e.planner_silent,
    })
}

/// One bat of a rig plan, as the bridge executes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatTarget {
    /// Impact time on the bridge's clock, s (state_stamp + the bat's time).
    pub time: f64,
    /// Batter angle at impact, rad.
    pub theta: f64,
    /// Batter velocity at impact, rad/s.
    pub theta_dot: f64,
}

/// A rig plan that passed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidRigPlan {
    /// The planner's counter.
    pub sequence: u64,
    /// The estimate it answers: the bridge's order of plans.
    pub estimate_sequence: u64,
    /// The goal it serves.
    pub goal_sequence: u64,
    /// The stamp of the estimate it answers, bridge clock, s.
    pub state_stamp: f64,
    /// Bats in time order, on the bridge's clock.
    pub bats: Vec<BatTarget>,
    /// REACH: bats of the three-bat still to make.
    pub reach_bats_left: u32,
    /// The planner that made it.
    pub planner_id: String,
    /// The bridge run whose estimate it answers.
    pub bridge_epoch: u64,
    /// RALLY: a pass (else a receive).
    pub pass: bool,
}

/// Most bats one rig plan may carry.
const MAX_RIG_BATS: usize = 8;

/// Decode and check a RigPlan: a feasible plan with finite, time-ordered
/// bats after its state stamp.
pub fn decode_rig_plan(bytes: &[u8]) -> Result<ValidRigPlan, WireError> {
    let r = decode::<RigPlan>(bytes)?;
    let p = r
        .plan
        .as_ref()
        .ok_or_else(|| WireError::new(Code::BadRequest, "rig plan has no plan"))?;
    if !p.feasible {
        return Err(WireError::new(Code::Infeasible, "rig plan is not feasible"));
    }
    if p.impacts.is_empty() || p.impacts.len() > MAX_RIG_BATS {
        return Err(WireError::new(
            Code::BadRequest,
            format!(
                "rig plan must have 1..={MAX_RIG_BATS} bats, got {}",
                p.impacts.len()
            ),
        ));
    }
    if !p.state_stamp.is_finite() {
        return Err(WireError::new(
            Code::BadRequest,
            "state_stamp is not finite",
        ));
    }
    let mut bats = Vec::with_capacity(p.impacts.len());
    let mut last = 0.0;
    for (i, b) in p.impacts.iter().enumerate() {
        if !(b.time.is_finite() && b.theta.is_finite() && b.theta_dot.is_finite()) || b.time <= last
        {
            return Err(WireError::new(
                Code::BadRequest,
                format!(
                    "bat {} has a non-finite or out-of-order time, angle or velocity",
                    i + 1
                ),
            ));
        }
        last = b.time;
        bats.push(BatTarget {
            time: p.state_stamp + b.time,
            theta: b.theta,
            theta_dot: b.theta_dot,
        });
    }
    Ok(ValidRigPlan {
        sequence: r.sequence,
        estimate_sequence: r.estimate_sequence,
        goal_sequence: r.goal_sequence,
        state_stamp: p.state_stamp,
        bats,
        reach_bats_left: r.reach_bats_left,
        planner_id: p.planner_id.clone(),
        bridge_epoch: r.bridge_epoch,
        pass: r.pass,
    })
}

/// Decode and check a camera frame (UDP from a vision process).
pub fn decode_camera_frame(bytes: &[u8]) -> Result<CameraFrame, WireError> {
    let f = decode::<CameraFrame>(bytes)?;
    if !([f.x, f.y, f.phi].iter().all(|v| v.is_finite()) && f.age.is_finite() && f.age >= 0.0) {
        return Err(WireError::new(
            Code::BadRequest,
            "camera frame: x, y, phi must be finite and age >= 0",
        ));
    }
    Ok(f)
}

/// Decode and check an encoder reading (UDP from a motor driver).
pub fn decode_joint_reading(bytes: &[u8]) -> Result<JointReading, WireError> {
    let j = decode::<JointReading>(bytes)?;
    if !(j.theta.is_finite() && j.theta_dot.is_finite()) {
        return Err(WireError::new(
            Code::BadRequest,
            "joint reading: theta and theta_dot must be finite",
        ));
    }
    Ok(j)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::{DiskState, TablePlace};

    fn rally_goal() -> RigGoal {
        RigGoal {
            sequence: 3,
            mode: RigMode::Rally as i32,
            goal: Some(DiskState {
                x: 55.0,
                y: 35.0,
                ..DiskState::default()
            }),
            partner: "right".into(),
            partner_pose: Some(TablePose {
                x: 150.0,
                y: 0.0,
                facing: -1,
            }),
            pass_to: Some(TablePlace { x: 95.0, y: 35.0 }),
            ..RigGoal::default()
        }
    }

    #[test]
    fn a_rally_goal_names_its_partner_and_pass_and_bad_ones_are_refused() {
        let g = validate_goal(&rally_goal()).unwrap();
        let r = g.rally.unwrap();
        assert_eq!(r.partner, "right");
        assert_eq!(r.partner_pose, CorePose::new(150.0, 0.0, -1.0).unwrap());
        assert_eq!(r.pass_to, (95.0, 35.0));
        let bad = |f: fn(&mut RigGoal)| {
            let mut m = rally_goal();
            f(&mut m);
            validate_goal(&m).unwrap_err()
        };
        assert_eq!(bad(|m| m.partner.clear()).code, Code::InvalidGoal);
        assert_eq!(bad(|m| m.partner = "a/b".into()).code, Code::InvalidGoal);
        assert_eq!(bad(|m| m.pass_to = None).code, Code::InvalidGoal);
        assert_eq!(
            bad(|m| m.pass_to = Some(TablePlace {
                x: f64::NAN,
                y: 0.0
            }))
            .code,
            Code::InvalidGoal
        );
        assert_eq!(
            bad(|m| m.partner_pose.as_mut().unwrap().facing = 2).code,
            Code::BadRequest
        );
        assert_eq!(
            bad(|m| m.partner_pose.as_mut().unwrap().x = f64::INFINITY).code,
            Code::BadRequest
        );
        assert_eq!(bad(|m| m.goal = None).code, Code::InvalidGoal);
        // Outside RALLY the fields are ignored; an unset pose is the origin.
        let mut j = rally_goal();
        j.mode = RigMode::Juggle as i32;
        j.partner.clear();
        assert!(validate_goal(&j).unwrap().rally.is_none());
        assert_eq!(pose_from_wire(None).unwrap(), CorePose::ORIGIN);
        let p = CorePose::new(150.0, 0.0, -1.0).unwrap();
        assert_eq!(pose_from_wire(Some(&pose_to_wire(&p))).unwrap(), p);
    }
}
