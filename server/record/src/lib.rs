//! MCAP recording of a session: JSON messages on Foxglove-friendly topics with JSON-schema
//! channels, chunked, indexed and zstd-compressed, written by a thread of its own from a
//! bounded queue so the producer never waits on the disk (or, offline, waits instead of
//! dropping). Chunks are closed at least every [`FLUSH_EVERY`] messages and every
//! [`FLUSH_INTERVAL`], so a file cut short by a crash (`kill -9`) stays readable up to its last
//! closed chunk ([`read`]) and loses under a second.

pub mod topics;

use crate::topics::Message;
pub use crate::topics::Topic;
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Messages between forced chunk closes.
pub const FLUSH_EVERY: u64 = 2000;
/// Longest time a written message waits for its chunk to be closed.
pub const FLUSH_INTERVAL: std::time::Duration = std::time::Duration::from_millis(500);

/// `error` with its causes, each once: the MCAP writer's own message does not name the
/// disk's ("I/O error from writing…", not "No space left on device").
pub fn with_causes(error: &dyn std::error::Error) -> String {
    let mut why = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !why.contains(&text) {
            why = format!("{why}: {text}");
        }
        cause = c.source();
    }
    why
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP writer or reader failed.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// The writer thread stopped.
    #[error("the writer thread stopped unexpectedly")]
    WriterGone,
}

struct Item {
    topic: Topic,
    log_time_ns: u64,
    payload: Vec<u8>,
}

/// What a finished recording holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordSummary {
    /// Messages written.
    pub messages: u64,
    /// Messages dropped because the queue was full (real-time producers only).
    pub dropped: u64,
}

/// A file kept in a recording (an MCAP attachment).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// Its name, e.g. `robot.urdf`.
    pub name: String,
    /// Its media type, e.g. `application/xml`.
    pub media_type: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// What a recording says of itself: its time origin, its metadata and the files kept with it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordingInfo {
    /// Unix time of the recording's time 0, ns. Producers give each message's time since
    /// then; the file's log and publish times are this plus it, and [`read`] gives the time
    /// since it again.
    pub start_unix_ns: u64,
    /// The `hydrotwin` metadata record (machine, scenario, seed, session, trainee, model, …);
    /// `software` and `start_unix_ns` are added.
    pub metadata: BTreeMap<String, String>,
    /// The files kept with it (the machine file, its URDF and GLB).
    pub attachments: Vec<Attachment>,
}

impl RecordingInfo {
    /// Starting now, with `metadata` and `attachments`.
    pub fn now(metadata: BTreeMap<String, String>, attachments: Vec<Attachment>) -> Self {
        Self {
            start_unix_ns: unix_now_ns(),
            metadata,
            attachments,
        }
    }
}

/// The name of the metadata record hydrotwin writes.
pub const METADATA_NAME: &str = "hydrotwin";

/// Unix time now, ns (0 before 1970).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The header's library field: hydrotwin and its version.
pub fn library() -> String {
    format!("hydrotwin {}", env!("CARGO_PKG_VERSION"))
}

/// A recording in progress.
pub struct Recorder {
    sender: Option<SyncSender<Item>>,
    writer: Option<JoinHandle<Result<u64, RecordError>>>,
    dropped: Arc<AtomicU64>,
    /// Messages queued for the writer so far, and their payloads' bytes.
    queued: AtomicU64,
    queued_bytes: AtomicU64,
    /// Why the writer stopped, once it has failed (a full disk, a file gone).
    failure: Arc<std::sync::OnceLock<String>>,
}

impl Recorder {
    /// Creates `path` — its header naming hydrotwin, `info`'s metadata and attachments
    /// first — and starts the writer with a queue of `capacity` messages.
    pub fn create(path: &Path, capacity: usize, info: &RecordingInfo) -> Result<Self, RecordError> {
        let file = std::fs::File::create(path).map_err(|source| RecordError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mcap_error = |source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        };
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(512 * 1024))
            .profile("")
            .library(library())
            .create(BufWriter::new(file))
            .map_err(mcap_error)?;
        let mut metadata = info.metadata.clone();
        metadata.insert("software".into(), library());
        metadata.insert("start_unix_ns".into(), info.start_unix_ns.to_string());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.into(),
                metadata,
            })
            .map_err(mcap_error)?;
        for a in &info.attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: info.start_unix_ns,
                    create_time: info.start_unix_ns,
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(&a.data),
                })
                .map_err(mcap_error)?;
        }
        let mut channels = BTreeMap::new();
        for topic in Topic::ALL {
            let schema = serde_json::to_vec(&topic.schema()).unwrap_or_default();
            let schema_id = writer
                .add_schema(&topic.schema_name(), "jsonschema", &schema)
                .map_err(mcap_error)?;
            let channel = writer
                .add_channel(schema_id, topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_error)?;
            channels.insert(topic, channel);
        }
        let (sender, receiver) = sync_channel::<Item>(capacity.max(1));
        let path = path.to_owned();
        let failure = Arc::new(std::sync::OnceLock::new());
        let failed = Arc::clone(&failure);
        let start_ns = info.start_unix_ns;
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let written = write_all(&path, writer, &channels, &receiver, start_ns);
                if let Err(e) = &written {
                    let _ = failed.set(with_causes(e));
                }
                written
            })
            .map_err(|source| RecordError::Io {
                path: PathBuf::from("(writer thread)"),
                source,
            })?;
        Ok(Self {
            sender: Some(sender),
            writer: Some(handle),
            dropped: Arc::new(AtomicU64::new(0)),
            queued: AtomicU64::new(0),
            queued_bytes: AtomicU64::new(0),
            failure,
        })
    }

    /// Messages dropped so far (a full queue, or a writer that has stopped).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Messages queued for the writer so far and their payloads' bytes (JSON, before the
    /// MCAP's compression).
    pub fn queued(&self) -> (u64, u64) {
        (
            self.queued.load(Ordering::Relaxed),
            self.queued_bytes.load(Ordering::Relaxed),
        )
    }

    /// Why the recording stopped, if its writer has failed; what was queued after is dropped
    /// and counted.
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    /// Queues a message without waiting; a full queue drops it and counts it. For real-time
    /// loops.
    pub fn try_record(&self, topic: Topic, log_time_ns: u64, message: &Value) -> bool {
        self.try_record_json(
            topic,
            log_time_ns,
            serde_json::to_vec(message).unwrap_or_default(),
        )
    }

    /// [`Recorder::try_record`] for a message already encoded as JSON.
    pub fn try_record_json(&self, topic: Topic, log_time_ns: u64, payload: Vec<u8>) -> bool {
        let Some(sender) = &self.sender else {
            return false;
        };
        let bytes = payload.len() as u64;
        let item = Item {
            topic,
            log_time_ns,
            payload,
        };
        match sender.try_send(item) {
            Ok(()) => {
                self.queued.fetch_add(1, Ordering::Relaxed);
                self.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues a message, waiting while the queue is full: nothing is lost. For offline runs.
    pub fn record<T: serde::Serialize + ?Sized>(
        &self,
        topic: Topic,
        log_time_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        self.record_json(
            topic,
            log_time_ns,
            serde_json::to_vec(message).unwrap_or_default(),
        )
    }

    /// [`Recorder::record`] for a message already encoded as JSON.
    pub fn record_json(
        &self,
        topic: Topic,
        log_time_ns: u64,
        payload: Vec<u8>,
    ) -> Result<(), RecordError> {
        let sender = self.sender.as_ref().ok_or(RecordError::WriterGone)?;
        let bytes = payload.len() as u64;
        let item = Item {
            topic,
            log_time_ns,
            payload,
        };
        sender.send(item).map_err(|_| RecordError::WriterGone)?;
        self.queued.fetch_add(1, Ordering::Relaxed);
        self.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
        Ok(())
    }

    /// [`Recorder::record`] of a topic's message, on its topic.
    pub fn publish<M: Message>(&self, log_time_ns: u64, message: &M) -> Result<(), RecordError> {
        self.record(M::TOPIC, log_time_ns, message)
    }

    /// Closes the queue, waits for the writer and writes the summary and index.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.sender = None;
        let handle = self.writer.take().ok_or(RecordError::WriterGone)?;
        let messages = handle.join().map_err(|_| RecordError::WriterGone)??;
        Ok(RecordSummary {
            messages,
            dropped: self.dropped.load(Ordering::Relaxed),
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.sender = None;
        if let Some(handle) = self.writer.take() {
            let _ = handle.join();
        }
    }
}

fn write_all(
    path: &Path,
    mut writer: mcap::Writer<BufWriter<std::fs::File>>,
    channels: &BTreeMap<Topic, u16>,
    receiver: &Receiver<Item>,
    start_unix_ns: u64,
) -> Result<u64, RecordError> {
    let mcap_error = |source| RecordError::Mcap {
        path: path.to_owned(),
        source,
    };
    let mut count = 0u64;
    let mut unflushed = 0u64;
    let mut last_flush = std::time::Instant::now();
    loop {
        let item = match receiver.recv_timeout(FLUSH_INTERVAL) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) => {
                if unflushed > 0 {
                    writer.flush().map_err(mcap_error)?;
                    (unflushed, last_flush) = (0, std::time::Instant::now());
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let Some(&channel_id) = channels.get(&item.topic) else {
            continue;
        };
        let header = MessageHeader {
            channel_id,
            sequence: count as u32,
            log_time: start_unix_ns.saturating_add(item.log_time_ns),
            publish_time: start_unix_ns.saturating_add(item.log_time_ns),
        };
        writer
            .write_to_known_channel(&header, &item.payload)
            .map_err(mcap_error)?;
        count += 1;
        unflushed += 1;
        if count.is_multiple_of(FLUSH_EVERY) || last_flush.elapsed() >= FLUSH_INTERVAL {
            writer.flush().map_err(mcap_error)?;
            (unflushed, last_flush) = (0, std::time::Instant::now());
        }
    }
    writer.finish().map_err(mcap_error)?;
    Ok(count)
}

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedMessage {
    /// The topic name.
    pub topic: String,
    /// Log time since the recording's start (the file's log time less its metadata's
    /// `start_unix_ns`), ns.
    pub log_time_ns: u64,
    /// The JSON message as recorded (decoded only when asked: a recording's `/scene` and
    /// `/tf` are most of it, and few readers want them).
    pub data: Vec<u8>,
}

impl RecordedMessage {
    /// The message as a JSON value (`null` if it is not JSON).
    pub fn message(&self) -> Value {
        serde_json::from_slice(&self.data).unwrap_or(Value::Null)
    }

    /// The message as its topic's struct.
    pub fn decode<M: Message>(&self) -> Result<M, serde_json::Error> {
        serde_json::from_slice(&self.data)
    }
}

/// What [`read`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The messages, in file order.
    pub messages: Vec<RecordedMessage>,
    /// The file ended early (a crash): the messages are those up to its last whole chunk.
    pub truncated: bool,
    /// What it says of itself: its start, its `hydrotwin` metadata (without the entries the
    /// recorder adds) and its attachments (start 0 and nothing else for a file without them).
    pub info: RecordingInfo,
}

impl Recording {
    /// The messages of one topic.
    pub fn topic<'a>(&'a self, topic: Topic) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages
            .iter()
            .filter(move |m| m.topic == topic.name())
    }
}

/// Reads every message of an MCAP file; a file cut short yields what precedes the cut.
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_owned(),
        source,
    })?;
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        })?;
    let info = info_of(&bytes);
    let mut messages = Vec::new();
    let mut truncated = false;
    for message in stream {
        match message {
            Ok(m) => messages.push(RecordedMessage {
                topic: m.channel.topic.clone(),
                log_time_ns: m.log_time.saturating_sub(info.start_unix_ns),
                data: m.data.into_owned(),
            }),
            Err(_) => {
                truncated = true;
                break;
            }
        }
    }
    Ok(Recording {
        messages,
        truncated,
        info,
    })
}

/// The `hydrotwin` metadata and the attachments of an MCAP file: the records before its
/// first chunk (where [`Recorder::create`] writes them), read in order up to a cut, if any
/// (start 0 and nothing else for a file without them).
pub fn info_of(bytes: &[u8]) -> RecordingInfo {
    let mut info = RecordingInfo::default();
    let Ok(records) = mcap::read::LinearReader::new_with_options(
        bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    ) else {
        return info;
    };
    for record in records {
        match record {
            Ok(mcap::records::Record::Metadata(m)) if m.name == METADATA_NAME => {
                let mut metadata = m.metadata;
                info.start_unix_ns = metadata
                    .remove("start_unix_ns")
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(0);
                metadata.remove("software");
                info.metadata = metadata;
            }
            Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                info.attachments.push(Attachment {
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into_owned(),
                });
            }
            Ok(mcap::records::Record::Chunk { .. } | mcap::records::Record::Message { .. })
            | Err(_) => break,
            Ok(_) => {}
        }
    }
    info
}

/// What [`recover`] rebuilt.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recovered {
    /// Messages written to the new file.
    pub messages: u64,
    /// The input ended early.
    pub truncated: bool,
    /// Messages on topics this recorder does not know (left out).
    pub skipped: u64,
}

/// Rebuilds `input` (perhaps cut short by a crash) as a complete file at `output`: every
/// message up to its last whole chunk, with summary and index.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecordError> {
    let recording = read(input)?;
    let recorder = Recorder::create(output, 4096, &recording.info)?;
    let mut skipped = 0;
    for m in &recording.messages {
        match Topic::from_name(&m.topic) {
            Some(topic) => recorder.record_json(topic, m.log_time_ns, m.data.clone())?,
            None => skipped += 1,
        }
    }
    let summary = recorder.finish()?;
    Ok(Recovered {
        messages: summary.messages,
        truncated: recording.truncated,
        skipped,
    })
}
