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
use std::sync::mpsc::{
    Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError, channel, sync_channel,
};
use std::sync::{Mutex, PoisonError};
use std::thread::JoinHandle;

/// Chunk size, bytes (before compression).
pub const CHUNK_BYTES: u64 = 512 * 1024;
/// zstd's worker threads: none, the writer thread compresses its chunks itself (a worker
/// pool per recording would only compete with the loops for the cores).
pub const COMPRESSION_THREADS: u32 = 0;
/// zstd's level: 1, the fastest (the chunks are a fifth of the JSON's size at it).
pub const COMPRESSION_LEVEL: u32 = 1;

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

/// Messages a batch holds before it goes to the writer (fewer when the queue is smaller).
const BATCH_MESSAGES: usize = 1024;
/// Payload bytes a batch holds before it goes to the writer.
const BATCH_BYTES: usize = 1 << 20;
/// Longest time a message waits in the producer's batch: after this long without a batch,
/// the writer takes the producer's.
const BATCH_AGE: std::time::Duration = std::time::Duration::from_millis(20);

/// One message of a batch: its payload is the next `len` bytes of the batch's `bytes`.
struct Entry {
    topic: Topic,
    log_time_ns: u64,
    len: usize,
}

/// Messages encoded one after another into one buffer, handed to the writer together and
/// handed back emptied: once the buffers have grown, a message allocates nothing.
#[derive(Default)]
struct Batch {
    entries: Vec<Entry>,
    bytes: Vec<u8>,
}

impl Batch {
    fn clear(&mut self) {
        self.entries.clear();
        self.bytes.clear();
    }

    fn is_full(&self, messages: usize) -> bool {
        self.entries.len() >= messages || self.bytes.len() >= BATCH_BYTES
    }

    fn messages(&self) -> impl Iterator<Item = (&Entry, &[u8])> {
        let mut at = 0;
        self.entries.iter().map(move |e| {
            let payload = self.bytes.get(at..at + e.len).unwrap_or_default();
            at += e.len;
            (e, payload)
        })
    }
}

/// The producers' side: the batch being filled and the emptied ones the writer hands back.
struct Producer {
    batch: Batch,
    spare: Receiver<Batch>,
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
    sender: Option<SyncSender<Batch>>,
    writer: Option<JoinHandle<Result<u64, RecordError>>>,
    /// Shared with the writer, which takes a batch that has waited [`BATCH_AGE`].
    producer: Arc<Mutex<Producer>>,
    /// Messages a batch holds before it is handed to the writer.
    batch_messages: usize,
    dropped: AtomicU64,
    /// Messages queued for the writer so far, and their payloads' bytes.
    queued: AtomicU64,
    queued_bytes: AtomicU64,
    /// Why the writer stopped, once it has failed (a full disk, a file gone).
    failure: Arc<std::sync::OnceLock<String>>,
}

impl Recorder {
    /// Creates `path` — its header naming hydrotwin, `info`'s metadata and attachments
    /// first — and starts the writer with a queue of about `capacity` messages (in batches
    /// of up to [`BATCH_MESSAGES`], one more being filled).
    pub fn create(path: &Path, capacity: usize, info: &RecordingInfo) -> Result<Self, RecordError> {
        Self::from_file(Self::create_file(path)?, path, capacity, info)
    }

    /// Creates (or truncates) the file a recording at `path` is written to, for
    /// [`Self::from_file`].
    pub fn create_file(path: &Path) -> Result<std::fs::File, RecordError> {
        std::fs::File::create(path).map_err(|source| RecordError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// [`Self::create`] into `file`, already created at `path` (so that a caller can fail
    /// at once on a path it cannot write, and record from another thread).
    pub fn from_file(
        file: std::fs::File,
        path: &Path,
        capacity: usize,
        info: &RecordingInfo,
    ) -> Result<Self, RecordError> {
        let mcap_error = |source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        };
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_threads(COMPRESSION_THREADS)
            .compression_level(COMPRESSION_LEVEL)
            .chunk_size(Some(CHUNK_BYTES))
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
        let mut channels = [0u16; Topic::ALL.len()];
        for topic in Topic::ALL {
            let schema_id = writer
                .add_schema(
                    &topic.schema_name(),
                    "jsonschema",
                    topic.schema_json().as_bytes(),
                )
                .map_err(mcap_error)?;
            channels[topic as usize] = writer
                .add_channel(schema_id, topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_error)?;
        }
        let batch_messages = capacity.clamp(1, BATCH_MESSAGES);
        let (sender, receiver) = sync_channel::<Batch>((capacity / batch_messages).max(1));
        let (give_back, spare) = channel::<Batch>();
        let producer = Arc::new(Mutex::new(Producer {
            batch: Batch::default(),
            spare,
        }));
        let writer_side = Writer {
            path: path.to_owned(),
            writer,
            channels,
            start_unix_ns: info.start_unix_ns,
            count: 0,
            unflushed: 0,
            last_flush: std::time::Instant::now(),
        };
        let failure = Arc::new(std::sync::OnceLock::new());
        let failed = Arc::clone(&failure);
        let shared = Arc::clone(&producer);
        // The producer waits until the writer thread has run once: a new thread starts on its
        // parent's core, and this VM left it there beside the producer for up to 9 ms while
        // the other core idled (`perf sched`); a thread that has run and sleeps in `recv` is
        // woken by the first hand-off on the idle core.
        let (started, has_started) = sync_channel::<()>(0);
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let _ = started.send(());
                let written = writer_side.write_all(&receiver, &shared, &give_back);
                if let Err(e) = &written {
                    let _ = failed.set(with_causes(e));
                }
                written
            })
            .map_err(|source| RecordError::Io {
                path: PathBuf::from("(writer thread)"),
                source,
            })?;
        let _ = has_started.recv();
        Ok(Self {
            sender: Some(sender),
            writer: Some(handle),
            producer,
            batch_messages,
            dropped: AtomicU64::new(0),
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
    pub fn try_record<T: serde::Serialize + ?Sized>(
        &self,
        topic: Topic,
        log_time_ns: u64,
        message: &T,
    ) -> bool {
        self.enqueue(topic, log_time_ns, Wait::No, |bytes| encode(bytes, message))
            .unwrap_or(false)
    }

    /// [`Recorder::try_record`] for a message already encoded as JSON.
    pub fn try_record_json(&self, topic: Topic, log_time_ns: u64, payload: &[u8]) -> bool {
        self.enqueue(topic, log_time_ns, Wait::No, |bytes| {
            bytes.extend_from_slice(payload);
        })
        .unwrap_or(false)
    }

    /// Queues a message, waiting while the queue is full: nothing is lost. For offline runs.
    pub fn record<T: serde::Serialize + ?Sized>(
        &self,
        topic: Topic,
        log_time_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        self.enqueue(topic, log_time_ns, Wait::Yes, |bytes| {
            encode(bytes, message)
        })
        .map(drop)
    }

    /// [`Recorder::record`] for a message already encoded as JSON.
    pub fn record_json(
        &self,
        topic: Topic,
        log_time_ns: u64,
        payload: &[u8],
    ) -> Result<(), RecordError> {
        self.enqueue(topic, log_time_ns, Wait::Yes, |bytes| {
            bytes.extend_from_slice(payload);
        })
        .map(drop)
    }

    /// [`Recorder::record`] of a topic's message, on its topic.
    pub fn publish<M: Message>(&self, log_time_ns: u64, message: &M) -> Result<(), RecordError> {
        self.record(M::TOPIC, log_time_ns, message)
    }

    /// The one place a message joins the queue: `encode` appends it to the batch being
    /// filled, and a full batch goes to the writer. With [`Wait::No`] a batch the queue has no
    /// room for is kept and filled no further: messages are refused (dropped and counted)
    /// until the writer has taken it. `Ok(false)`: refused.
    fn enqueue(
        &self,
        topic: Topic,
        log_time_ns: u64,
        wait: Wait,
        encode: impl FnOnce(&mut Vec<u8>),
    ) -> Result<bool, RecordError> {
        let refused = || {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            Ok(false)
        };
        let Some(sender) = &self.sender else {
            return match wait {
                Wait::Yes => Err(RecordError::WriterGone),
                Wait::No => refused(),
            };
        };
        let mut producer = self.producer.lock().unwrap_or_else(PoisonError::into_inner);
        if producer.batch.is_full(self.batch_messages)
            && !self.hand_off(&mut producer, sender, wait)?
        {
            return refused();
        }
        let batch = &mut producer.batch;
        let start = batch.bytes.len();
        encode(&mut batch.bytes);
        let len = batch.bytes.len() - start;
        batch.entries.push(Entry {
            topic,
            log_time_ns,
            len,
        });
        self.queued.fetch_add(1, Ordering::Relaxed);
        self.queued_bytes.fetch_add(len as u64, Ordering::Relaxed);
        if producer.batch.is_full(self.batch_messages) {
            self.hand_off(&mut producer, sender, wait)?;
        }
        Ok(true)
    }

    /// Hands the producer's batch to the writer and starts an emptied one; `false` when the
    /// queue is full (kept) or the writer has stopped (its messages dropped and counted).
    fn hand_off(
        &self,
        producer: &mut Producer,
        sender: &SyncSender<Batch>,
        wait: Wait,
    ) -> Result<bool, RecordError> {
        let next = producer.spare.try_recv().unwrap_or_default();
        let batch = std::mem::replace(&mut producer.batch, next);
        match wait {
            Wait::Yes => sender
                .send(batch)
                .map(|()| true)
                .map_err(|_| RecordError::WriterGone),
            Wait::No => match sender.try_send(batch) {
                Ok(()) => Ok(true),
                Err(TrySendError::Full(batch)) => {
                    producer.batch = batch;
                    Ok(false)
                }
                Err(TrySendError::Disconnected(batch)) => {
                    let lost = batch.entries.len() as u64;
                    self.dropped.fetch_add(lost, Ordering::Relaxed);
                    Ok(false)
                }
            },
        }
    }

    /// Closes the queue, waits for the writer and writes the summary and index.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.close()?;
        let handle = self.writer.take().ok_or(RecordError::WriterGone)?;
        let messages = handle.join().map_err(|_| RecordError::WriterGone)??;
        Ok(RecordSummary {
            messages,
            dropped: self.dropped.load(Ordering::Relaxed),
        })
    }

    /// Hands the last batch to the writer and closes the queue.
    fn close(&mut self) -> Result<(), RecordError> {
        let Some(sender) = self.sender.take() else {
            return Ok(());
        };
        let mut producer = self.producer.lock().unwrap_or_else(PoisonError::into_inner);
        if producer.batch.entries.is_empty() {
            return Ok(());
        }
        self.hand_off(&mut producer, &sender, Wait::Yes).map(drop)
    }
}

/// Whether a producer waits for room in the queue (offline) or never does (real time).
#[derive(Clone, Copy)]
enum Wait {
    Yes,
    No,
}

/// `message` as JSON after `bytes` (nothing, if it cannot be encoded).
fn encode<T: serde::Serialize + ?Sized>(bytes: &mut Vec<u8>, message: &T) {
    let start = bytes.len();
    if serde_json::to_writer(&mut *bytes, message).is_err() {
        bytes.truncate(start);
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.close();
        if let Some(handle) = self.writer.take() {
            let _ = handle.join();
        }
    }
}

/// The writer thread's side: the file, the topics' channels, and when chunks were closed.
struct Writer {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    channels: [u16; Topic::ALL.len()],
    start_unix_ns: u64,
    count: u64,
    unflushed: u64,
    last_flush: std::time::Instant,
}

impl Writer {
    fn mcap_error(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes batches as they come, and the producer's own once none has come for
    /// [`BATCH_AGE`] (first those handed off before it, so the file keeps their order); gives
    /// each batch back emptied (the producer's own is swapped for one the writer keeps);
    /// closes a chunk every [`FLUSH_EVERY`] messages and [`FLUSH_INTERVAL`]; finishes the
    /// file when the queue closes. The messages written.
    fn write_all(
        mut self,
        receiver: &Receiver<Batch>,
        producer: &Mutex<Producer>,
        give_back: &Sender<Batch>,
    ) -> Result<u64, RecordError> {
        let mut kept = Batch::default();
        let write_and_give_back = |this: &mut Self, mut batch: Batch| {
            this.write(&batch)?;
            batch.clear();
            let _ = give_back.send(batch);
            Ok::<_, RecordError>(())
        };
        loop {
            match receiver.recv_timeout(BATCH_AGE) {
                Ok(batch) => write_and_give_back(&mut self, batch)?,
                Err(RecvTimeoutError::Timeout) => {
                    {
                        let mut producer = producer.lock().unwrap_or_else(PoisonError::into_inner);
                        if !producer.batch.entries.is_empty() {
                            std::mem::swap(&mut producer.batch, &mut kept);
                        }
                    }
                    while let Ok(batch) = receiver.try_recv() {
                        write_and_give_back(&mut self, batch)?;
                    }
                    self.write(&kept)?;
                    kept.clear();
                }
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if self.unflushed > 0 && self.last_flush.elapsed() >= FLUSH_INTERVAL {
                self.flush()?;
            }
        }
        self.writer.finish().map_err(|e| self.mcap_error(e))?;
        Ok(self.count)
    }

    fn write(&mut self, batch: &Batch) -> Result<(), RecordError> {
        for (entry, payload) in batch.messages() {
            let log_time = self.start_unix_ns.saturating_add(entry.log_time_ns);
            let header = MessageHeader {
                channel_id: self.channels[entry.topic as usize],
                sequence: self.count as u32,
                log_time,
                publish_time: log_time,
            };
            if let Err(e) = self.writer.write_to_known_channel(&header, payload) {
                return Err(self.mcap_error(e));
            }
            self.count += 1;
            self.unflushed += 1;
            if self.count.is_multiple_of(FLUSH_EVERY) {
                self.flush()?;
            }
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|e| self.mcap_error(e))?;
        (self.unflushed, self.last_flush) = (0, std::time::Instant::now());
        Ok(())
    }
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
            Some(topic) => recorder.record_json(topic, m.log_time_ns, &m.data)?,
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
