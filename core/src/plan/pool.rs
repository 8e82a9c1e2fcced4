//! Helper threads that run a cold search's starts alongside the caller's,
//! with the same answer as one thread.
//!
//! A cold plan is a multi-start: Levenberg–Marquardt from each of the best
//! seeds in turn, stopping at the first that is exact (see
//! `search::multi_start`). The starts are independent, so the caller and a
//! pool's helpers take them in index order from one counter, and each
//! result is kept in its seed's slot. The answer is then decided by
//! replaying the one-thread rule over the slots in index order: the plan is
//! the one the single thread would return, bit for bit, whatever the
//! threads' timing, and so are its evaluations and infeasibility counts
//! (those of the starts the rule used; the starts run past the deciding one
//! are discarded uncounted). Only a wall-clock `stop` (a deadline) can
//! make the answer depend on timing, as it does with one thread.
//!
//! The threads are made once and wait for work, because a thread's start
//! and join cost about 65 µs here (median of 2,000, against 3.5 µs to wake
//! a waiting one), more than a one-bat cold plan takes. They are made by
//! the thread that calls [`Pool::new`] and so inherit its scheduling
//! priority on Linux (the server's query workers lower theirs first). A
//! pool may be shared: a plan whose helpers are busy runs its starts on the
//! caller's thread, and a helper that comes late finds nothing left.
//!
//! This is the only place the planner uses threads; it allocates once per
//! plan (the shared board), never in the optimiser's loops.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A unit of work for a helper.
pub(crate) type Job = Box<dyn FnOnce() + Send + 'static>;

/// Helper threads for the planner's cold starts; [`Pool::sequential`] has
/// none. Dropping a pool ends its threads once their work is done.
#[derive(Debug)]
pub struct Pool {
    jobs: Option<Sender<Job>>,
    handles: Vec<JoinHandle<()>>,
}

impl Pool {
    /// No helpers: every start runs on the caller's thread.
    pub const fn sequential() -> Self {
        Self {
            jobs: None,
            handles: Vec::new(),
        }
    }

    /// `helpers` threads besides the caller's (0: [`Pool::sequential`]).
    pub fn new(helpers: usize) -> std::io::Result<Self> {
        if helpers == 0 {
            return Ok(Self::sequential());
        }
        let (tx, rx) = channel::<Job>();
        let rx = Arc::new(Mutex::new(rx));
        let mut handles = Vec::with_capacity(helpers);
        for i in 0..helpers {
            let rx = Arc::clone(&rx);
            handles.push(
                std::thread::Builder::new()
                    .name(format!("flatland-help-{i}"))
                    .spawn(move || helper(&rx))?,
            );
        }
        Ok(Self {
            jobs: Some(tx),
            handles,
        })
    }

    /// One helper per core besides the caller's (none on one core, or
    /// where the number of cores is unknown).
    pub fn per_core() -> std::io::Result<Self> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(cores - 1)
    }

    /// How many helper threads the pool has.
    pub fn helpers(&self) -> usize {
        self.handles.len()
    }

    /// `f(0)`, ..., `f(n - 1)` on the caller's thread and the helpers at
    /// once, each index run once, the results by index. Indices are taken
    /// in order as threads come free, so the work balances itself; where no
    /// helper is free, the caller runs them all. A panic in `f` is the
    /// caller's.
    pub(crate) fn map<R: Send + 'static>(
        &self,
        n: usize,
        f: impl Fn(usize) -> R + Send + Sync + 'static,
    ) -> Vec<R> {
        struct Board<R> {
            next: usize,
            done: Vec<Option<std::thread::Result<R>>>,
            left: usize,
        }
        struct Shared<R, F> {
            board: Mutex<Board<R>>,
            changed: Condvar,
            /// Moved (under the lock) when the last index is done.
            version: AtomicU64,
            f: F,
        }
        impl<R, F: Fn(usize) -> R> Shared<R, F> {
            fn work(&self) {
                loop {
                    let i = {
                        let mut b = relock(&self.board);
                        if b.next >= b.done.len() {
                            return;
                        }
                        b.next += 1;
                        b.next - 1
                    };
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (self.f)(i)));
                    let mut b = relock(&self.board);
                    b.done[i] = Some(r);
                    b.left -= 1;
                    if b.left == 0 {
                        self.version.fetch_add(1, Ordering::Release);
                        self.changed.notify_all();
                    }
                }
            }
        }
        let shared = Arc::new(Shared {
            board: Mutex::new(Board {
                next: 0,
                done: (0..n).map(|_| None).collect(),
                left: n,
            }),
            changed: Condvar::new(),
            version: AtomicU64::new(0),
            f,
        });
        let theirs = Arc::clone(&shared);
        self.offer(n.saturating_sub(1), move || theirs.work());
        shared.work();
        let mut b = watch_wait(
            (&shared.board, &shared.changed, &shared.version),
            None,
            |b| b.left == 0,
        );
        b.done
            .iter_mut()
            .map(|r| match r.take() {
                Some(Ok(r)) => r,
                Some(Err(panic)) => std::panic::resume_unwind(panic),
                // `left` counts every slot filled.
                None => unreachable!("every index is run before the wait ends"),
            })
            .collect()
    }

    /// Hand `job` to every helper's queue, `copies` times at most (one per
    /// helper). Returns how many were queued; 0 when the pool has none or
    /// its threads are gone.
    pub(crate) fn offer(&self, copies: usize, job: impl Fn() + Send + Sync + 'static) -> usize {
        let Some(tx) = &self.jobs else { return 0 };
        let job = Arc::new(job);
        let mut sent = 0;
        for _ in 0..copies.min(self.handles.len()) {
            let j = Arc::clone(&job);
            if tx.send(Box::new(move || j())).is_err() {
                break;
            }
            sent += 1;
        }
        sent
    }
}

impl Default for Pool {
    fn default() -> Self {
        Self::sequential()
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        // Closing the queue ends each helper after its current job.
        self.jobs = None;
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// Lock a mutex whose every write is one assignment, so that a thread
/// that panicked holding it left its value whole: a poisoned lock is used.
pub(crate) fn relock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// How long a helper that has just finished a job watches for the next one
/// before it sleeps. Waking a sleeping thread on another core took 34 to
/// 110 µs on this machine (a virtual one: the idle core is halted; median
/// of 1,000 wakes after 50 µs to 5 ms of work), against a cold plan's
/// second offer (its starts) coming a few hundred µs after its first (its
/// seeds). Watching keeps the helper awake from one to the next, and
/// across plans that come this close; it costs at most this much of a
/// core after the last plan.
pub const WATCH: Duration = Duration::from_micros(500);

/// Lock `m` and wait until `ready` (given the locked value, which it may
/// change) is true, woken by `changed`, which is notified after `version`
/// is moved under the lock. For up to [`WATCH`] the caller spins on
/// `version` instead of sleeping: it waits here for a helper's last piece
/// of work, often a few µs off, and a sleeping thread took 34 to 110 µs to
/// wake on this machine. With `tick`, `ready` is also asked at least that
/// often (a caller's deadline is polled there).
pub(crate) fn watch_wait<'a, T>(
    (m, changed, version): (&'a Mutex<T>, &Condvar, &AtomicU64),
    tick: Option<Duration>,
    mut ready: impl FnMut(&mut T) -> bool,
) -> MutexGuard<'a, T> {
    let since = Instant::now();
    let mut b = relock(m);
    loop {
        if ready(&mut b) {
            return b;
        }
        let now = Instant::now();
        if now.duration_since(since) <= WATCH {
            // Read under the lock: a change after it moves `version`.
            let seen = version.load(Ordering::Acquire);
            drop(b);
            let until = (since + WATCH).min(now + tick.unwrap_or(WATCH));
            while version.load(Ordering::Acquire) == seen && Instant::now() <= until {
                std::hint::spin_loop();
            }
            b = relock(m);
        } else {
            b = match tick {
                Some(d) => match changed.wait_timeout(b, d) {
                    Ok((g, _)) => g,
                    Err(e) => e.into_inner().0,
                },
                None => changed.wait(b).unwrap_or_else(PoisonError::into_inner),
            };
        }
    }
}

/// How a thread watches for its next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watching {
    /// Spin with the processor's pause hint: the fastest to notice, and
    /// the kindest to a sibling hardware thread that is computing (a
    /// pool's helper beside the plan's own thread). With yields instead, a
    /// cold three-bat whose answer came from its first start took 590 us
    /// with a helper against 522 alone, and 514 with this (criterion,
    /// `benches/plan.rs`).
    Spin,
    /// Yield the core between looks, so that other threads of the process
    /// run at once (a query worker, whose zenoh threads carry the next
    /// query and its answer on the same cores: `flatland bench rtt`'s p99
    /// over the echo's was 1.66 to 1.91 spinning, 0.58 to 1.31 yielding).
    Yield,
}

/// Receive from `rx`, watching for up to `watch` after `since` (so that a
/// message that comes by then is taken at once, with no thread to wake:
/// see [`WATCH`]) before sleeping until one comes. The planner's helpers
/// wait so, and so do the server's query workers, for the same reason: a
/// sleeping worker took tens of µs to wake for each query, more than a
/// warm plan takes.
pub fn recv_watching<T>(
    rx: &Receiver<T>,
    since: Instant,
    watch: Duration,
    how: Watching,
) -> Result<T, std::sync::mpsc::RecvError> {
    while since.elapsed() <= watch {
        match rx.try_recv() {
            Ok(j) => return Ok(j),
            Err(TryRecvError::Empty) => match how {
                Watching::Spin => std::hint::spin_loop(),
                Watching::Yield => std::thread::yield_now(),
            },
            Err(TryRecvError::Disconnected) => return Err(std::sync::mpsc::RecvError),
        }
    }
    rx.recv()
}

fn helper(rx: &Mutex<Receiver<Job>>) {
    // A new helper watches too: a pool is usually made just before a plan.
    let mut last_job = Instant::now();
    loop {
        let job = match rx.lock() {
            Ok(rx) => recv_watching(&rx, last_job, WATCH, Watching::Spin),
            Err(_) => return,
        };
        match job {
            // A job that panics is a bug in the planner; the helper goes on
            // (the start's slot is marked failed as the panic unwinds, so
            // the caller never waits for it: see `search::multi_start_pooled`).
            Ok(job) => {
                let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(job));
                last_job = Instant::now();
            }
            Err(_) => return,
        }
    }
}
