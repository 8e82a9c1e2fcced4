//! The view against bad input and many pages, in-process: a zenoh peer for
//! the view and one for the rigs, on loopback (multicast off, a free port
//! each), the page's socket from tokio-tungstenite. Every await is under a
//! timeout.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::net::SocketAddr;
use std::time::Duration;

use flatland_proto as pb;
use flatland_view::{ViewConfig, run};
use futures_util::{SinkExt, StreamExt};
use prost::Message as _;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;
use zenoh::Session;

const T: Duration = Duration::from_secs(10);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The one loopback config (`flatland_client::loopback_config`).
fn loopback(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    flatland_client::loopback_config(listen.as_slice(), connect.as_slice()).unwrap()
}

struct Running {
    addr: SocketAddr,
    rigs: Session,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<flatland_view::ViewStats, flatland_view::ViewError>>,
}

impl Running {
    async fn start(control: bool) -> Self {
        Self::start_with(ViewConfig {
            control,
            ..ViewConfig::default()
        })
        .await
    }

    async fn start_with(cfg: ViewConfig) -> Self {
        let port = free_port();
        let view_session = zenoh::open(loopback(Some(port), None)).await.unwrap();
        let rigs = zenoh::open(loopback(None, Some(port))).await.unwrap();
        let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let cfg = ViewConfig {
            http: "127.0.0.1:0".parse().unwrap(),
            ..cfg
        };
        let task = tokio::spawn(run(view_session, cfg, None, Some(bound_tx), async {
            let _ = stop_rx.await;
        }));
        let addr = tokio::time::timeout(T, bound_rx).await.unwrap().unwrap();
        // Let the sessions meet.
        tokio::time::sleep(Duration::from_millis(300)).await;
        Self {
            addr,
            rigs,
            stop: Some(stop),
            task,
        }
    }

    async fn stop(mut self) -> flatland_view::ViewStats {
        let _ = self.stop.take().unwrap().send(());
        let s = tokio::time::timeout(T, self.task)
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        let _ = self.rigs.close().await;
        s
    }

    /// GET a path: (status, body).
    async fn get(&self, path: &str) -> (u16, String) {
        tokio::time::timeout(T, async {
            let mut s = tokio::net::TcpStream::connect(self.addr).await.unwrap();
            let req = format!(
                "GET {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
                self.addr
            );
            s.write_all(req.as_bytes()).await.unwrap();
            let mut out = Vec::new();
            s.read_to_end(&mut out).await.unwrap();
            let text = String::from_utf8_lossy(&out).to_string();
            let status = text[9..12].parse().unwrap();
            let body = text.split_once("\r\n\r\n").map_or("", |x| x.1).to_string();
            (status, body)
        })
        .await
        .unwrap()
    }

    async fn stats(&self) -> serde_json::Value {
        let (status, body) = self.get("/stats").await;
        assert_eq!(status, 200);
        // The body may be chunked: take the JSON object inside.
        let start = body.find('{').unwrap();
        let end = body.rfind('}').unwrap();
        serde_json::from_str(&body[start..=end]).unwrap()
    }

    async fn page(&self) -> Page {
        let url = format!("ws://{}/ws", self.addr);
        let (ws, _) = tokio::time::timeout(T, tokio_tungstenite::connect_async(url))
            .await
            .unwrap()
            .unwrap();
        Page { ws }
    }

    async fn publish(&self, key: &str, bytes: Vec<u8>) {
        tokio::time::timeout(T, self.rigs.put(key, bytes))
            .await
            .unwrap()
            .unwrap();
    }
}

struct Page {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
}

impl Page {
    /// The next text message that satisfies `want`, as JSON.
    async fn until(
        &mut self,
        what: &str,
        want: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        tokio::time::timeout(T, async {
            loop {
                match self.ws.next().await {
                    Some(Ok(Message::Text(t))) => {
                        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                        if want(&v) {
                            return v;
                        }
                    }
                    Some(Ok(_)) => {}
                    other => panic!("socket ended waiting for {what}: {other:?}"),
                }
            }
        })
        .await
        .unwrap_or_else(|_| panic!("no {what} within {T:?}"))
    }

    async fn send(&mut self, m: Message) {
        tokio::time::timeout(T, self.ws.send(m))
            .await
            .unwrap()
            .unwrap();
    }

    async fn reply(&mut self) -> serde_json::Value {
        self.until("a reply", |v| v["type"] == "error" || v["type"] == "ok")
            .await
    }
}

fn estimate(seq: u64, pose: (f64, f64, i32)) -> Vec<u8> {
    pb::Estimate {
        sequence: seq,
        stamp: seq as f64 / 60.0,
        state: Some(pb::DiskState {
            x: 30.0,
            y: 40.0,
            ..Default::default()
        }),
        pose: Some(pb::TablePose {
            x: pose.0,
            y: pose.1,
            facing: pose.2,
        }),
        ..Default::default()
    }
    .encode_to_vec()
}

fn rig<'a>(frame: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    frame["rigs"].as_array()?.iter().find(|r| r["name"] == name)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rig_publishing_malformed_messages_is_counted_and_the_good_rig_still_drawn() {
    let v = Running::start(false).await;
    let mut page = v.page().await;
    let nan = pb::Estimate {
        state: Some(pb::DiskState {
            x: f64::NAN,
            ..Default::default()
        }),
        ..Default::default()
    };
    let bad_plan = pb::RigPlan {
        plan: Some(pb::Plan {
            feasible: true,
            impacts: vec![pb::Bat {
                time: 0.3,
                ..Default::default()
            }],
            ..Default::default()
        }),
        ..Default::default()
    };
    for i in 0..20u64 {
        v.publish("flatland/rig/good/estimate", estimate(i + 1, (0.0, 0.0, 1)))
            .await;
        v.publish("flatland/rig/bad/estimate", vec![0xff; (i as usize) + 1])
            .await;
        v.publish("flatland/rig/bad/estimate", nan.encode_to_vec())
            .await;
        v.publish("flatland/rig/bad/status", vec![0x0a, 0xff, 0xff])
            .await;
        // A feasible-looking plan whose bat has no pre- or post-state.
        v.publish("flatland/rig/bad/plan", bad_plan.encode_to_vec())
            .await;
        v.publish("flatland/hopper/h/status", b"not protobuf".to_vec())
            .await;
        v.publish("flatland/sim/bad/truth", vec![0x09]).await;
    }
    let f = page
        .until("the good rig and the drops", |f| {
            rig(f, "good").is_some_and(|r| r["estimate"]["sequence"] == 20)
                && f["dropped"]["malformed"]["rig plan"] == 20
                && f["dropped"]["malformed"]["hopper status"] == 20
        })
        .await;
    let good = rig(&f, "good").unwrap();
    assert_eq!(good["estimate"]["disk"][0], 30.0);
    // Nothing it sent was taken: it is not a rig on the page.
    assert!(rig(&f, "bad").is_none(), "{f}");
    let d = &f["dropped"];
    assert_eq!(d["malformed"]["rig estimate"], 40, "{d}");
    assert_eq!(d["malformed"]["rig status"], 20, "{d}");
    assert_eq!(d["malformed"]["sim truth"], 20, "{d}");
    assert!(
        d["last_malformed"].as_str().unwrap().contains("from"),
        "{d}"
    );
    // The page and the stats still serve, and say the same.
    let (status, body) = v.get("/").await;
    assert_eq!(status, 200);
    assert!(body.contains("<canvas id=\"table\""));
    let s = v.stats().await;
    assert_eq!(s["dropped"]["malformed"]["rig plan"], 20);
    drop(page);
    v.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_the_socket_is_answered_counted_and_sends_no_goal() {
    let v = Running::start(false).await;
    let goals = v
        .rigs
        .declare_subscriber("flatland/rig/*/goal")
        .await
        .unwrap();
    v.publish("flatland/rig/r/estimate", estimate(1, (0.0, 0.0, 1)))
        .await;
    let mut page = v.page().await;
    let mut other = v.page().await;
    page.until("the rig", |f| rig(f, "r").is_some()).await;
    let garbage: Vec<Message> = vec![
        Message::text("hello"),
        Message::text("{"),
        Message::text("[1,2,3]"),
        Message::text(r#"{"type":"launch"}"#),
        Message::text(r#"{"type":"goal","rig":"r"}"#),
        Message::text(r#"{"type":"goal","rig":"r","mode":"juggle","goal":[1e999,1]}"#),
        Message::binary(vec![0u8, 159, 146, 150]),
    ];
    for m in garbage {
        page.send(m).await;
        let r = page.reply().await;
        assert_eq!(r["type"], "error", "{r}");
    }
    // Well-formed commands this view refuses: read-only, and no switch.
    page.send(Message::text(
        r#"{"type":"goal","rig":"r","mode":"juggle","goal":[35,35]}"#,
    ))
    .await;
    let r = page.reply().await;
    assert!(r["message"].as_str().unwrap().contains("read-only"), "{r}");
    page.send(Message::text(r#"{"type":"planner","run":false}"#))
        .await;
    assert_eq!(page.reply().await["type"], "error");
    // Over the size limit: the socket is closed, the view goes on.
    page.send(Message::text("x".repeat(10_000))).await;
    let closed = tokio::time::timeout(T, async {
        loop {
            match page.ws.next().await {
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return true,
                Some(Ok(_)) => {}
            }
        }
    })
    .await
    .unwrap();
    assert!(closed);
    // (The other page's socket holds frames sent while it did not read.)
    let f = other
        .until("a frame counting the garbage", |f| {
            f["dropped"]["socket_oversize"] == 1
        })
        .await;
    let d = &f["dropped"];
    assert_eq!(d["socket_garbage"], 7, "{d}");
    assert_eq!(d["commands_refused"], 2, "{d}");
    assert_eq!(d["socket_oversize"], 1, "{d}");
    assert!(rig(&f, "r").is_some());
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(goals.drain().count(), 0, "a refused command put a goal");
    drop(other);
    v.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn goals_from_the_page_reach_the_rig_in_its_own_frame() {
    let v = Running::start(true).await;
    let goals = v
        .rigs
        .declare_subscriber("flatland/rig/m/goal")
        .await
        .unwrap();
    // A mirrored batter at x = 100: table (65, 35) is (35, 35) in its frame.
    v.publish("flatland/rig/m/estimate", estimate(1, (100.0, 0.0, -1)))
        .await;
    let mut page = v.page().await;
    page.until("the rig", |f| {
        rig(f, "m").is_some_and(|r| !r["estimate"].is_null())
    })
    .await;
    page.send(Message::text(
        r#"{"type":"goal","rig":"m","mode":"juggle","goal":[65,35]}"#,
    ))
    .await;
    assert_eq!(page.reply().await["type"], "ok");
    let s = tokio::time::timeout(T, goals.recv_async())
        .await
        .unwrap()
        .unwrap();
    let g = pb::rig::decode_goal(&s.payload().to_bytes()).unwrap();
    assert_eq!(g.mode, pb::RigMode::Juggle);
    assert_eq!((g.goal.x, g.goal.y), (35.0, 35.0));
    page.send(Message::text(
        r#"{"type":"goal","rig":"m","mode":"reach","goal":[65,35,0.5,3,0,2]}"#,
    ))
    .await;
    assert_eq!(page.reply().await["type"], "ok");
    let s = tokio::time::timeout(T, goals.recv_async())
        .await
        .unwrap()
        .unwrap();
    let r = pb::rig::decode_goal(&s.payload().to_bytes()).unwrap();
    assert_eq!(r.mode, pb::RigMode::Reach);
    assert_eq!(r.goal.to_array(), [35.0, 35.0, -0.5, -3.0, 0.0, -2.0]);
    assert!(r.sequence > g.sequence);
    // Not echoed by a status (no bridge here): reported not taken.
    let f = page
        .until("the goal reported not taken", |f| {
            rig(f, "m").is_some_and(|r| r["goal_sent"]["taken"] == false)
        })
        .await;
    assert_eq!(rig(&f, "m").unwrap()["goal_sent"]["mode"], "REACH");
    // A goal the bridge would refuse is refused here, and not sent.
    for bad in [
        r#"{"type":"goal","rig":"m","mode":"reach","goal":[65,35]}"#,
        r#"{"type":"goal","rig":"m","mode":"dance","goal":[65,35]}"#,
        r#"{"type":"goal","rig":"nobody","mode":"stop"}"#,
    ] {
        page.send(Message::text(bad)).await;
        assert_eq!(page.reply().await["type"], "error", "{bad}");
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(goals.drain().count(), 0);
    drop(page);
    v.stop().await;
}

/// Raise the soft limit on open files toward the hard one: a thousand
/// sockets each way need more than some machines' 1024.
fn more_files(want: u64) {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    let l = getrlimit(Resource::Nofile);
    if l.current.is_some_and(|c| c < want) {
        let _ = setrlimit(
            Resource::Nofile,
            Rlimit {
                current: Some(l.maximum.map_or(want, |m| m.min(want))),
                maximum: l.maximum,
            },
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thousand_tabs_are_refused_past_the_limit_and_the_view_keeps_serving() {
    more_files(8192);
    let v = Running::start(false).await;
    v.publish("flatland/rig/r/estimate", estimate(1, (0.0, 0.0, 1)))
        .await;
    let url = format!("ws://{}/ws", v.addr);
    let mut open = Vec::new();
    let mut refused = 0;
    for chunk in 0..10 {
        let tries: Vec<_> = (0..100)
            .map(|_| tokio::spawn(tokio_tungstenite::connect_async(url.clone())))
            .collect();
        for t in tries {
            match tokio::time::timeout(T, t).await.unwrap().unwrap() {
                Ok((ws, _)) => open.push(ws),
                Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                    assert_eq!(r.status(), 503, "chunk {chunk}");
                    refused += 1;
                }
                Err(e) => panic!("chunk {chunk}: {e}"),
            }
        }
    }
    // The default limit, 64 pages; these do not read their frames.
    assert_eq!(open.len(), 64);
    assert_eq!(refused, 936);
    let (status, _) = v.get("/").await;
    assert_eq!(status, 200);
    let s = v.stats().await;
    assert_eq!(s["dropped"]["connections_refused"], 936, "{s}");
    assert_eq!(s["clients"], 64, "{s}");
    // The tabs close: their places come back, and a new page is served.
    drop(open);
    let mut page = tokio::time::timeout(T, async {
        loop {
            if let Ok((ws, _)) = tokio_tungstenite::connect_async(url.clone()).await {
                return Page { ws };
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .unwrap();
    page.until("a frame", |f| rig(f, "r").is_some()).await;
    drop(page);
    // And with every tab closed, the view makes no more frames.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let a = v.stats().await;
    assert_eq!(a["clients"], 0, "{a}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let b = v.stats().await;
    assert_eq!(
        a["frames_made"], b["frames_made"],
        "frames made with no page open"
    );
    v.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_that_stops_reading_is_closed_and_the_others_go_on() {
    let v = Running::start_with(ViewConfig {
        send_timeout: Duration::from_millis(300),
        rate_hz: 240.0,
        ..ViewConfig::default()
    })
    .await;
    // Big frames, fast: sixty rigs, 240 a second (about 8 MB/s), so the
    // kernel's buffers fill within a second.
    for k in 0..60 {
        v.publish(
            &format!("flatland/rig/r{k}/estimate"),
            estimate(1, (0.0, 0.0, 1)),
        )
        .await;
    }
    // A page whose socket takes almost nothing: a 2 kB receive buffer, and
    // it never reads.
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(2048).unwrap();
    let stream = tokio::time::timeout(T, sock.connect(v.addr))
        .await
        .unwrap()
        .unwrap();
    let (_stuck, _) = tokio::time::timeout(
        T,
        tokio_tungstenite::client_async(format!("ws://{}/ws", v.addr), stream),
    )
    .await
    .unwrap()
    .unwrap();
    let mut page = v.page().await;
    let f = page
        .until("the stuck page closed and its place given back", |f| {
            f["dropped"]["slow_clients_closed"] == 1 && f["clients"] == 1
        })
        .await;
    // The reading page goes on getting new frames.
    let n = f["frame"].as_u64().unwrap();
    page.until("newer frames", |f| {
        f["frame"].as_u64().is_some_and(|m| m > n + 10)
    })
    .await;
    drop(page);
    v.stop().await;
}
