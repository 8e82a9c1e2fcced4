//! `flatland goal`, `flatland bridge` and `flatland bench loop` as a user
//! runs them.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::flatland;

#[test]
fn bad_goals_and_bridge_flags_are_input_errors() {
    for args in [
        &["goal", "dance"][..],
        &["goal", "juggle"][..],
        &["goal", "reach", "--goal", "35,35"][..],
        &["goal", "juggle", "--goal", "nan,35"][..],
        &["goal", "juggle", "--goal", "35,35", "--weights", "1,2"][..],
        &["bridge"][..],
        &["bridge", "--sim", "--rig", "a/b"][..],
        &["bridge", "--sim", "--state", "1,1,0,0,0,0"][..],
    ] {
        let out = flatland(args, None);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.lines().any(|l| l.starts_with("error: ")),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn bench_loop_reports_the_loop_timing() {
    let out = flatland(&["bench", "loop", "--seconds", "4", "--json"], None);
    assert_eq!(out.status.code(), Some(0));
    let line = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert!(v["ticks"].as_u64().unwrap() >= 3000, "{v}");
    assert!(v["tick_jitter_us"]["count"].as_u64().unwrap() >= 3000);
    assert!(v["plans_applied"].as_u64().unwrap() >= 10, "{v}");
    assert_eq!(v["bad_messages"].as_u64(), Some(0));
}
