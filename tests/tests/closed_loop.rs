//! The closed loop without a network: the simulated rig, the bridge's tick
//! and the per-rig planner, messages passing through their wire encoding
//! with a fixed 2 ms delivery delay, all in simulated time. Deterministic
//! and quick; the zenoh tests (rig.rs) run the same loop for real.

use crate::common::shared_turn_blocking;
use flatland_bridge::{BridgeConfig, BridgeCore, Rig};
use flatland_core::{DiskState, wrap_angle};
use flatland_proto::rig::{decode_estimate, decode_goal, decode_rig_plan};
use flatland_proto::{RigGoal, RigMode};
use flatland_server::{RigLoopConfig, RigPlanner, Step};
use flatland_sim::{SimConfig, SimLog, SimRig};
use prost::Message;

pub use crate::sim_bridge::goal;

/// Run rig + bridge + planner for `seconds` of rig time.
pub fn run_offline(sim: SimConfig, goal: &RigGoal, seconds: f64) -> (SimLog, u64) {
    run_offline_then(sim, goal, None, seconds)
}

/// [`run_offline`], switching to `then.1` once `then.0` apexes are seen.
pub fn run_offline_then(
    sim: SimConfig,
    goal: &RigGoal,
    then: Option<(usize, &RigGoal)>,
    seconds: f64,
) -> (SimLog, u64) {
    let mut rig = SimRig::new(SimConfig { speed: 0.0, ..sim }).unwrap();
    let log = rig.log();
    let cfg = BridgeConfig::default();
    let mut core = BridgeCore::new(cfg, 0.0, rig.joint().unwrap()).unwrap();
    core.set_goal(decode_goal(&goal.encode_to_vec()).unwrap(), 0.0);
    let mut planner = RigPlanner::new(RigLoopConfig::default(), "sim", "offline");
    let mut pending: Vec<(f64, Vec<u8>)> = Vec::new();
    let mut t = 0.0;
    let mut frames = Vec::new();
    while t < seconds {
        t += 0.001;
        rig.wait_until(t);
        pending.retain(|(at, bytes)| {
            if *at <= t + 1e-12 {
                let _ = core.offer_plan(&decode_rig_plan(bytes).unwrap(), t);
                false
            } else {
                true
            }
        });
        frames.clear();
        while let Some(f) = rig.next_frame() {
            frames.push(f);
        }
        let out = core.tick(t, rig.joint(), frames.drain(..));
        rig.command(out.torque);
        if let Some(e) = out.estimate {
            let est = decode_estimate(&e.encode_to_vec()).unwrap();
            let step = planner.step(&est);
            if std::env::var("FLATLAND_TRACE").is_ok() {
                match &step {
                    Step::Planned(p) => {
                        let q = p.plan.as_ref().unwrap();
                        eprintln!(
                            "{t:.3} est {} bats {} left {} u {:.4?} g {:.2e} warm {}",
                            est.sequence,
                            est.bats,
                            p.reach_bats_left,
                            q.controls,
                            q.objective,
                            q.warm
                        );
                    }
                    Step::Failed(w) => eprintln!("{t:.3} failed {w}"),
                    _ => {}
                }
            }
            if let Step::Planned(p) | Step::Committed(p) = step {
                pending.push((t + 0.002, p.encode_to_vec()));
            }
        }
        if let Some((n, g)) = then {
            if log.lock().unwrap().apexes.len() == n && core.goal().sequence != g.sequence {
                eprintln!("{t:.3} goal switch");
                core.set_goal(decode_goal(&g.encode_to_vec()).unwrap(), t);
            }
        }
        if log.lock().unwrap().lost_at.is_some() {
            break;
        }
    }
    let refused = core.counts().1;
    let l = log.lock().unwrap().clone();
    (l, refused)
}

/// Distance of each apex from (gx, gy), cm.
pub fn apex_errors(log: &SimLog, gx: f64, gy: f64) -> Vec<f64> {
    log.apexes
        .iter()
        .map(|(_, z)| (z.x - gx).hypot(z.y - gy))
        .collect()
}

/// The best match of the true path with a full goal state: (position cm,
/// velocity cm/s, |phi| mod 2 pi rad, |phid| rad/s) at the sample where all
/// four, scaled by the tolerances (1, 2, 0.1, 0.5), are worst-best.
pub fn closest_to(log: &SimLog, g: [f64; 6], after: f64) -> [f64; 4] {
    let mut best = [f64::INFINITY; 4];
    let mut best_score = f64::INFINITY;
    for s in log.samples.iter().filter(|s| s.time >= after) {
        let Some(z) = s.disk else { continue };
        let e = errors(&z, g);
        let score = (e[0] / 1.0).max(e[1] / 2.0).max(e[2] / 0.1).max(e[3] / 0.5);
        if score < best_score {
            best_score = score;
            best = e;
        }
    }
    best
}

fn errors(z: &DiskState, g: [f64; 6]) -> [f64; 4] {
    [
        (z.x - g[0]).hypot(z.y - g[1]),
        (z.xd - g[3]).hypot(z.yd - g[4]),
        wrap_angle(z.phi - g[2]).abs(),
        (z.phid - g[5]).abs(),
    ]
}

#[test]
fn offline_drop_settles_into_a_juggle() {
    let _turn = shared_turn_blocking();
    let (log, _) = run_offline(
        SimConfig::default(),
        &goal(RigMode::Juggle, [35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        30.0,
    );
    let e = apex_errors(&log, 35.0, 35.0);
    eprintln!(
        "bats {} lost {:?} apex errors {e:.3?}",
        log.impacts.len(),
        log.lost_why
    );
    assert!(log.lost_at.is_none(), "{:?}", log.lost_why);
    assert!(e.len() >= 15);
    assert!(e[10..15].iter().all(|d| *d < 1.5), "{e:?}");
}

#[test]
fn offline_reach_figure_9_goal() {
    let _turn = shared_turn_blocking();
    let sim = SimConfig {
        initial: [40.0, 40.0, 0.0, 5.0, 20.0, 10.0],
        ..SimConfig::default()
    };
    let g = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];
    let (log, _) = run_offline(sim, &goal(RigMode::Reach, g), 9.0);
    let e = closest_to(&log, g, 0.0);
    eprintln!(
        "bats {:?} closest {e:.3?}",
        log.impacts.iter().map(|i| i.time).collect::<Vec<_>>()
    );
    assert!(
        e[0] <= 1.0 && e[1] <= 2.0 && e[2] <= 0.1 && e[3] <= 0.5,
        "{e:?}"
    );
}

#[test]
#[ignore = "diagnostic: the demo's reach from a juggle"]
fn offline_reach_from_a_juggle() {
    let _turn = shared_turn_blocking();
    let g = [35.0, 35.0, 0.0, 0.0, 0.0, 2.0];
    let mut reach = goal(RigMode::Reach, g);
    reach.sequence = 2;
    let (log, _) = run_offline_then(
        SimConfig::default(),
        &goal(RigMode::Juggle, [35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        Some((12, &reach)),
        45.0,
    );
    let t0 = log.apexes.get(11).map_or(0.0, |a| a.0);
    let e = closest_to(&log, g, t0);
    eprintln!(
        "bats {:?} closest {e:.3?}",
        log.impacts.iter().map(|i| i.time).collect::<Vec<_>>()
    );
}
