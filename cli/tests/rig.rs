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
        &["goal", "juggle", "--goal", "35,35", "--wait", "-1"][..],
        &["bridge"][..],
        &["bridge", "--sim", "--rig", "a/b"][..],
        &["bridge", "--sim", "--state", "1,1,0,0,0,0"][..],
        &["bridge", "--sim", "--pose", "150,0"][..],
        &["bridge", "--sim", "--pose", "150,0,0.5"][..],
        &["goal", "rally", "--goal", "55,35"][..],
        &[
            "goal",
            "rally",
            "--goal",
            "55,35",
            "--partner",
            "right",
            "--partner-pose",
            "150,0,2",
            "--pass-to",
            "95,35",
        ][..],
        &[
            "goal",
            "rally",
            "--goal",
            "55,35",
            "--partner",
            "a/b",
            "--partner-pose",
            "150,0,-1",
            "--pass-to",
            "95,35",
        ][..],
        &["goal", "juggle", "--goal", "35,35", "--partner", "right"][..],
        &["demo", "--rally", "--reception", "55"][..],
        &["demo", "--rally", "--passes", "0"][..],
        &["bench", "demo", "--runs", "0"][..],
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

/// `flatland goal` waits for the rig's status to show the goal taken, and
/// says so; with no such rig it says that instead of claiming success.
#[test]
fn goal_is_acknowledged_by_the_bridge_or_reported_untaken() {
    let port = common::free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut bridge = std::process::Command::new(env!("CARGO_BIN_EXE_flatland"))
        .args(["bridge", "--sim", "--listen", &ep])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let out = flatland(
        &[
            "goal", "juggle", "--goal", "35,35", "-e", &ep, "--wait", "10",
        ],
        None,
    );
    let other = flatland(
        &["goal", "stop", "--rig", "other", "-e", &ep, "--wait", "0.5"],
        None,
    );
    let _ = bridge.kill();
    let _ = bridge.wait();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("taken by rig sim"));
    assert_eq!(other.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&other.stderr).contains("no status from rig other"));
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

#[test]
fn figures_writes_every_image() {
    let dir = std::env::temp_dir().join(format!("flatland-cli-figures-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let out = flatland(&["figures", "--out", d, "--grid", "20"], None);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("156/156") && text.contains("119/156"),
        "{text}"
    );
    assert!(text.contains("rally figure: 4 passes, 0 drops"), "{text}");
    let names = (5..=11)
        .map(|n| format!("figure{n}"))
        .chain(["hopper".into(), "rally".into()]);
    for n in names {
        for ext in ["png", "svg"] {
            let f = dir.join(format!("{n}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                f.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        flatland(&["figures", "--grid", "3"], None).status.code(),
        Some(2)
    );
}

#[test]
fn demo_records_a_run_and_plot_draws_it() {
    let dir = std::env::temp_dir().join(format!("flatland-cli-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("run.jsonl");
    let f = file.to_str().unwrap();
    let out = common::short_demo_recorded(f);
    assert_eq!(out.status.code(), Some(0));
    let text = std::fs::read_to_string(&file).unwrap();
    for kind in ["goal", "estimate", "plan", "status", "truth", "bat", "apex"] {
        assert!(
            text.contains(&format!("\"kind\":\"{kind}\"")),
            "no {kind} line"
        );
    }
    let d = dir.to_str().unwrap();
    let out = flatland(&["plot", f, "--out", d], None);
    assert_eq!(out.status.code(), Some(0));
    for name in ["run_path", "run_batter", "run_distance"] {
        assert!(
            dir.join(format!("{name}.png")).exists() && dir.join(format!("{name}.svg")).exists()
        );
    }
    std::fs::write(dir.join("bad.jsonl"), "{\"kind\":\"nope\"}\n").unwrap();
    let bad = dir.join("bad.jsonl");
    assert_eq!(
        flatland(&["plot", bad.to_str().unwrap()], None)
            .status
            .code(),
        Some(2)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_load_reports_throughput_latency_errors_and_memory() {
    let out = flatland(
        &[
            "bench",
            "load",
            "--planners",
            "2",
            "--clients",
            "3",
            "--seconds",
            "2",
            "--json",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert!(v["answered"].as_u64().unwrap() > 10, "{v}");
    assert!(v["p99_us"].as_f64().unwrap() >= v["p50_us"].as_f64().unwrap());
    assert!(v["errors"].as_object().unwrap().is_empty(), "{v}");
    if cfg!(target_os = "linux") {
        assert!(v["peak_rss_kib"].as_u64().unwrap() > 1000);
    }
    assert_eq!(
        flatland(&["bench", "load", "--clients", "0"], None)
            .status
            .code(),
        Some(2)
    );
}

/// `flatland hop`: bad input is refused before anything starts (exit 2);
/// the easy course is crossed and the last line is the JSON report.
#[test]
fn hop_crosses_the_easy_course_and_refuses_bad_input() {
    let dir = std::env::temp_dir().join(format!("flatland-hop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"stones": [], "start": [0,30,0,0,0,0], "height": 28, "speed": 9}"#,
    )
    .unwrap();
    for args in [
        vec!["hop", "--course", "/nonexistent/course.json"],
        vec!["hop", "--course", bad.to_str().unwrap()],
        vec!["hop", "--hops", "9"],
    ] {
        let out = flatland(&args, None);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
    let fig = dir.join("fig");
    let out = flatland(
        &[
            "hop",
            "--seed",
            "2",
            "--json",
            "--figure",
            fig.to_str().unwrap(),
        ],
        None,
    );
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for ext in ["png", "svg"] {
        let f = fig.join(format!("hop-easy-seed2.{ext}"));
        assert!(
            std::fs::metadata(&f).is_ok_and(|m| m.len() > 1000),
            "{}",
            f.display()
        );
    }
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["finished"], true, "{last}");
    assert_eq!(last["falls"].as_array().unwrap().len(), 0);
    let feet = last["footholds"].as_array().unwrap();
    assert_eq!(last["hops"].as_u64().unwrap() as usize, feet.len());
    assert!(feet.iter().all(|f| f["on_stone"] == true), "{last}");
    assert_eq!(feet.last().unwrap()["stone"], 4);
    assert!(text.contains("stopped on the last stone"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `flatland demo --rally`: a line per pass, and with --json a last line
/// with the passes, drops, apex errors and wrong-batter hits.
#[test]
fn demo_rally_passes_and_reports_as_json() {
    let out = flatland(
        &[
            "demo",
            "--rally",
            "--passes",
            "2",
            "--seconds",
            "40",
            "--json",
        ],
        None,
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("rally: left at (0, 0) facing +1, right at (150, 0) facing -1"),
        "{text}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("pass  1") && l.contains("left -> right")),
        "{text}"
    );
    let v: serde_json::Value = serde_json::from_str(lines.last().unwrap()).unwrap();
    assert_eq!(v["passes"], 2, "{v}");
    assert_eq!(v["drops"], 0, "{v}");
    assert_eq!(v["wrong_batter_hits"], 0, "{v}");
    let errs = v["apex_errors_cm"].as_array().unwrap();
    assert_eq!(errs.len(), 2);
    assert!(errs.iter().all(|e| e.as_f64().unwrap() < 3.0), "{v}");
}

/// `flatland bench demo`: the demo as a distribution, a JSON object per run
/// and the totals last.
#[test]
fn bench_demo_reports_each_run_and_the_totals() {
    let out = flatland(&["bench", "demo", "--runs", "1", "--json"], None);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2, "{text}");
    let (run, totals) = (&lines[0], &lines[1]);
    // The outcome is the loop's (real time); the report must be
    // consistent with itself.
    assert_eq!(run["seed"], 1);
    let reached = run["reached"].as_bool().unwrap();
    assert_eq!(
        run["reach_time_s"].as_f64().is_some_and(|t| t > 0.0),
        reached,
        "{run}"
    );
    assert!(
        run["juggle_worst_last5_cm"].as_f64().unwrap() >= 0.0,
        "{run}"
    );
    assert!(run["refusals"].is_object());
    assert_eq!(totals["runs"], 1);
    assert_eq!(totals["reached"], u64::from(reached));
    assert_eq!(
        totals["lost"].as_array().unwrap().len(),
        usize::from(!run["lost"].is_null())
    );
}
