//! A fault-injecting TCP proxy for the zenoh link between two sessions
//! (this machine has no netem): one-way delay and jitter, a bandwidth cap,
//! a stall (bytes held, sockets open) and a cut (every connection closed,
//! new ones closed at once while it lasts), each switched at run time.
//!
//! Each direction of each connection is a reader that stamps every chunk
//! it reads with its delivery time (now + delay + a jitter draw, never
//! before the chunk ahead of it: TCP is a byte stream, so jitter delays
//! but never reorders) and a writer that delivers at that time, holds
//! everything while stalled, and paces to the bandwidth cap. Only
//! 127.0.0.1 is listened on or connected to.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

/// The link's faults now; both directions get the same.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// One-way delay.
    pub delay: Duration,
    /// Each chunk's delay is `delay` plus a uniform draw in
    /// [-jitter, +jitter] (at least zero), never overtaking the one ahead.
    pub jitter: Duration,
    /// Bytes per second each way; `None`: no cap.
    pub bandwidth: Option<u64>,
    /// Bytes held (sockets open) until unstalled.
    pub stalled: bool,
}

/// A running proxy: `127.0.0.1:port` forwards to `127.0.0.1:upstream`.
pub struct Proxy {
    /// The port to connect to.
    pub port: u16,
    faults: Arc<Mutex<Faults>>,
    /// Cut epoch: odd while cut. A change closes every connection.
    cut: watch::Sender<u64>,
    task: tokio::task::JoinHandle<()>,
}

impl Proxy {
    /// Listen on a free loopback port, forwarding to `upstream`.
    pub async fn start(upstream: u16) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let faults: Arc<Mutex<Faults>> = Arc::default();
        let (cut, cut_rx) = watch::channel(0u64);
        let f = Arc::clone(&faults);
        let task = tokio::spawn(async move {
            let mut seed = 0x9e37_79b9_7f4a_7c15u64;
            loop {
                let Ok((down, _)) = listener.accept().await else {
                    return;
                };
                if *cut_rx.borrow() % 2 == 1 {
                    // Cut: closed at once, as a refused connection is.
                    drop(down);
                    continue;
                }
                let Ok(up) = TcpStream::connect(("127.0.0.1", upstream)).await else {
                    continue;
                };
                let _ = down.set_nodelay(true);
                let _ = up.set_nodelay(true);
                let (dr, dw) = down.into_split();
                let (ur, uw) = up.into_split();
                for (r, w) in [
                    (
                        Box::new(dr) as Box<dyn Reader>,
                        Box::new(uw) as Box<dyn Writer>,
                    ),
                    (Box::new(ur), Box::new(dw)),
                ] {
                    seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                    tokio::spawn(pump(r, w, Arc::clone(&f), cut_rx.clone(), seed));
                }
            }
        });
        Self {
            port,
            faults,
            cut,
            task,
        }
    }

    /// Change the faults (delay, jitter, bandwidth, stall) now.
    pub fn set(&self, change: impl FnOnce(&mut Faults)) {
        change(&mut self.faults.lock().unwrap());
    }

    /// Cut the link (close every connection, close new ones at once), or
    /// end the cut.
    pub fn cut(&self, on: bool) {
        self.cut.send_modify(|e| {
            if (*e % 2 == 1) != on {
                *e += 1;
            }
        });
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.task.abort();
        // Closes every connection.
        self.cut.send_modify(|e| *e += 2);
    }
}

trait Reader: tokio::io::AsyncRead + Unpin + Send {}
impl<T: tokio::io::AsyncRead + Unpin + Send> Reader for T {}
trait Writer: tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncWrite + Unpin + Send> Writer for T {}

/// One direction of one connection; returns (closing both halves) on EOF,
/// an error, or a change of the cut epoch.
async fn pump(
    mut r: Box<dyn Reader>,
    mut w: Box<dyn Writer>,
    faults: Arc<Mutex<Faults>>,
    mut cut: watch::Receiver<u64>,
    mut seed: u64,
) {
    // Seen now: only a later change of the epoch ends this connection.
    let epoch = *cut.borrow_and_update();
    let (tx, mut rx) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let f = Arc::clone(&faults);
    let mut cut_r = cut.clone();
    let reader = tokio::spawn(async move {
        let mut buf = vec![0u8; 64 * 1024];
        let mut last = Instant::now();
        loop {
            let n = tokio::select! {
                n = r.read(&mut buf) => match n {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                },
                _ = cut_r.changed() => return,
            };
            let (delay, jitter) = {
                let f = f.lock().unwrap();
                (f.delay, f.jitter)
            };
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let j = jitter.as_secs_f64() * (2.0 * u - 1.0);
            let d = Duration::from_secs_f64((delay.as_secs_f64() + j).max(0.0));
            let due = (Instant::now() + d).max(last);
            last = due;
            if tx.send((due, buf[..n].to_vec())).is_err() {
                return;
            }
        }
    });
    loop {
        let next = tokio::select! {
            m = rx.recv() => m,
            _ = cut.changed() => None,
        };
        let Some((due, bytes)) = next else { break };
        tokio::select! {
            () = tokio::time::sleep_until(due) => {},
            _ = cut.changed() => break,
        }
        // Held while stalled.
        while faults.lock().unwrap().stalled {
            if *cut.borrow() != epoch {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        if *cut.borrow() != epoch {
            break;
        }
        if w.write_all(&bytes).await.is_err() {
            break;
        }
        let cap = faults.lock().unwrap().bandwidth;
        if let Some(bps) = cap.filter(|b| *b > 0) {
            tokio::time::sleep(Duration::from_secs_f64(bytes.len() as f64 / bps as f64)).await;
        }
    }
    reader.abort();
    let _ = w.shutdown().await;
}
