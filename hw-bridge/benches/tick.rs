//! Compute cost of the bridge's 1 kHz tick (estimator + controller, no
//! I/O), on a disk in flight with a plan being tracked, and of a camera
//! frame's update. The wall-clock loop timing over zenoh is
//! `flatland bench loop`.

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use flatland_bridge::{BridgeConfig, BridgeCore, Frame, Joint};
use flatland_proto::RigGoal;
use flatland_proto::rig::{BatTarget, ValidRigPlan, validate_goal};

fn core() -> BridgeCore {
    let mut c = BridgeCore::new(BridgeConfig::default(), 0.0, Joint::default()).unwrap();
    let goal = RigGoal {
        sequence: 1,
        mode: 2,
        goal: Some(flatland_proto::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        weights: vec![],
        ..RigGoal::default()
    };
    c.set_goal(validate_goal(&goal).unwrap(), 0.0);
    for k in 0..10 {
        let t = k as f64 / 60.0;
        let f = Frame {
            stamp: t,
            x: 20.0 + 2.0 * t,
            y: 60.0 - 42.75 * t * t,
            phi: 0.0,
        };
        c.tick(t + 0.02, Ok(Joint::default()), [f]);
    }
    let plan = ValidRigPlan {
        sequence: 1,
        estimate_sequence: 100,
        goal_sequence: 1,
        state_stamp: 0.2,
        bats: vec![BatTarget {
            time: 1.0,
            theta: 0.1,
            theta_dot: 0.5,
        }],
        reach_bats_left: 0,
        planner_id: "bench".into(),
        bridge_epoch: c.epoch(),
        pass: false,
    };
    let _ = c.offer_plan(&plan, 0.2);
    c
}

fn ticks(c: &mut Criterion) {
    let mut bridge = core();
    let mut t = 0.2;
    c.bench_function("bridge tick, no frame", |b| {
        b.iter(|| {
            t += 1e-6;
            black_box(bridge.tick(black_box(t), Ok(Joint::default()), []));
        })
    });
    let mut bridge = core();
    let mut t = 0.2;
    c.bench_function("bridge tick with a camera frame", |b| {
        b.iter(|| {
            t += 1e-6;
            let f = Frame {
                stamp: t - 0.02,
                x: 20.4,
                y: 58.0,
                phi: 0.0,
            };
            black_box(bridge.tick(black_box(t), Ok(Joint::default()), [f]));
        })
    });
}

criterion_group!(benches, ticks);
criterion_main!(benches);
