//! The planning service over real zenoh sessions on loopback: planners run
//! in this process, clients talk to them through zenoh.
//!
//! Every session listens or connects on 127.0.0.1 only, multicast scouting
//! is off, each test takes its own free ports, and every await is under a
//! timeout, so a hung test fails instead of hanging CI.

use std::time::Duration;

use crate::common::{Server, free_port, shared_turn, zconfig};

use flatland_client::{ClientConfig, ClientError, Planner};
use flatland_proto::{self as pb, plan_error::Code, plan_reply};
use flatland_server::ServerConfig;
use prost::Message;

async fn client(connect: &[u16]) -> (zenoh::Session, Planner) {
    let session = ztimeout!(zenoh::open(zconfig(&[], connect))).unwrap();
    let planner = Planner::connect(session.clone(), ClientConfig::default());
    (session, planner)
}

fn state(a: [f64; 6]) -> Option<pb::DiskState> {
    Some(pb::state_to_wire(&flatland_core::DiskState::from_array(a)))
}

fn fig9() -> pb::PlanRequest {
    pb::PlanRequest {
        request_id: 9,
        bats: 3,
        state: state([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]),
        goal: state([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]),
        weights: vec![4.0, 4.0, 400.0, 0.5, 0.5, 0.5],
        ..Default::default()
    }
}

fn juggle_from(z: [f64; 6], stamp: f64, stream: &str) -> pb::PlanRequest {
    pb::PlanRequest {
        request_id: 1,
        stream_id: stream.into(),
        bats: 1,
        state: state(z),
        state_stamp: stamp,
        goal: state([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
        ..Default::default()
    }
}

const T: Duration = Duration::from_secs(10);

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_bat_and_three_bat_plans() {
    let _turn = shared_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let (s, planner) = client(&[port]).await;
    let one = ztimeout!(planner.plan(&juggle_from([15.0, 60.0, 0.0, 0.0, 0.0, 0.0], 0.0, ""), T))
        .unwrap();
    assert!(one.feasible && one.controls.len() == 3 && one.impacts.len() == 1);
    assert_eq!(one.warm, pb::WarmOutcome::Cold as i32);
    let three = ztimeout!(planner.plan(&fig9(), T)).unwrap();
    assert!(three.exact && three.feasible, "{three:?}");
    assert_eq!(three.request_id, 9);
    assert_eq!(three.controls.len(), 7);
    assert!((three.valid_until - three.controls[0]).abs() < 1e-12);
    let p = three.params.unwrap();
    assert_eq!(
        (p.gravity, p.restitution, p.gyration_sq),
        (Some(-85.5), Some(0.7), Some(4.5))
    );
    ztimeout!(s.close()).unwrap();
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn warm_hit_on_a_stream_is_cheaper_and_as_good() {
    let _turn = shared_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let (s, planner) = client(&[port]).await;
    let params = flatland_core::Params::paper();
    let mut z = flatland_core::DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
    let cold = ztimeout!(planner.plan(&juggle_from(z.to_array(), 0.0, "rig-a"), T)).unwrap();
    assert_eq!(cold.warm, pb::WarmOutcome::Cold as i32);
    // Ten control ticks later, 1 ms apart, along the flight.
    let mut warm_hits = 0;
    for k in 1..=10 {
        z = flatland_core::flight(&params, &z, 0.001);
        let w = ztimeout!(planner.plan(&juggle_from(z.to_array(), 0.001 * k as f64, "rig-a"), T))
            .unwrap();
        if w.warm == pb::WarmOutcome::Hit as i32 {
            warm_hits += 1;
            assert!(
                w.evaluations * 5 < cold.evaluations,
                "warm {} cold {}",
                w.evaluations,
                cold.evaluations
            );
        }
        assert!(w.feasible);
        // Same problem, state moved along its own flight: the plan is as good.
        assert!(
            w.objective <= cold.objective * 1.01 + 1e-9,
            "{} vs {}",
            w.objective,
            cold.objective
        );
        eprintln!(
            "tick {k}: warm {:?} evals {} solve {:.1} us (cold {} evals {:.1} us)",
            w.warm, w.evaluations, w.solve_us, cold.evaluations, cold.solve_us
        );
    }
    assert!(warm_hits >= 9, "{warm_hits}/10 warm hits");
    // Another stream, or a change of parameters, starts cold.
    let other = ztimeout!(planner.plan(&juggle_from(z.to_array(), 0.011, "rig-b"), T)).unwrap();
    assert_eq!(other.warm, pb::WarmOutcome::Cold as i32);
    let mut changed = juggle_from(z.to_array(), 0.012, "rig-a");
    changed.params = Some(pb::ModelParams {
        restitution: Some(0.8),
        ..Default::default()
    });
    let changed = ztimeout!(planner.plan(&changed, T)).unwrap();
    assert_eq!(changed.warm, pb::WarmOutcome::Cold as i32);
    ztimeout!(s.close()).unwrap();
    server.stop().await;
}

/// The client takes a planner's answer as it arrives, not when the planner
/// closes its query (zenoh's default consolidation waits for the close).
/// A stand-in planner answers at once and keeps the query open until the
/// client has returned: waiting for the close, the client would return
/// only at its 60 s attempt timeout, past the test's 20 s guard.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_client_takes_an_answer_before_the_query_closes() {
    let _turn = shared_turn().await;
    let port = free_port();
    let fake = ztimeout!(zenoh::open(zconfig(&[port], &[]))).unwrap();
    let _alive = ztimeout!(
        fake.liveliness()
            .declare_token("flatland/planner/alive/fake")
    )
    .unwrap();
    let held = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let queryable = ztimeout!(fake.declare_queryable("flatland/planner/plan").callback({
        let held = std::sync::Arc::clone(&held);
        move |q: zenoh::query::Query| {
            let plan = pb::Plan {
                request_id: 5,
                planner_id: "fake".into(),
                ..Default::default()
            };
            let bytes = pb::plan_reply(plan).encode_to_vec();
            let _ = zenoh::Wait::wait(q.reply(q.key_expr().clone(), bytes));
            // Open until the test lets it go.
            if let Ok(mut h) = held.lock() {
                h.push(q);
            }
        }
    }))
    .unwrap();
    let session = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let planner = Planner::connect(
        session.clone(),
        ClientConfig {
            routing: flatland_client::Routing::Shared,
            attempt_timeout: Duration::from_secs(60),
            ..ClientConfig::default()
        },
    );
    let plan = ztimeout!(planner.plan(&fig9(), Duration::from_secs(60))).unwrap();
    assert_eq!((plan.request_id, plan.planner_id.as_str()), (5, "fake"));
    // The query was still open when the answer was taken.
    assert_eq!(held.lock().map(|h| h.len()).unwrap(), 1);
    held.lock().unwrap().clear();
    drop(queryable);
    ztimeout!(session.close()).unwrap();
    ztimeout!(fake.close()).unwrap();
}

async fn raw_query(session: &zenoh::Session, payload: Vec<u8>) -> pb::PlanReply {
    let replies = ztimeout!(
        session
            .get("flatland/planner/plan")
            .payload(payload)
            .timeout(T)
    )
    .unwrap();
    let reply = ztimeout!(replies.recv_async()).unwrap();
    let sample = reply.result().unwrap();
    pb::decode::<pb::PlanReply>(&sample.payload().to_bytes()).unwrap()
}

fn code_of(r: &pb::PlanReply) -> Code {
    match &r.result {
        Some(plan_reply::Result::Error(e)) => Code::try_from(e.code).unwrap(),
        other => panic!("expected an error, got {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_input_gets_typed_errors() {
    let _turn = shared_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let (s, planner) = client(&[port]).await;
    ztimeout!(planner.wait_for_planner(T)).unwrap();
    // Undecodable bytes.
    let r = raw_query(&s, vec![0xff, 0xff, 0xff, 0x01, 0x02]).await;
    assert_eq!(code_of(&r), Code::BadRequest);
    // Oversized payload, refused before decoding.
    let r = raw_query(&s, vec![0u8; pb::MAX_PAYLOAD + 1]).await;
    assert_eq!(code_of(&r), Code::BadRequest);
    // NaN state.
    let mut nan = fig9();
    nan.state.as_mut().unwrap().yd = f64::NAN;
    let e = ztimeout!(planner.plan(&nan, T)).unwrap_err();
    assert!(
        matches!(
            e,
            ClientError::Rejected {
                code: Code::InvalidState,
                ..
            }
        ),
        "{e}"
    );
    // Missing goal, bad parameters, too many bats, negative weights.
    let mut no_goal = fig9();
    no_goal.goal = None;
    assert!(matches!(
        ztimeout!(planner.plan(&no_goal, T)),
        Err(ClientError::Rejected {
            code: Code::InvalidGoal,
            ..
        })
    ));
    let mut bad_params = fig9();
    bad_params.params = Some(pb::ModelParams {
        restitution: Some(1.5),
        ..Default::default()
    });
    assert!(matches!(
        ztimeout!(planner.plan(&bad_params, T)),
        Err(ClientError::Rejected {
            code: Code::InvalidParams,
            ..
        })
    ));
    let mut bats = fig9();
    bats.bats = 7;
    assert!(matches!(
        ztimeout!(planner.plan(&bats, T)),
        Err(ClientError::Rejected {
            code: Code::BadRequest,
            ..
        })
    ));
    let mut weights = fig9();
    weights.weights = vec![1.0, -1.0, 0.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        ztimeout!(planner.plan(&weights, T)),
        Err(ClientError::Rejected {
            code: Code::BadRequest,
            ..
        })
    ));
    // Inside the batter.
    let inside = juggle_from([2.0, 3.0, 0.0, 0.0, 0.0, 0.0], 0.0, "");
    assert!(matches!(
        ztimeout!(planner.plan(&inside, T)),
        Err(ClientError::Rejected {
            code: Code::InvalidState,
            ..
        })
    ));
    // An expired deadline is answered, not computed.
    let mut late = fig9();
    late.deadline_us = 1;
    let r = raw_query(&s, late.encode_to_vec()).await;
    assert_eq!(code_of(&r), Code::DeadlineExceeded);
    // And the planner is still healthy.
    assert!(ztimeout!(planner.plan(&fig9(), T)).unwrap().exact);
    ztimeout!(s.close()).unwrap();
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_planners_dropping_one_loses_no_query() {
    let _turn = shared_turn().await;
    let (pa, pb_) = (free_port(), free_port());
    let a = Server::start(
        pa,
        &[],
        ServerConfig {
            planner_id: "a".into(),
            ..Default::default()
        },
    )
    .await;
    let b = Server::start(
        pb_,
        &[pa],
        ServerConfig {
            planner_id: "b".into(),
            ..Default::default()
        },
    )
    .await;
    let (s, planner) = client(&[pa, pb_]).await;
    // Both visible before we start.
    for _ in 0..100 {
        if ztimeout!(planner.planners()).unwrap().len() == 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(ztimeout!(planner.planners()).unwrap().len(), 2);
    let mut answered_by = std::collections::BTreeMap::<String, usize>::new();
    let mut a = Some(a);
    for i in 0..40 {
        if i == 20 {
            // Drop planner a mid-run, while queries keep coming.
            let a = a.take().unwrap();
            tokio::spawn(async move { a.stop().await });
        }
        let mut req = juggle_from([15.0 + i as f64, 60.0, 0.0, 0.0, 0.0, 0.0], 0.0, "");
        req.request_id = i;
        let p = ztimeout!(planner.plan(&req, T)).unwrap_or_else(|e| panic!("query {i} lost: {e}"));
        assert_eq!(p.request_id, i);
        *answered_by.entry(p.planner_id).or_default() += 1;
    }
    eprintln!("answered by {answered_by:?}");
    assert_eq!(answered_by.values().sum::<usize>(), 40);
    ztimeout!(s.close()).unwrap();
    b.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_flood_beyond_the_queue_is_refused_quickly_and_the_planner_survives() {
    let _turn = shared_turn().await;
    let port = free_port();
    let config = ServerConfig {
        workers: 1,
        queue: 2,
        ..Default::default()
    };
    let server = Server::start(port, &[], config).await;
    let (s, planner) = client(&[port]).await;
    ztimeout!(planner.wait_for_planner(T)).unwrap();
    // 30 slow requests at once (the paper's three-bat, ~0.25 s each).
    let mut slow = fig9();
    slow.method = pb::Method::Paper as i32;
    slow.deadline_us = 20_000_000;
    let mut tasks = Vec::new();
    for _ in 0..30 {
        let (s, req) = (s.clone(), slow.clone());
        tasks.push(tokio::spawn(async move {
            let t = std::time::Instant::now();
            let r = raw_query(&s, req.encode_to_vec()).await;
            (r, t.elapsed())
        }));
    }
    let mut overloaded = 0;
    let mut planned = 0;
    for t in tasks {
        let (r, took) = ztimeout!(t).unwrap();
        match &r.result {
            Some(plan_reply::Result::Plan(_)) => planned += 1,
            Some(plan_reply::Result::Error(e)) if e.code == Code::Overloaded as i32 => {
                overloaded += 1;
                // Refused from the callback, not after waiting for a worker.
                assert!(took < Duration::from_secs(5), "OVERLOADED after {took:?}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    eprintln!("planned {planned}, overloaded {overloaded}");
    assert!(overloaded >= 20, "{overloaded} OVERLOADED of 30");
    assert!(planned >= 1);
    // Healthy afterwards.
    let ok = ztimeout!(planner.plan(&juggle_from([15.0, 60.0, 0.0, 0.0, 0.0, 0.0], 0.0, ""), T))
        .unwrap();
    assert!(ok.feasible);
    ztimeout!(s.close()).unwrap();
    server.stop().await;
}

/// A stream's warm replan is answered in the zenoh callback, so it does
/// not wait behind a cold plan that holds the only worker; the plan is the
/// one a worker gives (`callback_share` 0 sends it to the worker, behind
/// the cold plan).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_warm_replan_does_not_wait_behind_a_cold_plan() {
    let _turn = shared_turn().await;
    let params = flatland_core::Params::paper();
    let z0 = flatland_core::DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
    let z1 = flatland_core::flight(&params, &z0, 0.001).to_array();
    let mut warm_plans = Vec::new();
    for share in [0.25, 0.0] {
        let port = free_port();
        let config = ServerConfig {
            workers: 1,
            helpers: 0,
            callback_share: share,
            ..Default::default()
        };
        let server = Server::start(port, &[], config).await;
        let s = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
        // One attempt a query: a warm replan queued behind the cold plan
        // (share 0) would otherwise be sent again after 500 ms, and the
        // retry seeded from the first attempt's plan.
        let planner = Planner::connect(
            s.clone(),
            ClientConfig {
                attempt_timeout: T,
                ..ClientConfig::default()
            },
        );
        ztimeout!(planner.wait_for_planner(T)).unwrap();
        let cold = ztimeout!(planner.plan(&juggle_from(z0.to_array(), 0.0, "rig-a"), T)).unwrap();
        assert_eq!(cold.warm, pb::WarmOutcome::Cold as i32);
        // The paper's three-bat: the one worker is busy for a quarter of a
        // second or more.
        let mut slow = fig9();
        slow.method = pb::Method::Paper as i32;
        slow.deadline_us = 20_000_000;
        let slow = {
            let s = s.clone();
            tokio::spawn(async move { raw_query(&s, slow.encode_to_vec()).await })
        };
        tokio::time::sleep(Duration::from_millis(20)).await;
        let warm = ztimeout!(planner.plan(&juggle_from(z1, 0.001, "rig-a"), T)).unwrap();
        let slow_pending = !slow.is_finished();
        let slow = ztimeout!(slow).unwrap();
        assert!(
            matches!(slow.result, Some(plan_reply::Result::Plan(_))),
            "{slow:?}"
        );
        assert_eq!(warm.warm, pb::WarmOutcome::Hit as i32);
        if share > 0.0 {
            assert!(slow_pending, "the warm replan waited for the cold plan");
        }
        warm_plans.push(warm.controls);
        ztimeout!(s.close()).unwrap();
        server.stop().await;
    }
    assert_eq!(warm_plans[0], warm_plans[1]);
}

/// Python dependencies of the example, installed once under target/.
fn python_deps(root: &std::path::Path) -> std::path::PathBuf {
    let deps = root.join("target").join("pydeps");
    let have = std::process::Command::new("python3")
        .args(["-c", "import zenoh, google.protobuf"])
        .env("PYTHONPATH", &deps)
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        let req = root.join("examples/python/requirements.txt");
        let status = std::process::Command::new("python3")
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "--target",
            ])
            .arg(&deps)
            .arg("-r")
            .arg(&req)
            .status()
            .expect("python3 -m pip");
        assert!(status.success(), "pip install -r {} failed", req.display());
    }
    deps
}

/// Run examples/python/plan.py against the planner on `port`: (exit
/// success, stdout), with both streams printed for a failure's record.
async fn run_example(
    root: &std::path::Path,
    deps: &std::path::Path,
    port: u16,
    extra: &[&str],
) -> (bool, String) {
    let example = root.join("examples/python");
    let out = ztimeout!(
        tokio::process::Command::new("python3")
            .arg(example.join("plan.py"))
            .args([
                "--connect",
                &format!("tcp/127.0.0.1:{port}"),
                "--timeout",
                "10"
            ])
            .args(extra)
            .env(
                "PYTHONPATH",
                format!("{}:{}", deps.display(), example.display())
            )
            .kill_on_drop(true)
            .output()
    )
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    eprintln!(
        "python {extra:?} stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), stdout)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_python_example_gets_a_plan() {
    let _turn = shared_turn().await;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf();
    let deps = tokio::task::spawn_blocking({
        let root = root.clone();
        move || python_deps(&root)
    });
    let deps = tokio::time::timeout(Duration::from_secs(600), deps)
        .await
        .expect("pip timed out")
        .unwrap();
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let (ok, stdout) = run_example(&root, &deps, port, &[]).await;
    assert!(ok);
    assert!(
        stdout.contains("\"exact\": true") && stdout.contains("\"feasible\": true"),
        "{stdout}"
    );
    assert!(stdout.contains("CONTACT_MODE_"), "{stdout}");
    // The same example asks for a hopper plan.
    let (ok, stdout) = run_example(&root, &deps, port, &["--system", "hopper"]).await;
    assert!(ok);
    assert!(
        stdout.contains("\"SYSTEM_HOPPER\"")
            && stdout.contains("\"exact\": true")
            && stdout.contains("\"feasible\": true")
            && stdout.contains("\"foot_x\""),
        "{stdout}"
    );
    server.stop().await;
}

fn hopper_request(stream: &str, stamp: f64, x: f64) -> pb::PlanRequest {
    pb::PlanRequest {
        request_id: 7,
        stream_id: stream.into(),
        system: pb::System::Hopper as i32,
        state: state([x, 30.0, 0.0, 10.0, 0.0, 0.0]),
        state_stamp: stamp,
        goal: state([20.0, 28.0, 0.0, 5.0, 0.0, 0.0]),
        hopper: Some(pb::HopperProblem {
            hops: 3,
            ..Default::default()
        }),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_planner_serves_the_disk_and_the_hopper_at_once() {
    let _turn = shared_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let (session, planner) = client(&[port]).await;
    let timeout = Duration::from_secs(10);
    let disk = juggle_from([15.0, 60.0, 0.0, 0.0, 0.0, 0.0], 0.0, "rig");
    let mut tasks = Vec::new();
    for i in 0..10 {
        let planner = planner.clone();
        let req = if i % 2 == 0 {
            disk.clone()
        } else {
            hopper_request("", 0.0, 0.0)
        };
        tasks.push(tokio::spawn(
            async move { planner.plan(&req, timeout).await },
        ));
    }
    for (i, t) in tasks.into_iter().enumerate() {
        let p = ztimeout!(t).unwrap().unwrap();
        if i % 2 == 0 {
            assert_eq!(p.system, 0, "a disk request's plan names no system");
            assert_eq!(p.impacts.len(), 1);
            assert!(p.hops.is_empty() && p.feasible);
        } else {
            assert_eq!(p.system, pb::System::Hopper as i32);
            assert_eq!(p.hops.len(), 3);
            assert_eq!(p.controls.len(), 6);
            assert!(p.exact && p.feasible, "{p:?}");
            assert!(p.impacts.is_empty());
        }
    }
    // A hopper stream is warm on its next request, 1 ms later, 1 mm off.
    let first = ztimeout!(planner.plan(&hopper_request("hop", 5.0, 0.0), timeout)).unwrap();
    assert_eq!(first.warm, pb::WarmOutcome::Cold as i32);
    let next = ztimeout!(planner.plan(&hopper_request("hop", 5.001, 0.1), timeout)).unwrap();
    assert_eq!(next.warm, pb::WarmOutcome::Hit as i32);
    assert!(next.exact && next.feasible);
    // Bad hopper input: typed errors, and the planner goes on.
    let inverted = |r: &mut pb::PlanRequest| {
        r.hopper.as_mut().unwrap().terrain = vec![pb::Stone {
            x_left: Some(3.0),
            x_right: Some(1.0),
            top: 0.0,
        }];
    };
    let bad_foothold =
        |r: &mut pb::PlanRequest| r.hopper.as_mut().unwrap().footholds = vec![0, 5, 0];
    let nan = |r: &mut pb::PlanRequest| r.state = state([0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]);
    type Spoil = fn(&mut pb::PlanRequest);
    let cases: [(Spoil, Code); 3] = [
        (inverted, Code::BadRequest),
        (bad_foothold, Code::BadRequest),
        (nan, Code::InvalidState),
    ];
    for (spoil, want) in cases {
        let mut bad = hopper_request("", 0.0, 0.0);
        spoil(&mut bad);
        let e = ztimeout!(planner.plan(&bad, timeout)).unwrap_err();
        assert!(
            matches!(e, ClientError::Rejected { code, .. } if code == want),
            "{e:?}"
        );
    }
    let ok = ztimeout!(planner.plan(&disk, timeout)).unwrap();
    assert!(ok.feasible);
    drop(planner);
    ztimeout!(session.close()).unwrap();
    server.stop().await;
}

/// Threads of this process whose name starts with `prefix`, with their
/// nice values (from /proc; the name is inside the parentheses of `stat`).
#[cfg(target_os = "linux")]
fn threads_named(prefix: &str) -> Vec<i64> {
    let mut nice = Vec::new();
    for t in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else {
            continue;
        };
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        if stat[open + 1..close].starts_with(prefix) {
            // After the name: state is field 3, nice field 19.
            let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
            nice.push(fields[16].parse().unwrap());
        }
    }
    nice
}

/// The query workers and their planning helpers run at their configured nice value, below the
/// process's priority that the rig loops' threads keep, and are gone when
/// the server stops.
#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn query_workers_run_below_the_rig_loops_priority() {
    let _turn = shared_turn().await;
    let port = free_port();
    let config = ServerConfig {
        workers: 3,
        worker_nice: 7,
        helpers: 2,
        ..ServerConfig::default()
    };
    let at_seven = |prefix| threads_named(prefix).iter().filter(|n| **n == 7).count();
    let server = Server::start(port, &[], config).await;
    let t0 = std::time::Instant::now();
    while (at_seven("flatland-plan-") < 3 || at_seven("flatland-help-") < 6)
        && t0.elapsed() < Duration::from_secs(5)
    {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(
        at_seven("flatland-plan-"),
        3,
        "{:?}",
        threads_named("flatland-plan-")
    );
    // Each worker's two helpers were made by it after its priority fell,
    // so they run at its nice value too.
    assert_eq!(
        at_seven("flatland-help-"),
        6,
        "{:?}",
        threads_named("flatland-help-")
    );
    // A plan still comes from them.
    let (session, planner) = client(&[port]).await;
    let r = ztimeout!(planner.plan(&fig9(), Duration::from_secs(5)));
    assert!(r.is_ok(), "{r:?}");
    let _ = session.close().await;
    server.stop().await;
    assert_eq!(at_seven("flatland-plan-"), 0, "workers outlived the server");
    assert_eq!(at_seven("flatland-help-"), 0, "helpers outlived the server");
}
