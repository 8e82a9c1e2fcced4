//! `flatland serve` and remote `flatland plan` end to end: real processes on
//! loopback (multicast scouting off by default), SIGTERM shutdown.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Proc as Serve, free_port, signal, wait_exit};

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

#[test]
fn remote_plan_matches_local_and_sigterm_stops_the_server() {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut serve = Serve(
        Command::new(env!("CARGO_BIN_EXE_flatland"))
            .args(["serve", "--listen", &endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let args = [
        "plan",
        "--kind",
        "three",
        "--state",
        "40,40,0,5,20,10",
        "--goal",
        "35,35,0,0,0,2",
        "--json",
    ];
    let remote = Command::new(env!("CARGO_BIN_EXE_flatland"))
        .args(args)
        .args(["--connect", &endpoint, "--timeout", "20"])
        .output()
        .unwrap();
    eprintln!("remote stderr: {}", String::from_utf8_lossy(&remote.stderr));
    assert!(remote.status.success());
    let local = Command::new(env!("CARGO_BIN_EXE_flatland"))
        .args(args)
        .arg("--local")
        .output()
        .unwrap();
    assert!(local.status.success());
    let (r, l): (Value, Value) = (
        serde_json::from_slice(&remote.stdout).unwrap(),
        serde_json::from_slice(&local.stdout).unwrap(),
    );
    // The planner is deterministic: the same plan, reported the same way.
    for key in [
        "controls",
        "objective",
        "exact",
        "feasible",
        "violations",
        "bats",
        "final_state",
        "evaluations",
        "termination",
    ] {
        assert_eq!(r[key], l[key], "{key}");
    }
    assert!(r["planner_id"].as_str().is_some_and(|s| !s.is_empty()));
    // SIGTERM: a clean stop.
    signal(serve.0.id(), "-TERM");
    let status =
        wait_exit(&mut serve.0, Duration::from_secs(10)).expect("serve did not stop on SIGTERM");
    assert!(status.success(), "{status:?}");
}

#[test]
fn remote_plan_without_a_planner_fails_cleanly() {
    let port = free_port();
    let out = Command::new(env!("CARGO_BIN_EXE_flatland"))
        .args([
            "plan",
            "--state",
            "15,60,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
            "--timeout",
            "1",
        ])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("no planner"), "{err}");
}
