//! `flatland record` against real processes (serve, bridge --sim, goal) on
//! loopback, read back by a reader no one here wrote: Python's `mcap` and
//! `mcap-protobuf-support`, installed under target/ by the test.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Proc, flatland, free_port, short_demo_recorded, signal, wait_exit};
use serde_json::Value;

/// `flatland ARGS`, its output piped (read it, or it may block) or not.
fn spawn(args: &[&str], piped: bool) -> Proc {
    let io = || if piped { Stdio::piped() } else { Stdio::null() };
    Proc(
        Command::new(env!("CARGO_BIN_EXE_flatland"))
            .args(args)
            .stdout(io())
            .stderr(io())
            .spawn()
            .unwrap(),
    )
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .into()
}

/// The reference MCAP readers, installed once under target/ (one test at a
/// time: two pips into one directory trip over each other).
fn mcap_deps() -> PathBuf {
    static INSTALL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = INSTALL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let deps = root().join("target").join("pydeps-mcap");
    let have = Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf"])
        .env("PYTHONPATH", &deps)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        let status = Command::new("python3")
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "--target",
            ])
            .arg(&deps)
            .args(["mcap==1.6.0", "mcap-protobuf-support==0.6.0"])
            .status()
            .expect("python3 -m pip");
        assert!(status.success(), "pip install mcap failed");
    }
    deps
}

/// examples/python/mcap_summary.py on `file`.
fn python_read(file: &Path, stream: bool) -> Value {
    let mut cmd = Command::new("python3");
    cmd.arg(root().join("examples/python/mcap_summary.py"));
    if stream {
        cmd.arg("--stream");
    }
    let out = cmd
        .arg(file)
        .env("PYTHONPATH", mcap_deps())
        .output()
        .unwrap();
    eprintln!(
        "mcap_summary: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success());
    serde_json::from_slice(&out.stdout).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = root().join("target").join("test-record");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{name}-{}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// A planner and a simulated rig juggling, on loopback.
fn rig(endpoint: &str) -> (Proc, Proc) {
    let serve = spawn(&["serve", "--listen", endpoint], false);
    let bridge = spawn(&["bridge", "--sim", "--connect", endpoint], false);
    let out = flatland(
        &[
            "goal", "juggle", "--goal", "35,35", "-e", endpoint, "--wait", "15",
        ],
        None,
    );
    assert!(out.status.success());
    (serve, bridge)
}

/// Every message the recorder says it wrote, the reference reader decodes
/// with the schema the file carries, channel by channel.
#[test]
fn a_recording_of_real_processes_reads_back_in_python_message_for_message() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let (_serve, _bridge) = rig(&ep);
    let file = scratch("real");
    let mut rec = spawn(
        &[
            "record",
            "--out",
            file.to_str().unwrap(),
            "--json",
            "-e",
            &ep,
        ],
        true,
    );
    std::thread::sleep(Duration::from_secs(6));
    signal(rec.0.id(), "-TERM");
    let status = wait_exit(&mut rec.0, Duration::from_secs(20)).expect("record did not stop");
    let mut out = String::new();
    std::io::Read::read_to_string(rec.0.stdout.as_mut().unwrap(), &mut out).unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(rec.0.stderr.as_mut().unwrap(), &mut err).unwrap();
    eprintln!("record stdout {out}\nrecord stderr {err}");
    assert!(status.success(), "{status:?}");
    let summary: Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    let read = python_read(&file, false);
    assert_eq!(read["truncated"], false);
    assert_eq!(read["mismatched"], 0);
    assert_eq!(read["messages"], summary["messages"]);
    let (wrote, got) = (
        summary["channels"].as_object().unwrap(),
        read["channels"].as_object().unwrap(),
    );
    assert_eq!(
        wrote.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>()
    );
    for (topic, w) in wrote {
        assert_eq!(got[topic]["messages"], w["messages"], "{topic}");
        assert_eq!(got[topic]["schema"], w["schema"], "{topic}");
    }
    // The juggle's traffic is all there, with its own stamps.
    for (topic, schema) in [
        ("flatland/rig/sim/estimate", "flatland.v1.Estimate"),
        ("flatland/rig/sim/status", "flatland.v1.RigStatus"),
        ("flatland/rig/sim/plan", "flatland.v1.RigPlan"),
    ] {
        let c = &got[topic];
        assert_eq!(c["schema"], schema);
        assert!(c["messages"].as_u64().unwrap() > 50, "{topic}: {c}");
    }
    assert!(
        got["flatland/rig/sim/estimate"]["stamped"]
            .as_u64()
            .unwrap()
            > 50
    );
}

/// SIGKILL: no summary is written, but every chunk flushed before it (one
/// a second) reads back record by record.
#[test]
fn a_killed_recorder_leaves_its_flushed_chunks_readable() {
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let (_serve, _bridge) = rig(&ep);
    let file = scratch("killed");
    let mut rec = spawn(
        &["record", "--out", file.to_str().unwrap(), "-e", &ep],
        true,
    );
    // The first progress line (after 5 s) says how much is flushed.
    let stderr = BufReader::new(rec.0.stderr.take().unwrap());
    let mut flushed = None;
    for line in stderr.lines() {
        let line = line.unwrap();
        eprintln!("record: {line}");
        if let Some(rest) = line.strip_prefix("record: ") {
            let n: Vec<u64> = rest
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|w| w.parse().ok())
                .take(2)
                .collect();
            flushed = Some((n[0], n[1]));
            break;
        }
    }
    let (written, flushed) = flushed.expect("no progress line");
    signal(rec.0.id(), "-KILL");
    let _ = wait_exit(&mut rec.0, Duration::from_secs(10)).expect("record did not die");
    let read = python_read(&file, true);
    let got = read["messages"].as_u64().unwrap();
    eprintln!(
        "killed after {written} messages written, {flushed} flushed at the last progress line; the reader decoded {got}"
    );
    assert!(flushed > 0);
    assert!(got >= flushed, "{got} < {flushed}");
    assert_eq!(read["mismatched"], 0);
}

/// A path that cannot be created is a clear error, exit 1, before any
/// network.
#[test]
fn an_unwritable_path_is_an_error_not_a_panic() {
    let out = flatland(&["record", "--out", "/nonexistent-dir/run.mcap"], None);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("error: cannot create /nonexistent-dir/run.mcap"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// `demo --record FILE.mcap`: the rig's traffic and the simulator's truth in
/// one MCAP file, every message decoded by the reference reader, and
/// `flatland plot` draws it with a line per message.
#[test]
fn the_demo_records_mcap_with_its_truth_and_plot_draws_it() {
    let file = scratch("demo");
    let f = file.to_str().unwrap();
    let out = short_demo_recorded(f);
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let wrote: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("recorded "))
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("no 'recorded N messages' line");
    let read = python_read(&file, false);
    assert_eq!(read["truncated"], false);
    assert_eq!(read["mismatched"], 0);
    assert_eq!(read["messages"].as_u64(), Some(wrote));
    let ch = read["channels"].as_object().unwrap();
    for (topic, schema) in [
        ("flatland/rig/sim/estimate", "flatland.v1.Estimate"),
        ("flatland/rig/sim/plan", "flatland.v1.RigPlan"),
        ("flatland/rig/sim/status", "flatland.v1.RigStatus"),
        ("flatland/rig/sim/goal", "flatland.v1.RigGoal"),
        ("sim/sim/truth", "flatland.v1.SimTruth"),
        ("sim/sim/bat", "flatland.v1.SimBat"),
        ("sim/sim/apex", "flatland.v1.SimApex"),
    ] {
        assert_eq!(ch[topic]["schema"], schema, "{topic}");
        assert!(ch[topic]["messages"].as_u64().unwrap() > 0, "{topic}");
    }
    let dir = file.with_extension("plots");
    std::fs::create_dir_all(&dir).unwrap();
    let out = flatland(&["plot", f, "--out", dir.to_str().unwrap()], None);
    assert_eq!(out.status.code(), Some(0));
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.starts_with(&format!("{wrote} lines, ")),
        "plot should read every message as a line: {said}"
    );
    for name in ["run_path", "run_batter", "run_distance"] {
        assert!(dir.join(format!("{name}.png")).exists());
    }
    // Today's planner re-plans the recorded estimates into the recorded
    // plans (its searches stop at deadlines, hence not all of them).
    let out = flatland(&["replay", "--plan", "--json", f], None);
    assert_eq!(out.status.code(), Some(0));
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    let (compared, same) = (
        r["compared"].as_u64().unwrap(),
        r["same_bats"].as_u64().unwrap(),
    );
    assert!(
        compared * 10 >= r["recorded_plans"].as_u64().unwrap() * 9,
        "{r}"
    );
    // Where the live planner skipped an estimate (its one-deep slot), its
    // next warm start differs from the replay's, and a three-bat can come
    // out as another exact one (seen: 228 of 256 the same, the rest one
    // reach's other exact plan, objectives within 1e-12): 3 in 4, not all.
    assert!(same * 4 >= compared * 3, "{r}");
    // Replayed into a running planner, the estimates get those plans again.
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let _serve = spawn(&["serve", "--listen", &ep], false);
    let again = scratch("replanned");
    let mut rec = spawn(
        &[
            "record",
            "--keys",
            "flatland/rig/sim/plan",
            "--out",
            again.to_str().unwrap(),
            "-e",
            &ep,
        ],
        false,
    );
    let out = flatland(
        &[
            "replay",
            f,
            "--keys",
            "flatland/rig/sim/estimate",
            "-e",
            &ep,
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(0));
    std::thread::sleep(Duration::from_millis(500));
    signal(rec.0.id(), "-TERM");
    assert!(wait_exit(&mut rec.0, Duration::from_secs(20)).is_some_and(|s| s.success()));
    let plans = |path: &Path| {
        flatland_client::record::read(path)
            .unwrap()
            .into_iter()
            .filter(|m| m.schema == "flatland.v1.RigPlan")
            .filter_map(|m| flatland_proto::rig::decode_rig_plan(&m.data).ok())
            .map(|p| {
                (
                    p.estimate_sequence,
                    p.bats.iter().map(|b| b.time).collect::<Vec<_>>(),
                )
            })
            .collect::<std::collections::HashMap<_, _>>()
    };
    let (was, now) = (plans(&file), plans(&again));
    let agree = was
        .iter()
        .filter(|(k, bats)| {
            now.get(*k).is_some_and(|b| {
                b.len() == bats.len() && b.iter().zip(*bats).all(|(x, y)| (x - y).abs() <= 1e-3)
            })
        })
        .count();
    eprintln!(
        "replayed into a planner: {} of {} recorded plans again",
        agree,
        was.len()
    );
    // A live planner keeps a one-deep slot per rig: if a solve outlasts the
    // estimates' spacing (a slow debug build on a loaded machine), it plans
    // the latest estimate and skips the ones between; as above, 3 in 4.
    assert!(agree * 4 >= was.len() * 3, "{agree} of {}", was.len());
}

/// A full disk (/dev/full: every write fails with ENOSPC) is a clear
/// error, exit 1 (at the first flush, a second in).
#[test]
fn a_full_disk_is_an_error_not_a_panic() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let out = flatland(
        &["record", "--out", "/dev/full", "--seconds", "20", "-e", &ep],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("error: /dev/full"), "{err}");
    assert!(err.to_lowercase().contains("no space"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A file that is not there, or not MCAP, and a bad rate are input errors
/// (exit 2) with a message, not a panic.
#[test]
fn bad_replays_are_input_errors() {
    let not_mcap = scratch("not-mcap");
    std::fs::write(&not_mcap, b"{\"kind\":\"goal\"}\n").unwrap();
    let p = not_mcap.to_str().unwrap();
    for args in [
        &["replay", "/nonexistent-dir/run.mcap"][..],
        &["replay", "--plan", p][..],
        &["record", "--out", "x.mcap", "--seconds", "-1"][..],
    ] {
        let out = flatland(args, None);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.starts_with("error: ") && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}
