//! Recording a Flatland network to MCAP (`flatland record`): every message
//! on the keys asked for, one MCAP channel per key, with the message's
//! protobuf schema (the compiled `flatland.proto`,
//! [`flatland_proto::keys::FILE_DESCRIPTOR_SET`], schema encoding
//! `protobuf`), so that Foxglove, Lichtblick or Python's `mcap` read the
//! file with no help from us.
//!
//! - Log time is the receive time (the recorder's wall clock, ns since the
//!   Unix epoch); publish time is the message's own stamp where it has one
//!   (the sender's clock, s, as ns: the bridge's monotonic clock for a rig),
//!   else the log time.
//! - Chunks are zstd-compressed. The current chunk is closed and flushed to
//!   the file every [`RecordOptions::flush_every`] (1 s), so a recorder that
//!   is killed outright loses at most that much: every complete chunk before
//!   it stays readable. A clean stop writes the summary (statistics, chunk
//!   and message indexes).
//! - The zenoh callbacks only queue the bytes; one thread owns the file, so
//!   a slow disk delays writing but loses nothing (the queue grows).
//! - A key this protocol does not publish on (`keys::message_for_key` says
//!   `None`: a liveliness token, another program's data) is not written and
//!   is counted as skipped; a file with a channel no reader can decode would
//!   help no one.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use flatland_proto::keys::{FILE_DESCRIPTOR_SET, message_for_key, stamp_of};
use serde::Serialize;
use zenoh::Session;

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create {path}: {source}")]
    Create {
        /// The path asked for.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Writing (or reading back) failed: a full disk, a vanished mount, a
    /// file that is not MCAP.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What the MCAP writer said.
        reason: String,
    },
    /// zenoh refused a subscriber.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// One channel's tally.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ChannelCount {
    /// The message type, e.g. `flatland.v1.Estimate`.
    pub schema: String,
    /// Messages written.
    pub messages: u64,
    /// Payload bytes written.
    pub bytes: u64,
}

/// What a recording holds so far.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RecordSummary {
    /// The file.
    pub path: String,
    /// Per key (the MCAP topic).
    pub channels: BTreeMap<String, ChannelCount>,
    /// Messages on keys with no known type, not written.
    pub skipped: u64,
    /// Messages written, all channels.
    pub messages: u64,
    /// Messages in chunks already flushed to the file: what a reader gets
    /// if the recorder is killed now.
    pub flushed_messages: u64,
    /// The file's size once finished, bytes (0 until then).
    pub file_bytes: u64,
}

/// How to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// Key expressions to subscribe to.
    pub keys: Vec<String>,
    /// Close and flush the current chunk this often.
    pub flush_every: Duration,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            keys: vec!["flatland/**".into()],
            flush_every: Duration::from_secs(1),
        }
    }
}

/// The wall clock, ns since the Unix epoch (MCAP's log time).
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

fn seconds_to_ns(s: f64) -> Option<u64> {
    (0.0..1.8e10).contains(&s).then_some((s * 1e9) as u64)
}

/// An error with its causes: mcap's own message ("I/O error from
/// writing...") says less than the OS's beneath it ("No space left on
/// device").
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// An MCAP file being written: one channel per topic, protobuf schemas.
pub struct McapFile {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, (u16, u32)>,
    summary: RecordSummary,
    unflushed: u64,
}

impl std::fmt::Debug for McapFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFile")
            .field("path", &self.path)
            .field("summary", &self.summary)
            .finish_non_exhaustive()
    }
}

impl McapFile {
    /// Create (or truncate) `path`.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.into(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("flatland ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| RecordError::Write {
                path: path.into(),
                reason: chain(&e),
            })?;
        Ok(Self {
            path: path.into(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            summary: RecordSummary {
                path: path.display().to_string(),
                ..RecordSummary::default()
            },
            unflushed: 0,
        })
    }

    fn failed(&self, e: impl std::error::Error) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            reason: chain(&e),
        }
    }

    /// Write one message of type `schema` (fully qualified, from
    /// `schema_data`, a FileDescriptorSet) on `topic`.
    pub fn write(
        &mut self,
        topic: &str,
        schema: &str,
        schema_data: &[u8],
        payload: &[u8],
        log_time: u64,
        publish_time: u64,
    ) -> Result<(), RecordError> {
        let channel = match self.channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let schema_id = match self.schemas.get(schema) {
                    Some(&id) => id,
                    None => {
                        let id = self
                            .writer
                            .add_schema(schema, "protobuf", schema_data)
                            .map_err(|e| self.failed(e))?;
                        self.schemas.insert(schema.into(), id);
                        id
                    }
                };
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "protobuf", &BTreeMap::new())
                    .map_err(|e| self.failed(e))?;
                self.channels.entry(topic.into()).or_insert((id, 0))
            }
        };
        let (channel_id, sequence) = *channel;
        channel.1 = sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                },
                payload,
            )
            .map_err(|e| self.failed(e))?;
        let c = self.summary.channels.entry(topic.into()).or_default();
        if c.schema.is_empty() {
            c.schema = schema.into();
        }
        c.messages += 1;
        c.bytes += payload.len() as u64;
        self.summary.messages += 1;
        self.unflushed += 1;
        Ok(())
    }

    /// Write a message received on zenoh `key` now: its type from the key,
    /// its publish time from its stamp. `Ok(false)`: a key with no known
    /// type, skipped.
    pub fn write_sample(
        &mut self,
        key: &str,
        payload: &[u8],
        log_time: u64,
    ) -> Result<bool, RecordError> {
        let Some(schema) = message_for_key(key) else {
            self.summary.skipped += 1;
            return Ok(false);
        };
        let publish = stamp_of(schema, payload)
            .and_then(seconds_to_ns)
            .unwrap_or(log_time);
        self.write(key, schema, FILE_DESCRIPTOR_SET, payload, log_time, publish)?;
        Ok(true)
    }

    /// Close the current chunk and flush it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|e| self.failed(e))?;
        self.summary.flushed_messages += self.unflushed;
        self.unflushed = 0;
        Ok(())
    }

    /// The tally so far.
    pub fn summary(&self) -> &RecordSummary {
        &self.summary
    }

    /// Write the summary section and close the file.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.writer.finish().map_err(|e| self.failed(e))?;
        self.summary.flushed_messages = self.summary.messages;
        self.summary.file_bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        Ok(self.summary)
    }
}

/// Record `opts.keys` from `session` into `file` (create it first, so that
/// a bad path fails before anything else) until `stop` resolves or writing
/// fails, calling `progress` with the tally after each flush. Returns the
/// final tally once the file is closed.
pub async fn record(
    session: &Session,
    file: McapFile,
    opts: &RecordOptions,
    stop: impl std::future::Future<Output = ()>,
    progress: impl FnMut(&RecordSummary) + Send + 'static,
) -> Result<RecordSummary, RecordError> {
    record_into(session, file, opts, stop, progress)
        .await?
        .finish()
}

/// [`record`], leaving the file open for more channels (a simulation's
/// truth, say) before [`McapFile::finish`].
pub async fn record_into(
    session: &Session,
    file: McapFile,
    opts: &RecordOptions,
    stop: impl std::future::Future<Output = ()>,
    progress: impl FnMut(&RecordSummary) + Send + 'static,
) -> Result<McapFile, RecordError> {
    let (tx, rx) = mpsc::channel::<(String, Vec<u8>, u64)>();
    let failed: Arc<Mutex<Option<String>>> = Arc::default();
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let flush_every = opts.flush_every.max(Duration::from_millis(10));
    let writer_failed = Arc::clone(&failed);
    std::thread::Builder::new()
        .name("flatland-record".into())
        .spawn(move || {
            let r = write_loop(file, &rx, flush_every, progress);
            if let Err(e) = &r {
                if let Ok(mut f) = writer_failed.lock() {
                    *f = Some(e.to_string());
                }
            }
            let _ = done_tx.send(r);
        })
        .map_err(|e| RecordError::Zenoh(format!("cannot start the writer: {e}")))?;
    let mut subscribers = Vec::new();
    for key in &opts.keys {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(key.as_str())
            .callback(move |sample| {
                let payload = sample.payload().to_bytes().into_owned();
                let _ = tx.send((sample.key_expr().as_str().to_owned(), payload, now_ns()));
            })
            .await
            .map_err(|e| RecordError::Zenoh(format!("subscribing to {key}: {e}")))?;
        subscribers.push(sub);
    }
    drop(tx);
    // Until asked to stop, or until the writer gives up.
    let watch = async {
        loop {
            tokio::time::sleep(Duration::from_millis(50)).await;
            if failed.lock().map_or(true, |f| f.is_some()) {
                return;
            }
        }
    };
    tokio::select! {
        () = stop => {}
        () = watch => {}
    }
    // Undeclaring drops the callbacks and their senders: the writer drains
    // what is queued, then finishes the file.
    for s in subscribers {
        let _ = s.undeclare().await;
    }
    done_rx
        .await
        .map_err(|_| RecordError::Zenoh("the writer thread died".into()))?
}

fn write_loop(
    mut file: McapFile,
    rx: &mpsc::Receiver<(String, Vec<u8>, u64)>,
    flush_every: Duration,
    mut progress: impl FnMut(&RecordSummary),
) -> Result<McapFile, RecordError> {
    let mut last_flush = Instant::now();
    loop {
        match rx.recv_timeout(flush_every / 4) {
            Ok((key, payload, at)) => {
                file.write_sample(&key, &payload, at)?;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_flush.elapsed() >= flush_every {
            file.flush()?;
            last_flush = Instant::now();
            progress(file.summary());
        }
    }
    file.flush()?;
    Ok(file)
}

/// One message read back from a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The channel's topic (the zenoh key).
    pub topic: String,
    /// The message type.
    pub schema: String,
    /// Receive time, ns since the Unix epoch.
    pub log_time: u64,
    /// The sender's stamp, ns, or the log time.
    pub publish_time: u64,
    /// The serialised message.
    pub data: Vec<u8>,
}

/// Every message of an MCAP file, in file order (for `flatland plot`).
pub fn read(path: &Path) -> Result<Vec<Recorded>, RecordError> {
    let failed = |reason: String| RecordError::Write {
        path: path.into(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| failed(e.to_string()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| failed(e.to_string()))? {
        let m = m.map_err(|e| failed(e.to_string()))?;
        out.push(Recorded {
            topic: m.channel.topic.clone(),
            schema: m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.into_owned(),
        });
    }
    Ok(out)
}

/// Publish recorded messages again on their topics, with their recorded
/// spacing (log times) divided by `rate`, from the start again while
/// `repeat`, until done or `stop`. Only channels on a protocol key are
/// published (not a simulation's truth), and of those only the ones that
/// `keys` (key expressions) select, when given. Returns the messages
/// published.
///
/// Estimates go out without the recorded rig's incumbent planner
/// (`planner_id`, `planner_silent` cleared): that planner is not on this
/// network, and planners leave a rig to a working incumbent, so a
/// recording's estimates would otherwise be planned by nobody.
pub async fn replay(
    session: &Session,
    msgs: &[Recorded],
    rate: f64,
    repeat: bool,
    keys: &[String],
    stop: impl std::future::Future<Output = ()>,
) -> Result<u64, RecordError> {
    use zenoh::key_expr::KeyExpr;
    let bad = |e: String| RecordError::Zenoh(e);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(bad(format!("rate {rate} must be > 0")));
    }
    let selectors = keys
        .iter()
        .map(|k| KeyExpr::try_from(k.clone()).map_err(|e| bad(format!("key {k}: {e}"))))
        .collect::<Result<Vec<_>, _>>()?;
    let chosen: Vec<&Recorded> = msgs
        .iter()
        .filter(|m| message_for_key(&m.topic).is_some())
        .filter(|m| {
            selectors.is_empty()
                || KeyExpr::try_from(m.topic.as_str())
                    .is_ok_and(|t| selectors.iter().any(|s| s.intersects(&t)))
        })
        .collect();
    let Some(first) = chosen.iter().map(|m| m.log_time).min() else {
        return Ok(0);
    };
    let payloads: Vec<Vec<u8>> = chosen
        .iter()
        .map(|m| {
            if message_for_key(&m.topic) != Some("flatland.v1.Estimate") {
                return m.data.clone();
            }
            flatland_proto::decode::<flatland_proto::Estimate>(&m.data).map_or_else(
                |_| m.data.clone(),
                |mut e| {
                    e.planner_id.clear();
                    e.planner_silent = false;
                    prost::Message::encode_to_vec(&e)
                },
            )
        })
        .collect();
    let mut sent = 0u64;
    let run = async {
        loop {
            let start = tokio::time::Instant::now();
            for (m, data) in chosen.iter().zip(&payloads) {
                let after = (m.log_time.saturating_sub(first)) as f64 * 1e-9 / rate;
                tokio::time::sleep_until(start + Duration::from_secs_f64(after)).await;
                session
                    .put(m.topic.as_str(), data.clone())
                    .await
                    .map_err(|e| bad(format!("put {}: {e}", m.topic)))?;
                sent += 1;
            }
            if !repeat {
                return Ok::<(), RecordError>(());
            }
        }
    };
    tokio::select! {
        r = run => r?,
        () = stop => {}
    }
    Ok(sent)
}

/// True when `bytes` open an MCAP file.
pub fn is_mcap(bytes: &[u8]) -> bool {
    bytes.starts_with(b"\x89MCAP")
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatland_proto::Estimate;
    use prost::Message;

    #[test]
    fn a_file_counts_what_it_writes_and_skips_unknown_keys() {
        let dir = std::env::temp_dir().join(format!("flatland-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("unit.mcap");
        let mut f = McapFile::create(&path).unwrap();
        let e = Estimate {
            sequence: 1,
            stamp: 2.5,
            ..Estimate::default()
        }
        .encode_to_vec();
        assert!(f.write_sample("flatland/rig/sim/estimate", &e, 10).unwrap());
        assert!(f.write_sample("flatland/rig/sim/estimate", &e, 11).unwrap());
        assert!(!f.write_sample("flatland/planner/alive/x", &[], 12).unwrap());
        f.flush().unwrap();
        let s = f.finish().unwrap();
        assert_eq!(s.messages, 2);
        assert_eq!(s.skipped, 1);
        assert_eq!(s.flushed_messages, 2);
        let c = &s.channels["flatland/rig/sim/estimate"];
        assert_eq!((c.schema.as_str(), c.messages), ("flatland.v1.Estimate", 2));
        assert!(s.file_bytes > 0);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89MCAP0\r\n", "MCAP magic");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_unwritable_path_is_a_typed_error() {
        let e = McapFile::create(Path::new("/nonexistent-dir/x.mcap")).unwrap_err();
        assert!(matches!(e, RecordError::Create { .. }), "{e}");
    }
}
