//! The demo's recording (`flatland demo --record FILE`) and its reading
//! back (`flatland plot FILE`): MCAP when the name ends in `.mcap` (the
//! rig's traffic as `flatland record` writes it, plus the simulator's truth
//! on `sim/<rig>/truth`, `sim/<rig>/bat` and `sim/<rig>/apex`), JSON lines
//! otherwise (docs/record.md).

use std::path::Path;
use std::sync::{Arc, Mutex};

use flatland_bridge::BridgeConfig;
use flatland_client::record::{McapFile, RecordError, is_mcap, read};
use flatland_figures::record::Line;
use flatland_proto::keys::FILE_DESCRIPTOR_SET;
use flatland_proto::{self as pb, RigGoal, RigMode, RigStatus};
use flatland_sim::SimLog;
use prost::Message;

use crate::ScenarioError;

/// The record line of a rig message, from its own stamps.
pub fn line_of(schema: &str, data: &[u8]) -> Option<Line> {
    match schema {
        "flatland.v1.Estimate" => {
            let e = pb::rig::decode_estimate(data).ok()?;
            Some(Line::Estimate {
                t: e.stamp,
                seq: e.sequence,
                state: e.state.to_array(),
                age: e.measurement_age,
            })
        }
        "flatland.v1.RigPlan" => {
            let p = pb::rig::decode_rig_plan(data).ok()?;
            let objective = pb::decode::<pb::RigPlan>(data)
                .ok()
                .and_then(|r| r.plan)
                .map_or(f64::NAN, |p| p.objective);
            Some(Line::Plan {
                t: p.state_stamp,
                estimate: p.estimate_sequence,
                bats: p
                    .bats
                    .iter()
                    .map(|b| [b.time, b.theta, b.theta_dot])
                    .collect(),
                objective,
            })
        }
        "flatland.v1.RigStatus" => {
            let m = pb::decode::<RigStatus>(data).ok()?;
            let batter = pb::BatterState::try_from(m.batter).map_or("unknown".to_string(), |b| {
                b.as_str_name()
                    .trim_start_matches("BATTER_STATE_")
                    .to_lowercase()
            });
            Some(Line::Status {
                t: m.stamp,
                batter,
                theta: m.theta,
                theta_desired: m.theta_desired,
                torque: m.torque,
                faults: m.faults,
            })
        }
        "flatland.v1.SimTruth" => {
            let m = pb::decode::<pb::SimTruth>(data).ok()?;
            Some(Line::Truth {
                t: m.t,
                disk: m.disk.map(|z| pb::state_from_wire(&z).to_array()),
                theta: m.theta,
            })
        }
        "flatland.v1.SimBat" => {
            let m = pb::decode::<pb::SimBat>(data).ok()?;
            Some(Line::Bat {
                t: m.t,
                theta: m.theta,
                theta_dot: m.theta_dot,
                pre: pb::state_from_wire(&m.pre?).to_array(),
                post: pb::state_from_wire(&m.post?).to_array(),
            })
        }
        "flatland.v1.SimApex" => {
            let m = pb::decode::<pb::SimApex>(data).ok()?;
            Some(Line::Apex {
                t: m.t,
                state: pb::state_from_wire(&m.state?).to_array(),
            })
        }
        _ => None,
    }
}

/// A goal's line: it has no stamp, so its time is its receive time on the
/// rig's clock (`clock_zero_ns`: the wall time at which that clock read 0).
fn goal_line(data: &[u8], log_time: u64, clock_zero_ns: i128) -> Option<Line> {
    let g = pb::decode::<RigGoal>(data).ok()?;
    let mode = match RigMode::try_from(g.mode).ok()? {
        RigMode::Juggle => "juggle",
        RigMode::Reach => "reach",
        _ => return None,
    };
    let goal = g.goal.map(|z| pb::state_from_wire(&z).to_array())?;
    Some(Line::Goal {
        t: (i128::from(log_time) - clock_zero_ns) as f64 * 1e-9,
        mode: mode.into(),
        goal,
    })
}

/// The lines of a recording, MCAP or JSON lines, in time order.
pub fn read_lines(path: &str) -> Result<Vec<Line>, ScenarioError> {
    let bytes = std::fs::read(path).map_err(|e| ScenarioError::Io {
        what: format!("reading {path}"),
        source: e,
    })?;
    if !is_mcap(&bytes) {
        let text = String::from_utf8(bytes)
            .map_err(|_| ScenarioError::Input(format!("{path}: neither MCAP nor JSON lines")))?;
        return flatland_figures::record::parse(&text)
            .map_err(|e| ScenarioError::Input(format!("{path}: {e}")));
    }
    let msgs = read(Path::new(path)).map_err(|e| ScenarioError::Input(e.to_string()))?;
    // The rig's clock against the wall: from any estimate, which carries both.
    let zero = msgs
        .iter()
        .find(|m| m.schema == "flatland.v1.Estimate")
        .map_or(0, |m| i128::from(m.log_time) - i128::from(m.publish_time));
    let mut lines: Vec<Line> = msgs
        .iter()
        .filter_map(|m| match m.schema.as_str() {
            "flatland.v1.RigGoal" => goal_line(&m.data, m.log_time, zero),
            s => line_of(s, &m.data),
        })
        .collect();
    lines.sort_by(|x, y| line_time(x).total_cmp(&line_time(y)));
    Ok(lines)
}

/// The simulator's truth into an open recording: `sim/<rig>/truth` every
/// 10 ms, `sim/<rig>/bat` at each contact, `sim/<rig>/apex` at each apex.
/// `clock_zero_ns` is the wall time at which the simulated clock read 0
/// (the log time; the publish time is the simulated clock).
pub fn write_truth(
    file: &mut McapFile,
    rig: &str,
    l: &SimLog,
    clock_zero_ns: u64,
) -> Result<(), RecordError> {
    let ns = |t: f64| (t.max(0.0) * 1e9) as u64;
    let mut put = |what: &str, schema: &str, t: f64, data: Vec<u8>| {
        file.write(
            &format!("sim/{rig}/{what}"),
            schema,
            FILE_DESCRIPTOR_SET,
            &data,
            clock_zero_ns + ns(t),
            ns(t),
        )
    };
    for s in &l.samples {
        let m = pb::SimTruth {
            t: s.time,
            disk: s.disk.map(|z| pb::state_to_wire(&z)),
            theta: s.theta,
        };
        put("truth", "flatland.v1.SimTruth", s.time, m.encode_to_vec())?;
    }
    for i in &l.impacts {
        let m = pb::SimBat {
            t: i.time,
            theta: i.theta,
            theta_dot: i.theta_dot,
            pre: Some(pb::state_to_wire(&i.pre)),
            post: Some(pb::state_to_wire(&i.post)),
        };
        put("bat", "flatland.v1.SimBat", i.time, m.encode_to_vec())?;
    }
    for (t, z) in &l.apexes {
        let m = pb::SimApex {
            t: *t,
            state: Some(pb::state_to_wire(z)),
        };
        put("apex", "flatland.v1.SimApex", *t, m.encode_to_vec())?;
    }
    Ok(())
}

/// The messages recorded, the simulator's truth, in time order, as JSON
/// lines; how many lines.
pub fn write_lines(
    path: &str,
    recorded: &Mutex<Vec<Line>>,
    l: &SimLog,
) -> Result<usize, ScenarioError> {
    let mut lines = recorded
        .lock()
        .map_err(|_| ScenarioError::Poisoned("the record"))?
        .clone();
    lines.extend(l.samples.iter().map(|s| Line::Truth {
        t: s.time,
        disk: s.disk.map(|z| z.to_array()),
        theta: s.theta,
    }));
    lines.extend(l.impacts.iter().map(|i| Line::Bat {
        t: i.time,
        theta: i.theta,
        theta_dot: i.theta_dot,
        pre: i.pre.to_array(),
        post: i.post.to_array(),
    }));
    lines.extend(l.apexes.iter().map(|(t, z)| Line::Apex {
        t: *t,
        state: z.to_array(),
    }));
    lines.sort_by(|x, y| line_time(x).total_cmp(&line_time(y)));
    let mut text = String::new();
    for line in &lines {
        text.push_str(&serde_json::to_string(line)?);
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|e| ScenarioError::Io {
        what: format!("writing {path}"),
        source: e,
    })?;
    Ok(lines.len())
}

fn line_time(l: &Line) -> f64 {
    match l {
        Line::Goal { t, .. }
        | Line::Estimate { t, .. }
        | Line::Plan { t, .. }
        | Line::Status { t, .. }
        | Line::Truth { t, .. }
        | Line::Bat { t, .. }
        | Line::Apex { t, .. } => *t,
    }
}

/// Subscribers that turn the rig's messages into record lines.
pub async fn line_subscribers(
    session: &zenoh::Session,
    cfg: &BridgeConfig,
    out: &Arc<Mutex<Vec<Line>>>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, ScenarioError> {
    let mut subs = Vec::new();
    for (what, schema) in [
        ("estimate", "flatland.v1.Estimate"),
        ("plan", "flatland.v1.RigPlan"),
        ("status", "flatland.v1.RigStatus"),
    ] {
        let out = Arc::clone(out);
        let sub = session
            .declare_subscriber(cfg.key(what))
            .callback(move |s| {
                if let Some(line) = line_of(schema, &s.payload().to_bytes()) {
                    if let Ok(mut v) = out.lock() {
                        v.push(line);
                    }
                }
            })
            .await
            .map_err(ScenarioError::Zenoh)?;
        subs.push(sub);
    }
    Ok(subs)
}

/// How today's planner's plans differ from a recording's (`flatland replay
/// --plan`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplanReport {
    /// Estimates in the recording.
    pub estimates: u64,
    /// Plans in the recording.
    pub recorded_plans: u64,
    /// Plans today's planner made for those estimates.
    pub replanned: u64,
    /// Estimates answered by both (compared).
    pub compared: u64,
    /// ... of which with as many bats, each bat time within 1 ms and each
    /// batter velocity within 1e-3 rad/s.
    pub same_bats: u64,
    /// Estimates the recording answered and today's planner did not (or
    /// the reverse).
    pub answered_by_one: u64,
    /// |first bat time difference| over the compared plans, ms.
    pub first_bat_ms: flatland_core::stats::Spread,
    /// |objective difference| over the compared plans.
    pub objective_diff: flatland_core::stats::Spread,
}

/// Re-plan every recorded estimate, in file order, with today's per-rig
/// planner (a fresh `RigPlanner` per rig, default tuning, so its warm
/// starts follow the recording), and compare with the recorded plan that
/// answered the same estimate. The planner's own determinism is the limit
/// of agreement: its searches stop at a deadline, so a solve that ran out
/// of time in one run may not in the other.
pub fn replan(msgs: &[flatland_client::record::Recorded]) -> ReplanReport {
    use std::collections::HashMap;
    type Key = (String, u64, u64);
    let rig_of = |topic: &str| topic.rsplit('/').nth(1).unwrap_or("").to_string();
    let summary = |p: &pb::rig::ValidRigPlan, objective: f64| {
        (
            p.bats
                .iter()
                .map(|b| (b.time, b.theta_dot))
                .collect::<Vec<_>>(),
            objective,
        )
    };
    let decode_plan = |data: &[u8]| {
        let p = pb::rig::decode_rig_plan(data).ok()?;
        let objective = pb::decode::<pb::RigPlan>(data)
            .ok()
            .and_then(|r| r.plan)
            .map_or(f64::NAN, |p| p.objective);
        Some((
            (p.bridge_epoch, p.estimate_sequence),
            summary(&p, objective),
        ))
    };
    let mut report = ReplanReport::default();
    let mut recorded: HashMap<Key, (Vec<(f64, f64)>, f64)> = HashMap::new();
    for m in msgs.iter().filter(|m| m.schema == "flatland.v1.RigPlan") {
        if let Some(((epoch, seq), s)) = decode_plan(&m.data) {
            report.recorded_plans += 1;
            recorded.insert((rig_of(&m.topic), epoch, seq), s);
        }
    }
    let mut planners: HashMap<String, flatland_server::RigPlanner> = HashMap::new();
    let mut today: HashMap<Key, (Vec<(f64, f64)>, f64)> = HashMap::new();
    for m in msgs.iter().filter(|m| m.schema == "flatland.v1.Estimate") {
        let Ok(est) = pb::rig::decode_estimate(&m.data) else {
            continue;
        };
        report.estimates += 1;
        let rig = rig_of(&m.topic);
        let p = planners.entry(rig.clone()).or_insert_with(|| {
            flatland_server::RigPlanner::new(
                flatland_server::RigLoopConfig::default(),
                &rig,
                "replay",
            )
        });
        let plan = match p.step(&est) {
            flatland_server::Step::Planned(r) | flatland_server::Step::Committed(r) => r,
            _ => continue,
        };
        if let Some((_, s)) = decode_plan(&plan.encode_to_vec()) {
            report.replanned += 1;
            today.insert((rig, est.bridge_epoch, est.sequence), s);
        }
    }
    let (mut first, mut objective) = (Vec::new(), Vec::new());
    for (k, (bats, obj)) in &recorded {
        let Some((bats2, obj2)) = today.get(k) else {
            report.answered_by_one += 1;
            continue;
        };
        report.compared += 1;
        if let (Some(a), Some(b)) = (bats.first(), bats2.first()) {
            first.push((a.0 - b.0).abs() * 1e3);
        }
        objective.push((obj - obj2).abs());
        let same = bats.len() == bats2.len()
            && bats
                .iter()
                .zip(bats2)
                .all(|(a, b)| (a.0 - b.0).abs() <= 1e-3 && (a.1 - b.1).abs() <= 1e-3);
        report.same_bats += u64::from(same);
    }
    report.answered_by_one += today.keys().filter(|k| !recorded.contains_key(*k)).count() as u64;
    report.first_bat_ms = flatland_core::stats::Spread::of(first);
    report.objective_diff = flatland_core::stats::Spread::of(objective);
    report
}
