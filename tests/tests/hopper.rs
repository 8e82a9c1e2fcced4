//! The hopper controller's whole loop over zenoh on loopback: an
//! in-process planner, the simulated hopper and its controller on their
//! own session, in real time, on the courses shipped in examples/courses.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use flatland_hopper::Course;
use flatland_proto as pb;
use flatland_scenarios::course::{CourseOptions, CourseReport, fly_course};
use flatland_server::ServerConfig;
use prost::Message;

use crate::common::{Server, free_port, real_time_turn, zconfig};

fn course(name: &str) -> Course {
    let path = format!(
        "{}/../examples/courses/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    Course::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn summary(r: &CourseReport) -> String {
    let f: Vec<String> = r
        .footholds
        .iter()
        .map(|f| {
            format!(
                "{}{}:{:+.2}",
                f.stone,
                if f.on_stone { "" } else { "!" },
                f.from_centre
            )
        })
        .collect();
    format!(
        "{} seed {}: {} hops [{}], finished {}, falls {:?}, plans {}, fallbacks {}, late {}, errors {:?}, estimate to plan {:?}",
        r.course,
        r.seed,
        r.hops,
        f.join(" "),
        r.finished,
        r.falls,
        r.controller.plans,
        r.controller.fallbacks,
        r.controller.late,
        r.controller.errors,
        r.controller.estimate_to_plan_ms
    )
}

/// Stopped on the last stone, nothing fallen, no stone skipped, and (with
/// `every_foot`) every foot on the stone the course wanted: no stop on the
/// way. With noise a planned or fallback stop (a hop on the stone it
/// stands on) is allowed.
fn crossed(r: &CourseReport, every_foot: bool) {
    let s = summary(r);
    eprintln!("{s}");
    assert!(r.falls.is_empty(), "{s}");
    assert!(r.finished, "{s}");
    if every_foot {
        assert!(r.footholds.iter().all(|f| f.on_stone), "{s}");
    }
    let stones: Vec<usize> = r.footholds.iter().map(|f| f.stone).collect();
    assert!(
        stones.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1),
        "{s}"
    );
    assert_eq!(stones[0], 0, "{s}");
}

async fn fly(port: u16, name: &str, noisy: bool, seed: u64) -> CourseReport {
    let session = ztimeout!(zenoh::open(zconfig(&[], &[port]))).unwrap();
    let opts = CourseOptions {
        seed,
        noisy,
        max_time: 40.0,
        ..CourseOptions::default()
    };
    let r = tokio::time::timeout(
        Duration::from_secs(60),
        fly_course(session.clone(), &course(name), &opts),
    )
    .await
    .expect("the course run hung")
    .unwrap();
    let _ = session.close().await;
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_easy_course_is_crossed_with_every_foot_on_its_stone() {
    let _turn = real_time_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    let r = fly(port, "easy", false, 1).await;
    server.stop().await;
    crossed(&r, true);
    assert_eq!(r.controller.fallbacks, 0, "{}", summary(&r));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_hard_course_is_crossed_with_camera_like_noise() {
    let _turn = real_time_turn().await;
    let port = free_port();
    let server = Server::start(port, &[], ServerConfig::default()).await;
    // Of 10 seeds 8 cross (docs/hopper.md, "The hopper controller"); seeds 3 and 6
    // fall. Seed 5 needs one flight on the fallback.
    let r = fly(port, "hard", true, 5).await;
    server.stop().await;
    crossed(&r, false);
}

/// The planner goes away mid-course: the controller hops in place on the
/// fallback law, says so in its status, falls nowhere, and finishes the
/// course once a new planner comes.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn without_a_planner_it_hops_in_place_and_resumes_when_one_returns() {
    let _turn = real_time_turn().await;
    // The hopper listens; planners connect to it, so a new one finds it
    // at once.
    let hub = free_port();
    let session = ztimeout!(zenoh::open(zconfig(&[hub], &[]))).unwrap();
    let statuses: Arc<Mutex<Vec<pb::HopperStatus>>> = Arc::default();
    let st = Arc::clone(&statuses);
    let _sub = ztimeout!(
        session
            .declare_subscriber("flatland/hopper/hopper1/status")
            .callback(move |s| {
                if let Ok(m) = pb::HopperStatus::decode(&*s.payload().to_bytes()) {
                    st.lock().unwrap().push(m);
                }
            })
    )
    .unwrap();
    let first = Server::start(free_port(), &[hub], ServerConfig::default()).await;
    let opts = CourseOptions {
        max_time: 45.0,
        ..CourseOptions::default()
    };
    let easy = course("easy");
    let s = session.clone();
    let run = tokio::spawn(async move { fly_course(s, &easy, &opts).await });
    let wait_for = |what: &'static str, f: Box<dyn Fn(&pb::HopperStatus) -> bool + Send>| {
        let st = Arc::clone(&statuses);
        async move {
            let t0 = tokio::time::Instant::now();
            loop {
                if let Some(s) = st.lock().unwrap().iter().rev().find(|s| f(s)) {
                    return s.clone();
                }
                assert!(t0.elapsed() < Duration::from_secs(30), "never: {what}");
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    // Two stones crossed on plans, then the planner goes.
    let before = wait_for("two touchdowns", Box::new(|s| s.touchdowns >= 2)).await;
    first.stop().await;
    // Where it stood when the first flight went on the fallback (a plan
    // asked for just before the planner went may still have come).
    let one = wait_for("a flight on the fallback", Box::new(|s| s.fallbacks >= 1)).await;
    let three = wait_for(
        "three flights on the fallback",
        Box::new(|s| s.fallbacks >= 3),
    )
    .await;
    let four = wait_for(
        "four flights on the fallback",
        Box::new(|s| s.fallbacks >= 4),
    )
    .await;
    assert!(!four.fallen);
    let said = statuses
        .lock()
        .unwrap()
        .iter()
        .any(|s| s.source == pb::HopSource::Fallback as i32 && !s.faults.is_empty());
    assert!(said, "the status never said it was on the fallback");
    // At most a stone gained while it stopped, then hopping in place.
    assert!(one.stone >= before.stone, "{before:?} {one:?}");
    assert!(three.stone <= one.stone + 1, "{one:?} {three:?}");
    assert_eq!(four.stone, three.stone, "{three:?} {four:?}");
    let plans = four.plans;
    let second = Server::start(free_port(), &[hub], ServerConfig::default()).await;
    let r = tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("the course run hung")
        .unwrap()
        .unwrap();
    second.stop().await;
    let _ = session.close().await;
    eprintln!("{}", summary(&r));
    assert!(r.falls.is_empty(), "{}", summary(&r));
    assert!(r.finished, "{}", summary(&r));
    assert!(
        r.controller.plans > plans,
        "no plan after the planner came back"
    );
    assert!(r.controller.fallbacks >= 3);
}
