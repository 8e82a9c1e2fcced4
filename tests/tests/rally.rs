//! Two rigs rallying on one simulated table through one planner: each
//! bridge on its own zenoh session, in real time (`flatland_scenarios::rally::rally`,
//! the scenario `flatland demo --rally` runs).

use std::time::Duration;

use flatland_scenarios::rally::{RallyRun, RallyScenario, Restart, rally};
use flatland_server::ServerConfig;

use crate::common::{Server, free_port, real_time_turn, zconfig};

fn summary(r: &RallyRun) -> String {
    let errs: Vec<String> = r.apex_errors_cm.iter().map(|e| format!("{e:.2}")).collect();
    format!(
        "{} passes, drops {} ({:?}), wrong-batter hits {}, bats {:?}, apex errors [{}] cm, restart {:?}, {:.1} s, table left a stalled bridge behind {} times",
        r.passes.len(),
        r.drops,
        r.lost,
        r.wrong_batter_hits,
        r.bats,
        errs.join(", "),
        r.restart,
        r.time,
        r.log.left_behind
    )
}

async fn run(sc: &RallyScenario, wall: u64) -> RallyRun {
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let a = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let b = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let r = tokio::time::timeout(
        Duration::from_secs(wall),
        rally([a.clone(), b.clone()], [a.clone(), b.clone()], sc, |_| {}),
    )
    .await
    .expect("the rally hung")
    .unwrap();
    let _ = ztimeout!(a.close());
    let _ = ztimeout!(b.close());
    server.stop().await;
    // Shown when a test fails: every bat as the table saw it, and each
    // bridge's loop figures, to tell a slow machine from a wrong plan.
    eprintln!("{}", summary(&r));
    for m in &r.log.impacts {
        eprintln!(
            "bat t {:.3} batter {} theta {:.3} rate {:.2} along {:.1} {} pre ({:.1}, {:.1}; {:.1}, {:.1}) post ({:.1}, {:.1})",
            m.time,
            m.batter,
            m.theta,
            m.theta_dot,
            m.along,
            m.mode,
            m.pre.x,
            m.pre.y,
            m.pre.xd,
            m.pre.yd,
            m.post.xd,
            m.post.yd
        );
    }
    for l in &r.loops {
        eprintln!("loop {l:?}");
    }
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn twenty_passes_with_camera_noise_and_no_drop() {
    let _turn = real_time_turn().await;
    let sc = RallyScenario {
        passes: 20,
        seed: 3,
        noisy: true,
        max_time: 150.0,
        ..RallyScenario::default()
    };
    let r = run(&sc, 200).await;
    let s = summary(&r);
    assert_eq!(r.drops, 0, "{s}");
    assert_eq!(r.passes.len(), 20, "{s}");
    // Each rig passes in turn, and every pass peaks near the receiver's
    // reception point (the plans' own error is under a millimetre; the
    // estimate's noise and the bat's timing add the rest).
    for (k, p) in r.passes.iter().enumerate() {
        assert_eq!(p.from, k % 2, "{s}");
        assert!(p.error_cm < 3.0, "pass {}: {s}", p.pass);
    }
    assert_eq!(r.wrong_batter_hits, 0, "{s}");
    assert!(r.max_torque_nm <= r.torque_limit_nm && r.max_speed <= r.speed_limit);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restarted_bridge_is_waited_for_while_the_other_rig_juggles() {
    let _turn = real_time_turn().await;
    let sc = RallyScenario {
        passes: 5,
        seed: 4,
        max_time: 90.0,
        restart: Some(Restart {
            rig: 1,
            after_passes: 2,
            down: 4.0,
        }),
        ..RallyScenario::default()
    };
    let r = run(&sc, 150).await;
    let s = summary(&r);
    assert_eq!(r.drops, 0, "{s}");
    let rs = r.restart.clone().expect("no restart made");
    // Rig 1 went down after pass 2 (to rig 0), with rig 0 owning the disk:
    // rig 0 kept it in the air, passing nothing, until rig 1 was back.
    assert!(rs.started_at > rs.stopped_at + 3.9, "{s}");
    assert_eq!(rs.passes_while_down, 0, "{s}");
    assert!(rs.bats_while_down >= 3, "{s}");
    // Then the rally resumed with the new bridge.
    assert_eq!(r.passes.len(), 5, "{s}");
    assert!(rs.passes_after >= 3, "{s}");
    assert!(r.passes[2].time > rs.started_at, "{s}");
    assert_eq!(r.wrong_batter_hits, 0, "{s}");
}
