//! `flatland plan`, `juggle` and `doa` end to end.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::flatland;

use serde_json::Value;

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn figure9_plans_reach_the_goal_when_simulated() {
    for method in ["fast", "paper"] {
        let out = flatland(
            &[
                "plan",
                "--local",
                "--kind",
                "three",
                "--state",
                "40,40,0,5,20,10",
                "--goal",
                "35,35,0,0,0,2",
                "--weights",
                "4,4,400,0.5,0.5,0.5",
                "--method",
                method,
                "--json",
            ],
            None,
        );
        assert!(out.status.success());
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["exact"], Value::Bool(true), "{method}");
        assert_eq!(v["feasible"], Value::Bool(true), "{method}");
        assert!(v["objective"].as_f64().unwrap() <= 1e-9);
        assert_eq!(v["bats"].as_array().unwrap().len(), 3);
        for key in ["evaluations", "solve_us"] {
            assert!(v[key].as_f64().unwrap() > 0.0, "{key}");
        }
        let controls: Vec<String> = numbers(&v["controls"])
            .iter()
            .map(|c| format!("{c:.17}"))
            .collect();
        let sim = flatland(
            &[
                "simulate",
                "--state",
                "40,40,0,5,20,10",
                "--controls",
                &controls.join(","),
                "--json",
            ],
            None,
        );
        let s: Value = serde_json::from_slice(&sim.stdout).unwrap();
        let zf = numbers(&s["final_state"]);
        assert!(
            (zf[0] - 35.0).abs() < 1e-3 && (zf[1] - 35.0).abs() < 1e-3,
            "{zf:?}"
        );
        assert!(
            zf[3].abs() < 1e-3 && zf[4].abs() < 1e-3 && (zf[5] - 2.0).abs() < 1e-3,
            "{zf:?}"
        );
        assert_eq!(s["feasible"], Value::Bool(true));
    }
}

#[test]
fn jsonl_answers_every_line_and_survives_malformed_ones() {
    let input = [
        r#"{"id": 1, "kind": "one", "state": [15, 60, 0, 0, 0, 0], "goal": [35, 35, 0, 0, 0, 0]}"#,
        r#"{"id": 2, "kind": "one", "state": [15, 60"#,
        r#"{"id": 3, "kind": "three", "state": [40, 40, 0, 5, 20, 10], "goal": [35, 35, 0, 0, 0, 2]}"#,
        r#"{"id": 4, "state": [1, 1, 0, 0, 0, 0], "goal": [35, 35, 0, 0, 0, 0]}"#,
        r#"{"id": 5, "state": [40, 40, 0, 0, 0, 0], "goal": [35, 35, 0, 0, 0, 0], "params": {"restitution": 3}}"#,
        r#"{"id": 6, "state": [40, 40, 0, 0, 0, 0], "goal": [35, 35, 0, 0, 0, 0], "weights": [1, 1, 1, 1, 1, -1]}"#,
    ]
    .join("\n");
    let out = flatland(&["plan", "--local", "--jsonl"], Some(&input));
    assert!(out.status.success());
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6);
    assert_eq!(lines[0]["id"], 1);
    assert_eq!(lines[0]["feasible"], Value::Bool(true));
    assert_eq!(lines[1]["error"]["code"], "BAD_REQUEST");
    assert_eq!(lines[2]["id"], 3);
    assert_eq!(lines[2]["exact"], Value::Bool(true));
    assert_eq!(lines[3]["error"]["code"], "INVALID_STATE");
    assert_eq!(lines[4]["error"]["code"], "INVALID_PARAMS");
    assert_eq!(lines[5]["error"]["code"], "BAD_REQUEST");
}

/// A `--jsonl` warm start may carry the state its plan was made from, as
/// six numbers like a request's `state` (the warm search then hits on a
/// replan 0.5 mm and 0.3 cm/s off); five are a bad request. (Figure 9's
/// plan itself is lost to a change of 0.6 cm/s in yd, with its state or
/// without: the core's tests show what the state's continuation adds.)
#[test]
fn jsonl_warm_starts_carry_their_state() {
    let fig9 =
        r#""kind": "three", "goal": [35, 35, 0, 0, 0, 2], "weights": [4, 4, 400, 0.5, 0.5, 0.5]"#;
    let cold = flatland(
        &["plan", "--local", "--jsonl"],
        Some(&format!(
            r#"{{"id": 1, "state": [40, 40, 0, 5, 20, 10], {fig9}}}"#
        )),
    );
    let cold: Value = serde_json::from_slice(&cold.stdout).unwrap();
    assert_eq!(cold["exact"], Value::Bool(true), "{cold}");
    let warm = |state: &str| {
        format!(
            r#"{{"id": 2, "state": [40.05, 40, 0, 5, 20.3, 10], {fig9}, "warm": {{"controls": {}, "elapsed": 0, "objective": {}, "final_phi": {}, "state": {state}}}}}"#,
            cold["controls"], cold["objective"], cold["final_state"][2]
        )
    };
    let input = [warm("[40, 40, 0, 5, 20, 10]"), warm("[40, 40, 0, 5, 20]")].join("\n");
    let out = flatland(&["plan", "--local", "--jsonl"], Some(&input));
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["warm"], "hit", "{}", lines[0]);
    assert_eq!(lines[0]["exact"], Value::Bool(true));
    assert_eq!(lines[1]["error"]["code"], "BAD_REQUEST", "{}", lines[1]);
}

#[test]
fn plan_bad_input_exits_2() {
    for args in [
        vec![
            "plan",
            "--local",
            "--state",
            "40,40,0,0,nan,0",
            "--goal",
            "35,35,0,0,0,0",
        ],
        vec![
            "plan",
            "--local",
            "--state",
            "2,2,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
        ],
        vec![
            "plan",
            "--local",
            "--state",
            "40,40,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
            "--weights",
            "1,-1,0,0,0,0",
        ],
        vec![
            "plan",
            "--local",
            "--state",
            "40,40,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
            "--max-evaluations",
            "0",
        ],
        vec![
            "plan",
            "--local",
            "--state",
            "40,40,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
            "--method",
            "magic",
        ],
        // Remote, refused before anything is sent.
        vec![
            "plan",
            "--state",
            "40,40,0,0,0,0",
            "--goal",
            "35,35,0,0,0,0",
            "--weights",
            "1,1",
        ],
    ] {
        let out = flatland(&args, None);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert_eq!(String::from_utf8(out.stderr).unwrap().lines().count(), 1);
    }
}

#[test]
fn figure7_juggle_json_settles_at_the_apex() {
    let out = flatland(
        &[
            "juggle",
            "--state",
            "15,60,0,0,0,0",
            "--bats",
            "20",
            "--json",
        ],
        None,
    );
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let apexes = v["apexes"].as_array().unwrap();
    assert_eq!(apexes.len(), 20);
    let last = numbers(&apexes[19]["state"]);
    assert!((last[0] - 35.0).hypot(last[1] - 35.0) < 0.1, "{last:?}");
    assert!(last[3].abs() < 0.2 && last[4].abs() < 0.2, "{last:?}");
    assert!(v["converged_at"].as_u64().is_some());
}

#[test]
fn doa_json_reports_both_methods() {
    let out = flatland(&["doa", "--json"], None);
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let maps = v.as_array().unwrap();
    assert_eq!(maps.len(), 2);
    assert_eq!(maps[0]["method"], "fast");
    assert_eq!(maps[0]["points"], 156);
    assert_eq!(maps[0]["converged"], 156);
    assert_eq!(maps[1]["method"], "paper");
    let paper_failures: Vec<&Value> = maps[1]["grid"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["converged_at"].is_null())
        .collect();
    assert!(!paper_failures.is_empty());
    assert!(
        paper_failures
            .iter()
            .all(|p| p["reason"].as_str().is_some_and(|r| !r.is_empty()))
    );
}
