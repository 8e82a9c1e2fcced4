//! `flatland simulate` end to end: the binary, its JSON and its exit codes.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::flatland;

use serde_json::Value;

const FIG9: [&str; 5] = [
    "simulate",
    "--state",
    "40,40,0,5,20,10",
    "--controls",
    "1.189,0.70019,2.521,-0.27374,1.278,0.50980,0.87",
];

#[test]
fn figure9_json() {
    let mut args = FIG9.to_vec();
    args.push("--json");
    let out = flatland(&args, None);
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let bats = v["bats"].as_array().expect("bats");
    assert_eq!(bats.len(), 3);
    for (b, (theta, time)) in bats
        .iter()
        .zip([(-0.0580, 1.189), (0.1189, 3.710), (-0.1034, 4.988)])
    {
        assert!((b["theta"].as_f64().unwrap() - theta).abs() < 1e-3, "{b}");
        assert!((b["time"].as_f64().unwrap() - time).abs() < 1e-9, "{b}");
        assert!(["slide", "stick", "reverse_slide"].contains(&b["mode"].as_str().unwrap()));
        assert_eq!(b["pre"].as_array().unwrap().len(), 6);
        assert_eq!(b["post"].as_array().unwrap().len(), 6);
    }
    let zf: Vec<f64> = v["final_state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (zf[0] - 35.0).abs() < 1.0 && (zf[1] - 35.0).abs() < 1.0,
        "{zf:?}"
    );
    assert!(zf[3].abs() < 1.0 && zf[4].abs() < 1.0, "{zf:?}");
    assert!((zf[5] - 2.0).abs() < 0.1, "{zf:?}");
    assert_eq!(v["feasible"], Value::Bool(true));
    assert_eq!(v["violations"].as_array().unwrap().len(), 0);
}

#[test]
fn figure9_table() {
    let out = flatland(&FIG9, None);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("-0.05798") && text.contains("feasible"),
        "{text}"
    );
}

#[test]
fn violations_name_each_limit() {
    // A 0.1 s final flight and a 3.5 rad/s bat: two limits broken.
    let out = flatland(
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "1.189,3.5,0.1",
            "--json",
        ],
        None,
    );
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["feasible"], Value::Bool(false));
    let limits: Vec<&str> = v["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["limit"].as_str().unwrap())
        .collect();
    assert!(
        limits.contains(&"min_flight") && limits.contains(&"theta_dot"),
        "{limits:?}"
    );
}

#[test]
fn bad_input_is_one_line_and_status_2() {
    let cases: [&[&str]; 8] = [
        &[
            "simulate",
            "--state",
            "40,40,0,5,nan,10",
            "--controls",
            "1,0.5,1",
        ],
        &[
            "simulate",
            "--state",
            "40,40,0,5,inf,10",
            "--controls",
            "1,0.5,1",
        ],
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "-1,0.5,1",
        ],
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "0,0.5,1",
        ],
        &[
            "simulate",
            "--state",
            "1,5,0,0,0,0",
            "--controls",
            "0.01,0.5,1",
        ],
        &[
            "simulate",
            "--state",
            "30,20,0,0,80,0",
            "--controls",
            "0.2,0,0.5",
        ],
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "1,0.5,1",
            "--restitution",
            "0",
        ],
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "1,0.5,1",
            "--friction",
            "-0.5",
        ],
    ];
    for args in cases {
        let out = flatland(args, None);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: "), "{err}");
        assert!(out.stdout.is_empty());
    }
    let out = flatland(
        &[
            "simulate",
            "--state",
            "40,40,0,5,20,10",
            "--controls",
            "1,0.5,1",
            "--radius",
            "0",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
}
