//! The rig messages' decoders take any bytes without panicking, and refuse
//! what is not finite or not ordered.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_proto::rig::{
    decode_camera_frame, decode_estimate, decode_goal, decode_joint_reading, decode_rig_plan,
};
use flatland_proto::{self as pb, MAX_PAYLOAD};
use proptest::prelude::*;
use prost::Message;

/// CI's count, or `FLATLAND_FUZZ_CASES` for a long run.
fn cases(default: u32) -> u32 {
    std::env::var("FLATLAND_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(5000)))]
    #[test]
    fn any_bytes_decode_or_refuse(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode_estimate(&bytes);
        let _ = decode_goal(&bytes);
        let _ = decode_rig_plan(&bytes);
        let _ = decode_camera_frame(&bytes);
        let _ = decode_joint_reading(&bytes);
    }

    #[test]
    fn a_plan_decodes_to_bridge_times(stamp in -1e3f64..1e3, t1 in 0.01f64..3.0, dt in 0.01f64..3.0) {
        let bat = |time| pb::Bat { time, theta: 0.1, theta_dot: 0.5, ..pb::Bat::default() };
        let p = pb::RigPlan {
            estimate_sequence: 7,
            plan: Some(pb::Plan { feasible: true, state_stamp: stamp, impacts: vec![bat(t1), bat(t1 + dt)], ..pb::Plan::default() }),
            ..pb::RigPlan::default()
        };
        let v = decode_rig_plan(&p.encode_to_vec()).unwrap();
        prop_assert_eq!(v.estimate_sequence, 7);
        prop_assert!((v.bats[0].time - (stamp + t1)).abs() < 1e-9);
        prop_assert!(v.bats[1].time > v.bats[0].time);
    }
}

#[test]
fn refusals() {
    let bat = |time, theta| pb::Bat {
        time,
        theta,
        theta_dot: 0.5,
        ..pb::Bat::default()
    };
    let plan = |impacts, feasible| pb::RigPlan {
        plan: Some(pb::Plan {
            feasible,
            impacts,
            ..pb::Plan::default()
        }),
        ..pb::RigPlan::default()
    };
    assert!(decode_rig_plan(&plan(vec![bat(0.5, 0.1)], true).encode_to_vec()).is_ok());
    assert!(decode_rig_plan(&plan(vec![bat(0.5, 0.1)], false).encode_to_vec()).is_err());
    assert!(decode_rig_plan(&plan(vec![], true).encode_to_vec()).is_err());
    assert!(decode_rig_plan(&plan(vec![bat(0.5, f64::NAN)], true).encode_to_vec()).is_err());
    assert!(
        decode_rig_plan(&plan(vec![bat(0.5, 0.1), bat(0.4, 0.1)], true).encode_to_vec()).is_err()
    );
    assert!(decode_rig_plan(&pb::RigPlan::default().encode_to_vec()).is_err());
    assert!(decode_rig_plan(&vec![0u8; MAX_PAYLOAD + 1]).is_err());
    let est = pb::Estimate {
        stamp: 1.0,
        state: Some(pb::DiskState {
            x: f64::INFINITY,
            ..Default::default()
        }),
        ..Default::default()
    };
    assert!(decode_estimate(&est.encode_to_vec()).is_err());
    let est = pb::Estimate {
        stamp: 1.0,
        state: Some(pb::DiskState {
            x: 30.0,
            y: 30.0,
            ..Default::default()
        }),
        measurement_age: -1.0,
        ..Default::default()
    };
    assert!(decode_estimate(&est.encode_to_vec()).is_err());
    let goal = pb::RigGoal {
        mode: 9,
        ..Default::default()
    };
    assert!(decode_goal(&goal.encode_to_vec()).is_err());
    let goal = pb::RigGoal {
        mode: pb::RigMode::Reach as i32,
        ..Default::default()
    };
    assert!(
        decode_goal(&goal.encode_to_vec()).is_err(),
        "reach needs a goal state"
    );
    let stop = pb::RigGoal {
        mode: pb::RigMode::Stop as i32,
        ..Default::default()
    };
    assert!(decode_goal(&stop.encode_to_vec()).is_ok());
    let frame = pb::CameraFrame {
        x: 1.0,
        y: 2.0,
        phi: 0.0,
        age: -0.1,
        sequence: 1,
    };
    assert!(decode_camera_frame(&frame.encode_to_vec()).is_err());
    let j = pb::JointReading {
        sequence: 1,
        theta: f64::NAN,
        theta_dot: 0.0,
    };
    assert!(decode_joint_reading(&j.encode_to_vec()).is_err());
}

/// An estimate's table: unset is the simulated table, a set one is read
/// side by side (an unset side has no edge), and a NaN or an empty range
/// is refused with a message that names the table.
#[test]
fn an_estimates_table_is_read_and_checked() {
    use flatland_core::TableBounds;
    let est = |table| pb::Estimate {
        stamp: 1.0,
        state: Some(pb::DiskState {
            x: 30.0,
            y: 30.0,
            ..Default::default()
        }),
        table,
        ..Default::default()
    };
    let read = |table| decode_estimate(&est(table).encode_to_vec());
    assert_eq!(read(None).unwrap().table, TableBounds::SIMULATED);
    let wide = TableBounds {
        x_max: 180.0,
        ..TableBounds::SIMULATED
    };
    assert_eq!(read(Some(pb::table_to_wire(&wide))).unwrap().table, wide);
    let open = pb::TableBounds {
        y_max: Some(90.0),
        ..Default::default()
    };
    assert_eq!(
        read(Some(open)).unwrap().table,
        TableBounds {
            y_max: 90.0,
            ..TableBounds::UNBOUNDED
        }
    );
    for bad in [
        pb::TableBounds {
            x_min: Some(f64::NAN),
            ..Default::default()
        },
        pb::TableBounds {
            y_min: Some(50.0),
            y_max: Some(40.0),
            ..Default::default()
        },
    ] {
        let e = read(Some(bad)).unwrap_err();
        assert_eq!(e.code, pb::plan_error::Code::BadRequest);
        assert!(e.message.contains("table"), "{}", e.message);
    }
}
