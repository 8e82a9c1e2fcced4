//! The page, its script, `/stats`, and the socket (`/ws`): frames out,
//! commands in.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use futures_util::{SinkExt, StreamExt};
use prost::Message as _;
use serde::Deserialize;
use tokio::sync::watch;

use crate::Shared;

/// The page and its script, compiled in: the view needs no outside
/// network.
const INDEX: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/view.js");

/// Largest message a page may send, bytes: commands are a few dozen.
pub(crate) const MAX_COMMAND_BYTES: usize = 4096;

/// Serve until `shutdown`; open sockets are closed then too.
pub(crate) async fn serve(
    listener: tokio::net::TcpListener,
    shared: Arc<Shared>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), String> {
    let (closing_tx, closing_rx) = watch::channel(false);
    let app = Router::new()
        .route("/", get(index))
        .route("/view.js", get(script))
        .route("/stats", get(stats))
        .route("/ws", get(socket))
        .with_state(App {
            shared,
            closing: closing_rx,
        });
    axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            shutdown.await;
            let _ = closing_tx.send(true);
        })
        .await
        .map_err(|e| e.to_string())
}

#[derive(Clone)]
struct App {
    shared: Arc<Shared>,
    closing: watch::Receiver<bool>,
}

async fn index() -> Html<&'static str> {
    Html(INDEX)
}

async fn script() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/javascript; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        SCRIPT,
    )
}

async fn stats(State(app): State<App>) -> Response {
    match serde_json::to_string(&app.shared.stats()) {
        Ok(t) => ([(header::CONTENT_TYPE, "application/json")], t).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// A browser always names the page that opens a socket (`Origin`); one
/// from another site (a page on the internet reaching for a view on
/// localhost) is refused, so no other page can set a rig's goal. Clients
/// that are not browsers send none.
fn same_origin(headers: &HeaderMap) -> bool {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return true;
    };
    let (Ok(origin), Some(Ok(host))) = (
        origin.to_str(),
        headers.get(header::HOST).map(|h| h.to_str()),
    ) else {
        return false;
    };
    origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
        .is_some_and(|o| o == host)
}

async fn socket(State(app): State<App>, headers: HeaderMap, ws: WebSocketUpgrade) -> Response {
    let shared = &app.shared;
    if !same_origin(&headers) {
        shared.lock_scene().command_refused(
            "a socket from another site's page was refused".into(),
            Instant::now(),
        );
        return (
            StatusCode::FORBIDDEN,
            "the view's socket is for its own page",
        )
            .into_response();
    }
    // Take a place or refuse: the count is checked and raised at once.
    let max = shared.cfg.max_clients;
    let took = shared
        .clients
        .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
            (n < max).then_some(n + 1)
        });
    if took.is_err() {
        shared.lock_scene().dropped_mut().connections_refused += 1;
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("the view serves at most {max} pages at once"),
        )
            .into_response();
    }
    let guard = Place(Arc::clone(shared));
    shared.lock_stats().connections += 1;
    let closing = app.closing.clone();
    ws.max_message_size(MAX_COMMAND_BYTES)
        .max_frame_size(MAX_COMMAND_BYTES)
        .on_upgrade(move |s| page(s, guard, closing))
}

/// A page's place among [`crate::ViewConfig::max_clients`]; given back on
/// drop, however the page ends.
struct Place(Arc<Shared>);

impl Drop for Place {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A command from the page.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum Command {
    /// Set a rig's goal, in the table's frame.
    Goal {
        rig: String,
        mode: String,
        #[serde(default)]
        goal: Vec<f64>,
    },
    /// The demo's planner: run it or stop it.
    Planner { run: bool },
    /// The page's own frame rate.
    Fps { fps: f64 },
}

/// One page's socket: the newest frame whenever there is one, replies to
/// its commands, until it closes, stops reading, or the view stops.
async fn page(socket: WebSocket, place: Place, mut closing: watch::Receiver<bool>) {
    let shared = Arc::clone(&place.0);
    let (mut sink, mut stream) = socket.split();
    let (reply_tx, mut reply_rx) = tokio::sync::mpsc::channel::<String>(8);
    let mut frames = shared.frames.clone();
    frames.mark_changed();
    let timeout = shared.cfg.send_timeout;
    let writer_shared = Arc::clone(&shared);
    let mut writer = tokio::spawn(async move {
        let shared = writer_shared;
        let mut last = 0u64;
        loop {
            let msg: Utf8Bytes = tokio::select! {
                changed = frames.changed() => {
                    if changed.is_err() {
                        break;
                    }
                    let (n, text) = frames.borrow_and_update().clone();
                    if n == 0 {
                        continue;
                    }
                    if last > 0 && n > last + 1 {
                        shared.lock_scene().dropped_mut().frames_skipped += n - last - 1;
                    }
                    last = n;
                    text
                }
                reply = reply_rx.recv() => match reply {
                    Some(r) => r.into(),
                    None => break,
                },
            };
            match tokio::time::timeout(timeout, sink.send(Message::Text(msg))).await {
                Ok(Ok(())) => shared.lock_stats().frames_sent += 1,
                Ok(Err(_)) => break,
                Err(_) => {
                    shared.lock_scene().dropped_mut().slow_clients_closed += 1;
                    tracing::warn!("a page took over {timeout:?} to take a frame: closed");
                    break;
                }
            }
        }
        // A close frame, if the socket takes it soon: a stuck one would
        // hold this task (and the page's place) for ever.
        let _ = tokio::time::timeout(Duration::from_millis(100), sink.close()).await;
    });
    let mut window = (Instant::now(), 0u32);
    loop {
        let next = tokio::select! {
            m = stream.next() => m,
            _ = closing.changed() => break,
            _ = &mut writer => return,
        };
        let now = Instant::now();
        let text = match next {
            None | Some(Ok(Message::Close(_))) => break,
            Some(Err(e)) => {
                // Oversized messages and broken frames end the socket.
                let why = format!("a page's socket failed: {e}");
                let oversize = e.to_string().to_lowercase().contains("too long")
                    || e.to_string().to_lowercase().contains("size");
                shared.lock_scene().socket_dropped(why, oversize, now);
                break;
            }
            Some(Ok(Message::Text(t))) => t,
            Some(Ok(Message::Binary(b))) => {
                shared.lock_scene().socket_dropped(
                    format!("a binary message of {} bytes from a page", b.len()),
                    false,
                    now,
                );
                let _ = reply_tx.try_send(error_reply("binary messages are not commands"));
                continue;
            }
            Some(Ok(_)) => continue,
        };
        // At most max_commands_per_s a second.
        if now.duration_since(window.0) >= Duration::from_secs(1) {
            window = (now, 0);
        }
        window.1 += 1;
        if window.1 > shared.cfg.max_commands_per_s {
            shared
                .lock_scene()
                .command_refused("a page sent commands too fast".into(), now);
            let _ = reply_tx.try_send(error_reply("too many commands: at most 20 a second"));
            continue;
        }
        let reply = match serde_json::from_str::<Command>(&text) {
            Err(e) => {
                let why = format!("not a command ({e})");
                shared
                    .lock_scene()
                    .socket_dropped(format!("a page sent {why}"), false, now);
                error_reply(&why)
            }
            Ok(c) => match command(&shared, c).await {
                Ok(Some(ok)) => ok,
                Ok(None) => continue,
                Err(why) => {
                    shared.lock_scene().command_refused(why.clone(), now);
                    error_reply(&why)
                }
            },
        };
        let _ = reply_tx.try_send(reply);
    }
    writer.abort();
}

fn error_reply(why: &str) -> String {
    serde_json::json!({ "type": "error", "message": why }).to_string()
}

/// Carry out a command; the reply for the page, if any.
async fn command(shared: &Shared, c: Command) -> Result<Option<String>, String> {
    match c {
        Command::Fps { fps } => {
            if fps.is_finite() && (0.0..=1000.0).contains(&fps) {
                let mut st = shared.lock_stats();
                st.page_fps.insert(0, (fps * 10.0).round() / 10.0);
                st.page_fps.truncate(16);
            }
            Ok(None)
        }
        Command::Planner { run } => {
            let Some(switch) = &shared.planner_switch else {
                return Err("this view has no planner switch (only --demo has)".into());
            };
            switch.send_replace(run);
            Ok(Some(
                serde_json::json!({ "type": "ok", "message": format!("planner {}", if run { "started" } else { "stopped" }) })
                    .to_string(),
            ))
        }
        Command::Goal { rig, mode, goal } => {
            if !shared.cfg.control {
                return Err("this view is read-only (start it with --control)".into());
            }
            let pose = shared
                .lock_scene()
                .pose_of(&rig)
                .ok_or_else(|| format!("no rig {rig:?} in the view"))?;
            // The page gives the goal on the table; the rig wants it in
            // its batter's frame.
            let numbers: Vec<f64> = match goal.len() {
                0 => Vec::new(),
                2 => {
                    let (x, y) = pose.point_to_batter((goal[0], goal[1]));
                    vec![x, y]
                }
                6 => pose
                    .to_batter(&flatland_core::DiskState::from_array([
                        goal[0], goal[1], goal[2], goal[3], goal[4], goal[5],
                    ]))
                    .to_array()
                    .to_vec(),
                n => return Err(format!("a goal has 0, 2 or 6 numbers, got {n}")),
            };
            let sequence = shared.goal_sequence.fetch_add(1, Ordering::Relaxed) + 1;
            let msg = flatland_proto::rig::goal_from_numbers(&mode, &numbers, &[], sequence)
                .map_err(|e| format!("goal for {rig:?}: {}", e.message))?;
            let key = format!("{}/rig/{rig}/goal", shared.cfg.prefix);
            shared
                .session
                .put(&key, msg.encode_to_vec())
                .await
                .map_err(|e| format!("put {key}: {e}"))?;
            shared
                .lock_scene()
                .goal_sent(&rig, sequence, &mode.to_uppercase(), Instant::now());
            Ok(Some(
                serde_json::json!({ "type": "ok", "message": format!("{mode} sent to {rig} (goal {sequence})") })
                    .to_string(),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_views_own_page_may_open_a_socket() {
        let mut h = HeaderMap::new();
        assert!(same_origin(&h), "no Origin: not a browser");
        h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        h.insert(header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h));
        h.insert(header::ORIGIN, "https://evil.example".parse().unwrap());
        assert!(!same_origin(&h));
        h.insert(header::ORIGIN, "null".parse().unwrap());
        assert!(!same_origin(&h));
    }

    #[test]
    fn commands_parse_and_garbage_does_not() {
        let c: Command =
            serde_json::from_str(r#"{"type":"goal","rig":"sim","mode":"juggle","goal":[35,35]}"#)
                .unwrap();
        assert!(matches!(c, Command::Goal { ref goal, .. } if goal == &[35.0, 35.0]));
        for bad in [
            "",
            "{",
            "[]",
            r#"{"type":"goal"}"#,
            r#"{"type":"goal","rig":"sim","mode":"juggle","goal":[1e999,1]}"#,
            r#"{"type":"launch"}"#,
            r#"{"type":"planner","run":"yes"}"#,
            r#"{"type":"fps","fps":60,"extra":1}"#,
        ] {
            assert!(serde_json::from_str::<Command>(bad).is_err(), "{bad}");
        }
    }
}
