//! The secure layout of deploy/workstation-rig/, as shipped: its router
//! config (QUIC with mutual TLS, user/password, access control) and its node configs,
//! with only the paths, the port and the passwords replaced. Certificates
//! come from `flatland certs`. Every session is on 127.0.0.1, multicast
//! off, a free port per test, every await under a timeout.
//!
//! Each denial must be clear and fast: a node without the right
//! certificate or password fails to open its session at once, with an
//! error; a query the router denies is answered at once with no reply, which
//! the client reports as a denial. Publications and subscriptions a router
//! denies are dropped silently (zenoh tells no one); the tests show they
//! never arrive while an allowed message sent after them does.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::free_udp_port;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use flatland_client::{ClientConfig, ClientError, Planner};
use flatland_proto as pb;
use zenoh::Session;

const NODES: &[&str] = &[
    "router",
    "planner",
    "rig1",
    "rig2",
    "operator",
    "viewer",
    "router-a",
    "router-b",
    "planner-a",
    "planner-b",
];

const LAYOUT2: &str = "workstation-rig";
const LAYOUT3: &str = "two-sites";

fn deploy(layout: &str, file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy")
        .join(layout)
        .join(file)
}

fn password(user: &str) -> String {
    format!("pw-{user}-7f3a")
}

/// A CA and every node's certificate in a fresh directory, and a second CA
/// ("other/") whose certificates the router must refuse.
struct Pki {
    dir: PathBuf,
}

impl Pki {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("flatland-pki-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let d = dir.to_str().unwrap();
        let mut args = vec!["certs", "--out", d];
        args.extend(NODES);
        assert!(common::flatland(&args, None).status.success());
        let other = dir.join("other");
        let o = other.to_str().unwrap();
        assert!(
            common::flatland(&["certs", "--out", o, "operator"], None)
                .status
                .success()
        );
        let users: String = NODES
            .iter()
            .map(|u| format!("{u}:{}\n", password(u)))
            .collect();
        std::fs::write(dir.join("users.txt"), users).unwrap();
        Self { dir }
    }

    fn path(&self, file: &str) -> String {
        self.dir.join(file).to_str().unwrap().to_string()
    }
}

impl Drop for Pki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) {
    c.insert_json5(key, value)
        .unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
}

fn quoted(s: &str) -> String {
    serde_json::to_string(s).unwrap()
}

/// A router's shipped config (`layout`/`name`.json5) on `port`, with the
/// test's files; dialling `connect` (another router's port) if given.
fn router_config(
    pki: &Pki,
    layout: &str,
    name: &str,
    port: u16,
    connect: Option<u16>,
) -> zenoh::Config {
    let mut c = zenoh::Config::from_file(deploy(layout, &format!("{name}.json5"))).unwrap();
    set(
        &mut c,
        "listen/endpoints",
        &format!("[\"quic/127.0.0.1:{port}\"]"),
    );
    let eps = connect.map_or(String::new(), |p| format!("\"quic/127.0.0.1:{p}\""));
    set(&mut c, "connect/endpoints", &format!("[{eps}]"));
    let (pem, key) = (format!("{name}.pem"), format!("{name}.key"));
    for (k, f) in [
        ("root_ca_certificate", "ca.pem"),
        ("listen_certificate", pem.as_str()),
        ("listen_private_key", key.as_str()),
        ("connect_certificate", pem.as_str()),
        ("connect_private_key", key.as_str()),
    ] {
        set(
            &mut c,
            &format!("transport/link/tls/{k}"),
            &quoted(&pki.path(f)),
        );
    }
    set(
        &mut c,
        "transport/auth/usrpwd/dictionary_file",
        &quoted(&pki.path("users.txt")),
    );
    // A router that dials another presents its own user and password.
    if c.get_json("transport/auth/usrpwd/user")
        .is_ok_and(|u| u != "null")
    {
        set(&mut c, "transport/auth/usrpwd/user", &quoted(name));
        set(
            &mut c,
            "transport/auth/usrpwd/password",
            &quoted(&password(name)),
        );
    }
    c
}

/// What a node presents: its shipped config, and which certificate,
/// user and password it uses.
struct Node<'a> {
    layout: &'a str,
    file: &'a str,
    cert: Option<&'a str>,
    user: &'a str,
    password: String,
}

impl<'a> Node<'a> {
    /// The node as deployed: its own certificate, user and password.
    fn proper(name: &'a str) -> Self {
        Self {
            layout: LAYOUT2,
            file: name,
            cert: Some(name),
            user: name,
            password: password(name),
        }
    }
}

fn node_config(pki: &Pki, port: u16, n: &Node) -> zenoh::Config {
    let mut c = zenoh::Config::from_file(deploy(n.layout, &format!("{}.json5", n.file))).unwrap();
    set(
        &mut c,
        "connect/endpoints",
        &format!("[\"quic/127.0.0.1:{port}\"]"),
    );
    set(
        &mut c,
        "transport/link/tls/root_ca_certificate",
        &quoted(&pki.path("ca.pem")),
    );
    match n.cert {
        Some(cert) => {
            set(
                &mut c,
                "transport/link/tls/connect_certificate",
                &quoted(&pki.path(&format!("{cert}.pem"))),
            );
            set(
                &mut c,
                "transport/link/tls/connect_private_key",
                &quoted(&pki.path(&format!("{cert}.key"))),
            );
        }
        None => {
            set(&mut c, "transport/link/tls/connect_certificate", "null");
            set(&mut c, "transport/link/tls/connect_private_key", "null");
        }
    }
    set(&mut c, "transport/auth/usrpwd/user", &quoted(n.user));
    set(
        &mut c,
        "transport/auth/usrpwd/password",
        &quoted(&n.password),
    );
    c
}

async fn open(c: zenoh::Config) -> zenoh::Result<Session> {
    tokio::time::timeout(Duration::from_secs(10), zenoh::open(c))
        .await
        .expect("zenoh::open hung")
}

/// The planning service on `session` until the sender fires.
fn serve(
    session: &Session,
    cfg: flatland_server::ServerConfig,
) -> (
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<()>,
) {
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let s = session.clone();
    let served = tokio::spawn(async move {
        flatland_server::run(s, cfg, async {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    (stop, served)
}

/// The router, and the planning service connected to it as the "planner"
/// node (the zenohd variant of the layout: the planner's own rules apply).
struct Site {
    pki: Pki,
    port: u16,
    router: Session,
    planner: Session,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    served: Option<tokio::task::JoinHandle<()>>,
}

impl Site {
    async fn start(tag: &str) -> Self {
        let pki = Pki::new(tag);
        let port = free_udp_port();
        let router = open(router_config(&pki, LAYOUT2, "router", port, None))
            .await
            .unwrap();
        let planner = open(node_config(&pki, port, &Node::proper("planner")))
            .await
            .unwrap();
        let cfg = flatland_server::ServerConfig {
            workers: 1,
            ..Default::default()
        };
        let (stop, served) = serve(&planner, cfg);
        Self {
            pki,
            port,
            router,
            planner,
            stop: Some(stop),
            served: Some(served),
        }
    }

    async fn node(&self, name: &str) -> Session {
        open(node_config(&self.pki, self.port, &Node::proper(name)))
            .await
            .unwrap_or_else(|e| panic!("{name} cannot connect: {e}"))
    }

    async fn close(mut self, others: Vec<Session>) {
        for s in others {
            let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
        }
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(h) = self.served.take() {
            tokio::time::timeout(Duration::from_secs(10), h)
                .await
                .unwrap()
                .unwrap();
        }
        let _ = tokio::time::timeout(Duration::from_secs(5), self.planner.close()).await;
        let _ = tokio::time::timeout(Duration::from_secs(5), self.router.close()).await;
    }
}

fn request() -> pb::PlanRequest {
    pb::PlanRequest {
        bats: 1,
        state: Some(pb::DiskState {
            x: 15.0,
            y: 60.0,
            ..Default::default()
        }),
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_right_certificate_and_password_open_a_session() {
    let site = Site::start("open").await;
    // The proper operator connects and plans.
    let ok = site.node("operator").await;
    let plan = Planner::connect(ok.clone(), ClientConfig::default())
        .plan(&request(), Duration::from_secs(5))
        .await;
    assert!(plan.is_ok(), "{plan:?}");
    let cases = [
        (
            "no certificate",
            Node {
                cert: None,
                ..Node::proper("operator")
            },
        ),
        (
            "a certificate from another CA",
            Node {
                cert: Some("other/operator"),
                ..Node::proper("operator")
            },
        ),
        (
            "a wrong password",
            Node {
                password: "guess".into(),
                ..Node::proper("operator")
            },
        ),
        (
            "another node's certificate with its own user name",
            Node {
                cert: Some("viewer"),
                ..Node::proper("operator")
            },
        ),
    ];
    for (what, n) in cases {
        let t = Instant::now();
        let r = open(node_config(&site.pki, site.port, &n)).await;
        let took = t.elapsed();
        eprintln!(
            "{what}: {:?} after {took:?}",
            r.as_ref().err().map(ToString::to_string)
        );
        match r {
            Err(e) => assert!(!e.to_string().is_empty()),
            Ok(s) => {
                // Mismatched certificate and user: the session opens (both
                // are valid) but the node matches no subject, so the
                // router's default deny leaves it nothing: not even a plan.
                assert_eq!(what, "another node's certificate with its own user name");
                let r = Planner::connect(s.clone(), ClientConfig::default())
                    .plan(&request(), Duration::from_secs(2))
                    .await;
                assert!(r.is_err(), "{r:?}");
                let _ = s.close().await;
            }
        }
        assert!(took < Duration::from_secs(5), "{what}: {took:?}");
    }
    site.close(vec![ok]).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rig_may_not_query_the_planner_and_is_told_so_at_once() {
    let site = Site::start("query").await;
    let viewer = site.node("viewer").await;
    let p = Planner::connect(viewer.clone(), ClientConfig::default())
        .plan(&request(), Duration::from_secs(5))
        .await;
    assert!(p.is_ok(), "a viewer may plan: {p:?}");
    let rig = site.node("rig1").await;
    let t = Instant::now();
    let r = Planner::connect(rig.clone(), ClientConfig::default())
        .plan(&request(), Duration::from_secs(5))
        .await;
    let took = t.elapsed();
    eprintln!("rig1 querying the planner: {r:?} after {took:?}");
    assert!(matches!(r, Err(ClientError::Denied(_))), "{r:?}");
    site.close(vec![viewer, rig]).await;
}

/// Subscribe to `key` on `s`, returning a channel of payloads.
async fn listen(s: &Session, key: &str) -> tokio::sync::mpsc::UnboundedReceiver<Vec<u8>> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    s.declare_subscriber(key)
        .callback(move |sample| {
            let _ = tx.send(sample.payload().to_bytes().to_vec());
        })
        .background()
        .await
        .unwrap();
    rx
}

/// Wait until `rx` holds `wanted`; fail if it first holds `forbidden`.
async fn expect_only(
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<Vec<u8>>,
    wanted: &[u8],
    forbidden: &[u8],
) {
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        let left = end.saturating_duration_since(Instant::now());
        let got = tokio::time::timeout(left, rx.recv())
            .await
            .unwrap_or_else(|_| panic!("{:?} never arrived", String::from_utf8_lossy(wanted)))
            .unwrap();
        assert_ne!(got, forbidden, "a denied message arrived");
        if got == wanted {
            break;
        }
    }
    // Anything still in flight behind it.
    tokio::time::sleep(Duration::from_millis(100)).await;
    while let Ok(got) = rx.try_recv() {
        assert_ne!(got, forbidden, "a denied message arrived");
    }
}

/// Publish `payload` on `key` from `s` until `rx` sees it (the
/// subscription may need a moment to reach the router), or fail; fail too
/// if `rx` shows `forbidden` meanwhile.
async fn put_until_seen(
    s: &Session,
    key: &str,
    payload: &[u8],
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<Vec<u8>>,
    forbidden: &[u8],
) {
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        s.put(key, payload.to_vec()).await.unwrap();
        if let Ok(Some(got)) = tokio::time::timeout(Duration::from_millis(100), rx.recv()).await {
            assert_ne!(got, forbidden, "a denied message arrived");
            if got == payload {
                return;
            }
        }
        assert!(
            Instant::now() < end,
            "{key}: an allowed message never arrived"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_planners_publish_plans_and_a_rig_hears_only_its_own() {
    let site = Site::start("plans").await;
    let (rig1, rig2, operator) = (
        site.node("rig1").await,
        site.node("rig2").await,
        site.node("operator").await,
    );
    let mut at_rig1 = listen(&rig1, "flatland/rig/rig1/plan").await;
    let mut rig1_snooping = listen(&rig1, "flatland/rig/rig2/plan").await;
    let mut at_rig2 = listen(&rig2, "flatland/rig/rig2/plan").await;
    // The planner's plans reach each rig.
    put_until_seen(
        &site.planner,
        "flatland/rig/rig1/plan",
        b"planner-1",
        &mut at_rig1,
        b"-",
    )
    .await;
    put_until_seen(
        &site.planner,
        "flatland/rig/rig2/plan",
        b"planner-2",
        &mut at_rig2,
        b"-",
    )
    .await;
    // An operator (allowed to plan and set goals) may not publish a plan.
    operator
        .put("flatland/rig/rig1/plan", b"forged".to_vec())
        .await
        .unwrap();
    site.planner
        .put("flatland/rig/rig1/plan", b"planner-3".to_vec())
        .await
        .unwrap();
    expect_only(&mut at_rig1, b"planner-3", b"forged").await;
    // rig1's subscription to rig2's plans gets nothing, while rig2 gets them.
    site.planner
        .put("flatland/rig/rig2/plan", b"planner-4".to_vec())
        .await
        .unwrap();
    expect_only(&mut at_rig2, b"planner-4", b"").await;
    assert!(
        rig1_snooping.try_recv().is_err(),
        "rig1 received rig2's plans"
    );
    site.close(vec![rig1, rig2, operator]).await;
}

/// The operator's goals for rig1 reach `goal1` (rig1's subscription); a
/// viewer's, sent between two of the operator's, never does.
async fn operator_not_viewer_sets_rig1s_goal(
    operator: &Session,
    viewer: &Session,
    goal1: &mut tokio::sync::mpsc::UnboundedReceiver<Vec<u8>>,
) {
    put_until_seen(operator, "flatland/rig/rig1/goal", b"op-1", goal1, b"-").await;
    viewer
        .put("flatland/rig/rig1/goal", b"viewer".to_vec())
        .await
        .unwrap();
    operator
        .put("flatland/rig/rig1/goal", b"op-2".to_vec())
        .await
        .unwrap();
    expect_only(goal1, b"op-2", b"viewer").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn goals_and_estimates_only_where_allowed() {
    let site = Site::start("goals").await;
    let (rig1, rig2, operator, viewer) = (
        site.node("rig1").await,
        site.node("rig2").await,
        site.node("operator").await,
        site.node("viewer").await,
    );
    let mut goal1 = listen(&rig1, "flatland/rig/rig1/goal").await;
    let mut goal2 = listen(&rig2, "flatland/rig/rig2/goal").await;
    // The operator sets rig1's goal; a viewer may not.
    operator_not_viewer_sets_rig1s_goal(&operator, &viewer, &mut goal1).await;
    // The operator is not rig2's: its goal for rig2 never arrives, while
    // a planner-side message on a key rig2 may hear shows rig2 listening.
    operator
        .put("flatland/rig/rig2/goal", b"op-rig2".to_vec())
        .await
        .unwrap();
    let mut plan2 = listen(&rig2, "flatland/rig/rig2/plan").await;
    put_until_seen(
        &site.planner,
        "flatland/rig/rig2/plan",
        b"p",
        &mut plan2,
        b"-",
    )
    .await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(
        goal2.try_recv().is_err(),
        "rig2 took a goal from rig1's operator"
    );
    // A bridge publishes only its own estimates: rig1 posing as rig2 is
    // dropped, its own estimate reaches the planners' side.
    let mut estimates = listen(&site.planner, "flatland/rig/*/estimate").await;
    rig1.put("flatland/rig/rig2/estimate", b"posing".to_vec())
        .await
        .unwrap();
    put_until_seen(
        &rig1,
        "flatland/rig/rig1/estimate",
        b"own",
        &mut estimates,
        b"posing",
    )
    .await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    while let Ok(got) = estimates.try_recv() {
        assert_ne!(got, b"posing", "rig1 published as rig2");
    }
    // Watching rig1 is not speaking for it: an estimate or status from the
    // viewer or the operator (a false disk for the planners to plan from)
    // never arrives, while rig1's own, sent after, does.
    // (Planners do not hear statuses: each watcher listens for the other,
    // on a fresh subscription, since a node hears its own puts locally.)
    for (node, watcher) in [(&viewer, &operator), (&operator, &viewer)] {
        node.put("flatland/rig/rig1/estimate", b"forged".to_vec())
            .await
            .unwrap();
        rig1.put("flatland/rig/rig1/estimate", b"own-2".to_vec())
            .await
            .unwrap();
        expect_only(&mut estimates, b"own-2", b"forged").await;
        let mut status = listen(watcher, "flatland/rig/rig1/status").await;
        put_until_seen(
            &rig1,
            "flatland/rig/rig1/status",
            b"ready",
            &mut status,
            b"forged",
        )
        .await;
        node.put("flatland/rig/rig1/status", b"forged".to_vec())
            .await
            .unwrap();
        rig1.put("flatland/rig/rig1/status", b"own".to_vec())
            .await
            .unwrap();
        expect_only(&mut status, b"own", b"forged").await;
    }
    site.close(vec![rig1, rig2, operator, viewer]).await;
}

/// deploy/two-sites as shipped: router-a (rig1) dials router-b (planner-b,
/// the operator and a viewer). Plans, goals and estimates cross between
/// the sites where allowed, and each router keeps its own nodes' rules.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_sites_carry_what_is_allowed_and_nothing_else() {
    #[derive(serde::Deserialize)]
    struct ServiceFile {
        server: flatland_server::ServerConfig,
    }
    let pki = Pki::new("sites");
    let (pa, pb) = (free_udp_port(), free_udp_port());
    let router_b = open(router_config(&pki, LAYOUT3, "router-b", pb, None))
        .await
        .unwrap();
    let router_a = open(router_config(&pki, LAYOUT3, "router-a", pa, Some(pb)))
        .await
        .unwrap();
    let node = |name: &'static str, port: u16| {
        let c = node_config(
            &pki,
            port,
            &Node {
                layout: LAYOUT3,
                ..Node::proper(name)
            },
        );
        async move { open(c).await.unwrap_or_else(|e| panic!("{name}: {e}")) }
    };
    let planner_b = node("planner-b", pb).await;
    let text = std::fs::read_to_string(deploy(LAYOUT3, "planner-b.toml")).unwrap();
    let mut cfg = toml::from_str::<ServiceFile>(&text).unwrap().server;
    assert!(!cfg.rig.enabled, "planner-b must not run rig loops");
    cfg.workers = 1;
    let (stop, served) = serve(&planner_b, cfg);
    let (rig1, operator, viewer) = (
        node("rig1", pa).await,
        node("operator", pb).await,
        node("viewer", pb).await,
    );

    // The operator at site B plans (planner-b answers).
    let plan = Planner::connect(operator.clone(), ClientConfig::default())
        .plan(&request(), Duration::from_secs(5))
        .await;
    assert!(plan.is_ok(), "{plan:?}");
    // Its goal for rig1 crosses to site A; a viewer's does not.
    let mut goal1 = listen(&rig1, "flatland/rig/rig1/goal").await;
    operator_not_viewer_sets_rig1s_goal(&operator, &viewer, &mut goal1).await;
    // rig1's estimates reach the planner at site B; planner-b's plans for
    // rig1 reach it at site A; the operator's forged plan does not.
    let mut estimates = listen(&planner_b, "flatland/rig/*/estimate").await;
    put_until_seen(
        &rig1,
        "flatland/rig/rig1/estimate",
        b"est",
        &mut estimates,
        b"-",
    )
    .await;
    let mut plans = listen(&rig1, "flatland/rig/rig1/plan").await;
    put_until_seen(
        &planner_b,
        "flatland/rig/rig1/plan",
        b"plan-1",
        &mut plans,
        b"-",
    )
    .await;
    operator
        .put("flatland/rig/rig1/plan", b"forged".to_vec())
        .await
        .unwrap();
    planner_b
        .put("flatland/rig/rig1/plan", b"plan-2".to_vec())
        .await
        .unwrap();
    expect_only(&mut plans, b"plan-2", b"forged").await;
    // The viewer at site B watches rig1 as `flatland view --rig rig1` does:
    // its presence token and its plans cross; the viewer may not declare
    // rig1's token itself.
    let _token = rig1
        .liveliness()
        .declare_token("flatland/rig/rig1/alive")
        .await
        .unwrap();
    let _fake = viewer
        .liveliness()
        .declare_token("flatland/rig/rig2/alive")
        .await
        .unwrap();
    // Tokens up, as another node at site B sees them (a node sees its own
    // locally): rig1's, and not the one the viewer declared for rig2.
    let tokens = |s: Session| async move {
        let replies = s.liveliness().get("flatland/rig/*/alive").await.unwrap();
        let mut keys = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                keys.push(s.key_expr().to_string());
            }
        }
        keys
    };
    let end = Instant::now() + Duration::from_secs(5);
    let (mut at_viewer, mut at_operator);
    loop {
        at_viewer = tokens(viewer.clone()).await;
        at_operator = tokens(operator.clone()).await;
        let rig1_up = |k: &Vec<String>| k.iter().any(|k| k == "flatland/rig/rig1/alive");
        if (rig1_up(&at_viewer) && rig1_up(&at_operator)) || Instant::now() > end {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        at_viewer.contains(&"flatland/rig/rig1/alive".to_string()),
        "{at_viewer:?}"
    );
    assert_eq!(
        at_operator,
        ["flatland/rig/rig1/alive"],
        "a viewer declared a rig's token"
    );
    let mut viewer_plans = listen(&viewer, "flatland/rig/rig1/plan").await;
    put_until_seen(
        &planner_b,
        "flatland/rig/rig1/plan",
        b"plan-3",
        &mut viewer_plans,
        b"-",
    )
    .await;
    // rig1 may not query the planner, across sites too, and is told so.
    let r = Planner::connect(rig1.clone(), ClientConfig::default())
        .plan(&request(), Duration::from_secs(5))
        .await;
    assert!(matches!(r, Err(ClientError::Denied(_))), "{r:?}");

    let _ = stop.send(());
    tokio::time::timeout(Duration::from_secs(10), served)
        .await
        .unwrap()
        .unwrap();
    for s in [rig1, operator, viewer, planner_b, router_a, router_b] {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}

/// The whole loop through layout 2's router as shipped: the planner as a
/// client (its rules), the real bridge on a simulated rig as rig1 (its
/// declared publishers send only to subscribers the router lets it see),
/// the goal from the operator. The disk must be batted under plans.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_rig_juggles_through_the_secure_router() {
    use flatland_bridge::BridgeConfig;
    use flatland_sim::{SimConfig, SimRig};
    use prost::Message;

    let site = Site::start("juggle").await;
    let (rig1, operator) = (site.node("rig1").await, site.node("operator").await);
    let sim = SimRig::new(SimConfig {
        seed: 11,
        ..SimConfig::default()
    })
    .unwrap();
    let log = sim.log();
    let cfg = BridgeConfig {
        rig: "rig1".into(),
        ..BridgeConfig::default()
    };
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let s = rig1.clone();
    let bridge = tokio::spawn(async move {
        flatland_bridge::run(s, cfg, sim, async {
            let _ = rx.await;
        })
        .await
        .unwrap()
    });
    let goal = pb::RigGoal {
        sequence: 1,
        mode: pb::RigMode::Juggle as i32,
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        ..Default::default()
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    operator
        .put("flatland/rig/rig1/goal", goal.encode_to_vec())
        .await
        .unwrap();
    let t0 = Instant::now();
    let l = loop {
        let l = log.lock().unwrap().clone();
        if l.impacts.len() >= 4 || l.lost_at.is_some() || t0.elapsed() > Duration::from_secs(30) {
            break l;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let _ = stop.send(());
    let report = tokio::time::timeout(Duration::from_secs(10), bridge)
        .await
        .unwrap()
        .unwrap();
    eprintln!(
        "through the secure router: {} bats, {} plans applied, estimate -> plan arrival {:?}",
        l.impacts.len(),
        report.plans_applied,
        report.estimate_to_plan_arrival_us
    );
    assert!(l.lost_at.is_none(), "{:?}", l.lost_why);
    assert!(l.impacts.len() >= 4, "{} bats", l.impacts.len());
    assert!(report.plans_applied > 10, "{report:?}");
    site.close(vec![rig1, operator]).await;
}

/// Two rigs rally through layout 2's router as shipped: rig1 and rig2 on
/// sessions of their own, each allowed to publish only its own estimates
/// and status (the posing test above), the planner's per-rig loops seeing
/// both. rig1's goal comes from the operator; rig2 has no operator in this
/// layout, so its goal is put on the rig PC, from its own session.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_rigs_rally_through_the_secure_router() {
    use flatland_scenarios::rally::{RallyScenario, rally};

    let site = Site::start("rally").await;
    let (rig1, rig2, operator) = (
        site.node("rig1").await,
        site.node("rig2").await,
        site.node("operator").await,
    );
    let sc = RallyScenario {
        passes: 4,
        seed: 12,
        rigs: ["rig1".into(), "rig2".into()],
        max_time: 40.0,
        ..RallyScenario::default()
    };
    let r = tokio::time::timeout(
        Duration::from_secs(60),
        rally(
            [rig1.clone(), rig2.clone()],
            [operator.clone(), rig2.clone()],
            &sc,
            |_| {},
        ),
    )
    .await
    .expect("the rally hung")
    .unwrap();
    eprintln!(
        "through the secure router: {} passes, drops {}, apex errors {:?} cm",
        r.passes.len(),
        r.drops,
        r.apex_errors_cm
    );
    assert_eq!(r.drops, 0, "{:?}", r.lost);
    assert_eq!(r.passes.len(), 4);
    assert!(r.apex_errors_cm.iter().all(|e| *e < 3.0));
    site.close(vec![rig1, rig2, operator]).await;
}

/// A live view on a node's session, with its page's socket.
struct LiveView {
    page: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<flatland_view::ViewStats, flatland_view::ViewError>>,
}

impl LiveView {
    /// `flatland view --control --rig rig1` as `node` would run it.
    async fn start(session: &Session) -> Self {
        let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
        let (stop, rx) = tokio::sync::oneshot::channel::<()>();
        let cfg = flatland_view::ViewConfig {
            http: "127.0.0.1:0".parse().unwrap(),
            rigs: vec!["rig1".into()],
            control: true,
            ..Default::default()
        };
        let task = tokio::spawn(flatland_view::run(
            session.clone(),
            cfg,
            None,
            Some(bound_tx),
            async {
                let _ = rx.await;
            },
        ));
        let addr = tokio::time::timeout(Duration::from_secs(10), bound_rx)
            .await
            .unwrap()
            .unwrap();
        let (page, _) = tokio::time::timeout(
            Duration::from_secs(10),
            tokio_tungstenite::connect_async(format!("ws://{addr}/ws")),
        )
        .await
        .unwrap()
        .unwrap();
        Self { page, stop, task }
    }

    /// The first frame (or reply) `want` accepts, within 10 s.
    async fn until(
        &mut self,
        what: &str,
        want: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        use futures_util::StreamExt;
        tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                if let Some(Ok(tokio_tungstenite::tungstenite::Message::Text(t))) =
                    self.page.next().await
                {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if want(&v) {
                        return v;
                    }
                }
            }
        })
        .await
        .unwrap_or_else(|_| panic!("{what}: not within 10 s"))
    }

    async fn send(&mut self, text: &str) {
        use futures_util::SinkExt;
        tokio::time::timeout(
            Duration::from_secs(5),
            self.page
                .send(tokio_tungstenite::tungstenite::Message::text(
                    text.to_string(),
                )),
        )
        .await
        .unwrap()
        .unwrap();
    }

    async fn stop(self) {
        drop(self.page);
        let _ = self.stop.send(());
        let _ = tokio::time::timeout(Duration::from_secs(10), self.task).await;
    }
}

fn rig1(frame: &serde_json::Value) -> Option<&serde_json::Value> {
    frame["rigs"]
        .as_array()?
        .iter()
        .find(|r| r["name"] == "rig1")
}

/// `flatland view` through layout 2's router as shipped: the viewer's and
/// the operator's views both draw rig1 (its token, estimates, status and
/// plans arrive), and both show goal buttons, but the router passes only
/// the operator's goal: the viewer's page reports its goal not taken.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_viewer_watches_rig1_and_only_the_operators_view_sets_its_goal() {
    use flatland_bridge::BridgeConfig;
    use flatland_sim::{SimConfig, SimRig};

    let site = Site::start("view").await;
    let (rig1_node, viewer, operator) = (
        site.node("rig1").await,
        site.node("viewer").await,
        site.node("operator").await,
    );
    let sim = SimRig::new(SimConfig {
        seed: 12,
        ..SimConfig::default()
    })
    .unwrap();
    let cfg = BridgeConfig {
        rig: "rig1".into(),
        ..BridgeConfig::default()
    };
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let s = rig1_node.clone();
    let bridge = tokio::spawn(async move {
        flatland_bridge::run(s, cfg, sim, async {
            let _ = rx.await;
        })
        .await
        .unwrap()
    });
    let mut seen_by_viewer = LiveView::start(&viewer).await;
    let mut seen_by_operator = LiveView::start(&operator).await;
    for v in [&mut seen_by_viewer, &mut seen_by_operator] {
        let f = v
            .until("rig1's token and estimate", |f| {
                rig1(f).is_some_and(|r| r["token"] == true && !r["estimate"].is_null())
            })
            .await;
        assert_eq!(
            f["planners"].as_array().unwrap().len(),
            1,
            "{}",
            f["planners"]
        );
    }
    // The viewer's goal: sent by its view, dropped by the router.
    seen_by_viewer
        .send(r#"{"type":"goal","rig":"rig1","mode":"juggle","goal":[35,35]}"#)
        .await;
    let f = seen_by_viewer
        .until("the viewer's goal reported", |f| {
            rig1(f).is_some_and(|r| r["goal_sent"]["taken"].is_boolean())
        })
        .await;
    assert_eq!(rig1(&f).unwrap()["goal_sent"]["taken"], false);
    // The operator's goal is taken, and rig1 juggles on plans the view draws.
    seen_by_operator
        .send(r#"{"type":"goal","rig":"rig1","mode":"juggle","goal":[35,35]}"#)
        .await;
    let f = seen_by_operator
        .until("the operator's goal taken and a plan drawn", |f| {
            rig1(f).is_some_and(|r| r["goal_sent"]["taken"] == true && !r["plan"].is_null())
        })
        .await;
    assert_eq!(rig1(&f).unwrap()["status"]["mode"], "JUGGLE");
    // The viewer sees the plans too (rig1-plan-watch).
    seen_by_viewer
        .until("a plan in the viewer's view", |f| {
            rig1(f).is_some_and(|r| !r["plan"].is_null())
        })
        .await;
    seen_by_viewer.stop().await;
    seen_by_operator.stop().await;
    let _ = stop.send(());
    let _ = tokio::time::timeout(Duration::from_secs(10), bridge).await;
    site.close(vec![rig1_node, viewer, operator]).await;
}
