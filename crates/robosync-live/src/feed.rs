//! The live feed: a node's recorded rows and live messages, from its process to the one that
//! serves them.
//!
//! `robosync fleet --live` runs one Foxglove server for the whole fleet, while each robot is a
//! child process. Every child writes the rows it records, and the messages of its other live
//! channels (its link frames and counters, in ROS 2 mode its Twist and Odometry), to its
//! standard output (a pipe the parent holds) in the binary records below; the parent reads
//! every child's pipe on a thread of its own and publishes them on the channels of its one
//! [`LiveServer`](crate::LiveServer). No port, no key: the pipe belongs to the two processes.
//!
//! The control step never waits for the pipe. [`FeedWriter::push`] encodes the row and
//! hands it to a bounded queue of [`FEED_QUEUE`] rows (`try_send`), and
//! [`FeedWriter::push_message`] a message to a queue of its own [`MESSAGE_QUEUE`] messages
//! (so a burst of frames never takes a row's place); a writer thread drains both into the
//! pipe. When the parent does not keep up, a queue fills and the newest rows or messages are
//! dropped and counted ([`FeedStats`]); the robot steps on.
//!
//! A row record, little-endian, [`ROW_BYTES`] = 100 bytes:
//!
//! ```text
//!  0       4                12               20                            100
//!  +-------+----------------+----------------+-----------------------------+
//!  | magic | stamp_ns (u64) | t_s (f64)      | 10 × f64, RobotSeries::COLUMNS |
//!  | RSF1  | wall clock, ns | simulated time | x_m y_m theta_rad … ref_y_m  |
//!  +-------+----------------+----------------+-----------------------------+
//! ```
//!
//! The values are the recorded `f64`s bit for bit, so the parent publishes the messages the
//! child's own server would have.
//!
//! A message record, little-endian: the topic it is published on and its bytes, already
//! encoded as that channel's messages are (JSON or CDR):
//!
//! ```text
//!  0       4                12               14                 18          18 + T
//!  +-------+----------------+----------------+------------------+-----------+---------+
//!  | magic | stamp_ns (u64) | topic len (u16) | payload len (u32) | topic     | payload |
//!  | RSM1  | wall clock, ns | T ≤ 256         | P ≤ 65 536        | UTF-8     | P bytes |
//!  +-------+----------------+----------------+------------------+-----------+---------+
//! ```

use crate::{LiveRobot, LiveTopic};
use robosync_records::RobotSeries;
use std::collections::BTreeMap;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The first four bytes of a row record.
pub const MAGIC: [u8; 4] = *b"RSF1";

/// The first four bytes of a message record.
pub const MESSAGE_MAGIC: [u8; 4] = *b"RSM1";

/// Bytes of a message record before its topic.
const MESSAGE_HEAD: usize = 4 + 8 + 2 + 4;

/// The longest topic a message record carries, bytes.
pub const MAX_TOPIC_LEN: usize = 256;

/// The longest payload a message record carries, bytes.
pub const MAX_PAYLOAD_LEN: usize = 1 << 16;

/// Messages a child queues for its pipe at most; the newest are dropped when it is full.
pub const MESSAGE_QUEUE: usize = 1024;

/// Signals per row.
const COLUMNS: usize = RobotSeries::COLUMNS.len();

/// Bytes of one record.
pub const ROW_BYTES: usize = 4 + 8 + 8 + 8 * COLUMNS;

/// Rows a child queues for its pipe at most; the newest are dropped when it is full.
pub const FEED_QUEUE: usize = 1024;

/// One record of the feed.
pub type RowRecord = [u8; ROW_BYTES];

/// Encodes row `k` of `s` (simulated time `t_s`), stamped `stamp_ns`. A missing value is NaN.
pub fn encode_row(stamp_ns: u64, t_s: f64, s: &RobotSeries, k: usize) -> RowRecord {
    let mut b = [0u8; ROW_BYTES];
    b[..4].copy_from_slice(&MAGIC);
    b[4..12].copy_from_slice(&stamp_ns.to_le_bytes());
    b[12..20].copy_from_slice(&t_s.to_le_bytes());
    for (i, c) in s.columns().iter().enumerate() {
        let v = c.get(k).copied().unwrap_or(f64::NAN);
        b[20 + 8 * i..28 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    b
}

/// One decoded record: the stamp, the simulated time and a series of one row.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Wall-clock stamp, ns since the Unix epoch.
    pub stamp_ns: u64,
    /// Simulated time, s.
    pub t_s: f64,
    /// The row, as a series of length 1.
    pub series: RobotSeries,
}

/// Why a feed could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FeedError {
    /// Reading the pipe failed.
    #[error("reading the live feed: {0}")]
    Io(#[from] io::Error),
    /// A record starts with neither [`MAGIC`] nor [`MESSAGE_MAGIC`] (the stream is not a
    /// feed, or lost its place).
    #[error("live feed record {index} starts with {found:02x?}, not {MAGIC:02x?} or {MESSAGE_MAGIC:02x?}")]
    Magic {
        /// Records read before it.
        index: u64,
        /// Its first four bytes.
        found: [u8; 4],
    },
    /// The stream ended inside a record.
    #[error("live feed ends {bytes} bytes into record {index} (of {expected} bytes)")]
    Truncated {
        /// Records read before it.
        index: u64,
        /// Bytes of it that arrived.
        bytes: usize,
        /// Bytes the record has.
        expected: usize,
    },
    /// A message record's topic or payload is longer than a record carries, or its topic is
    /// not UTF-8.
    #[error("live feed record {index}: {what}")]
    BadMessage {
        /// Records read before it.
        index: u64,
        /// What is wrong with it.
        what: String,
    },
}

/// One decoded message record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// Wall-clock stamp, ns since the Unix epoch.
    pub stamp_ns: u64,
    /// The topic it is published on.
    pub topic: String,
    /// The encoded message.
    pub payload: Vec<u8>,
}

/// One decoded record.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// A recorded row.
    Row(Row),
    /// A message of another channel.
    Message(Message),
}

/// Encodes a message record; `None` when the topic or the payload is too long for one.
pub fn encode_message(stamp_ns: u64, topic: &str, payload: &[u8]) -> Option<Vec<u8>> {
    if topic.len() > MAX_TOPIC_LEN || payload.len() > MAX_PAYLOAD_LEN {
        return None;
    }
    let mut b = Vec::with_capacity(MESSAGE_HEAD + topic.len() + payload.len());
    b.extend_from_slice(&MESSAGE_MAGIC);
    b.extend_from_slice(&stamp_ns.to_le_bytes());
    b.extend_from_slice(&(topic.len() as u16).to_le_bytes());
    b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    b.extend_from_slice(topic.as_bytes());
    b.extend_from_slice(payload);
    Some(b)
}

/// Reads until `buf` is full or the stream ends; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(m) => got += m,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Decodes one record (its magic checked first).
pub fn decode_row(b: &RowRecord, index: u64) -> Result<Row, FeedError> {
    let f64_at = |at: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&b[at..at + 8]);
        f64::from_le_bytes(w)
    };
    let mut magic = [0u8; 4];
    magic.copy_from_slice(&b[..4]);
    if magic != MAGIC {
        return Err(FeedError::Magic {
            index,
            found: magic,
        });
    }
    let mut stamp = [0u8; 8];
    stamp.copy_from_slice(&b[4..12]);
    let mut series = RobotSeries::default();
    for (i, c) in series.columns_mut().into_iter().enumerate() {
        c.push(f64_at(20 + 8 * i));
    }
    Ok(Row {
        stamp_ns: u64::from_le_bytes(stamp),
        t_s: f64_at(12),
        series,
    })
}

/// Reads records from `r` until it ends, handing each to `on_record`; returns how many.
/// A clean end falls between records.
pub fn read_records(mut r: impl Read, mut on_record: impl FnMut(Record)) -> Result<u64, FeedError> {
    let mut n = 0u64;
    let mut buf = [0u8; ROW_BYTES];
    let truncated = |index, bytes, expected| FeedError::Truncated {
        index,
        bytes,
        expected,
    };
    loop {
        match read_full(&mut r, &mut buf[..4])? {
            0 => return Ok(n),
            4 => {}
            bytes => return Err(truncated(n, bytes, ROW_BYTES)),
        }
        if buf[..4] == MESSAGE_MAGIC {
            let mut head = [0u8; MESSAGE_HEAD - 4];
            let got = read_full(&mut r, &mut head)?;
            if got < head.len() {
                return Err(truncated(n, 4 + got, MESSAGE_HEAD));
            }
            let mut stamp = [0u8; 8];
            stamp.copy_from_slice(&head[..8]);
            let topic_len = usize::from(u16::from_le_bytes([head[8], head[9]]));
            let payload_len = u32::from_le_bytes([head[10], head[11], head[12], head[13]]) as usize;
            if topic_len > MAX_TOPIC_LEN || payload_len > MAX_PAYLOAD_LEN {
                return Err(FeedError::BadMessage {
                    index: n,
                    what: format!(
                        "topic of {topic_len} bytes (at most {MAX_TOPIC_LEN}), payload of \
                         {payload_len} (at most {MAX_PAYLOAD_LEN})"
                    ),
                });
            }
            let mut body = vec![0u8; topic_len + payload_len];
            let got = read_full(&mut r, &mut body)?;
            if got < body.len() {
                return Err(truncated(n, MESSAGE_HEAD + got, MESSAGE_HEAD + body.len()));
            }
            let payload = body.split_off(topic_len);
            let topic = String::from_utf8(body).map_err(|_| FeedError::BadMessage {
                index: n,
                what: "the topic is not UTF-8".into(),
            })?;
            on_record(Record::Message(Message {
                stamp_ns: u64::from_le_bytes(stamp),
                topic,
                payload,
            }));
        } else {
            let got = read_full(&mut r, &mut buf[4..])?;
            if got < ROW_BYTES - 4 {
                return Err(truncated(n, 4 + got, ROW_BYTES));
            }
            on_record(Record::Row(decode_row(&buf, n)?));
        }
        n += 1;
    }
}

/// Reads row records from `r` until it ends, handing each to `on_row` (message records are
/// skipped); returns how many rows.
pub fn read_rows(r: impl Read, mut on_row: impl FnMut(Row)) -> Result<u64, FeedError> {
    let mut rows = 0;
    read_records(r, |rec| {
        if let Record::Row(row) = rec {
            rows += 1;
            on_row(row);
        }
    })?;
    Ok(rows)
}

/// What [`serve`] published.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Rows published.
    pub rows: u64,
    /// Messages published.
    pub messages: u64,
    /// Messages on a topic not in the server's list (not published).
    pub unknown_topic: u64,
}

/// Publishes every row of feed `r` on `robot`'s channels, and every message on its topic
/// among `topics` (the channels the server advertised for this node), until the feed ends.
pub fn serve(
    r: impl Read,
    robot: &LiveRobot,
    topics: &BTreeMap<String, Arc<LiveTopic>>,
) -> Result<ServeStats, FeedError> {
    let mut st = ServeStats::default();
    read_records(r, |rec| match rec {
        Record::Row(row) => {
            robot.publish(row.stamp_ns, row.t_s, &row.series, 0);
            st.rows += 1;
        }
        Record::Message(m) => match topics.get(&m.topic) {
            Some(t) => {
                t.log_bytes(m.stamp_ns, &m.payload);
                st.messages += 1;
            }
            None => st.unknown_topic += 1,
        },
    })?;
    Ok(st)
}

/// What a [`FeedWriter`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FeedStats {
    /// Rows written to the pipe.
    pub written: u64,
    /// Rows dropped because the queue was full (or the pipe had closed).
    pub dropped: u64,
    /// Messages written to the pipe.
    pub messages_written: u64,
    /// Messages dropped because their queue was full (or the pipe had closed, or a message
    /// was too long for a record).
    pub messages_dropped: u64,
}

/// What the writer thread takes from the queue.
enum Item {
    Row(RowRecord),
    Message(Vec<u8>),
}

/// Counts shared by the pushing side and the writer thread.
#[derive(Debug, Default)]
struct Shared {
    /// Rows and messages queued now.
    rows_queued: AtomicUsize,
    messages_queued: AtomicUsize,
    dropped: AtomicU64,
    messages_dropped: AtomicU64,
}

/// The child's end of the feed: two bounded queues and the thread that writes them out.
#[derive(Debug)]
pub struct FeedWriter {
    tx: Option<SyncSender<Item>>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<(u64, u64)>>,
}

impl std::fmt::Debug for Item {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Item::Row(_) => f.write_str("Row"),
            Item::Message(m) => write!(f, "Message({} bytes)", m.len()),
        }
    }
}

fn drain(rx: Receiver<Item>, mut w: impl Write, shared: &Shared) -> (u64, u64) {
    let (mut rows, mut messages) = (0u64, 0u64);
    let mut open = true;
    while let Ok(item) = rx.recv() {
        // Write what is queued, then flush once: one system call for a burst.
        for item in std::iter::once(item).chain(rx.try_iter()) {
            let (bytes, queued, written, dropped): (&[u8], _, _, _) = match &item {
                Item::Row(r) => (r, &shared.rows_queued, &mut rows, &shared.dropped),
                Item::Message(m) => (
                    m,
                    &shared.messages_queued,
                    &mut messages,
                    &shared.messages_dropped,
                ),
            };
            queued.fetch_sub(1, Ordering::Relaxed);
            if open && w.write_all(bytes).is_ok() {
                *written += 1;
            } else {
                open = false;
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        if open && w.flush().is_err() {
            open = false;
        }
    }
    let _ = w.flush();
    (rows, messages)
}

impl FeedWriter {
    /// Starts the writer thread on `w` (the child's standard output, say).
    pub fn start(w: impl Write + Send + 'static) -> io::Result<Self> {
        // Room for both queues: the counts, not the channel, bound each.
        let (tx, rx) = sync_channel::<Item>(FEED_QUEUE + MESSAGE_QUEUE);
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("live-feed".into())
            .spawn(move || drain(rx, w, &s))?;
        Ok(Self {
            tx: Some(tx),
            shared,
            thread: Some(thread),
        })
    }

    /// Queues `item` unless `queued` holds `limit` already; never blocks (a full queue drops
    /// the item and counts it in `dropped`).
    fn queue(&self, item: Item, queued: &AtomicUsize, limit: usize, dropped: &AtomicU64) {
        let Some(tx) = &self.tx else { return };
        if queued.fetch_add(1, Ordering::Relaxed) >= limit {
            queued.fetch_sub(1, Ordering::Relaxed);
            dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                queued.fetch_sub(1, Ordering::Relaxed);
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Queues row `k` of `s`; never blocks (a full queue drops the row and counts it).
    pub fn push(&self, stamp_ns: u64, t_s: f64, s: &RobotSeries, k: usize) {
        let sh = &*self.shared;
        let row = Item::Row(encode_row(stamp_ns, t_s, s, k));
        self.queue(row, &sh.rows_queued, FEED_QUEUE, &sh.dropped);
    }

    /// Queues a message for `topic` (its bytes as the channel encodes them); never blocks (a
    /// full queue drops the message and counts it, as it does a message too long for a
    /// record).
    pub fn push_message(&self, stamp_ns: u64, topic: &str, payload: &[u8]) {
        let sh = &*self.shared;
        match encode_message(stamp_ns, topic, payload) {
            Some(m) => self.queue(
                Item::Message(m),
                &sh.messages_queued,
                MESSAGE_QUEUE,
                &sh.messages_dropped,
            ),
            None => {
                sh.messages_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Writes out what is queued, closes the queue and returns the counts.
    pub fn finish(mut self) -> FeedStats {
        self.tx = None;
        let (written, messages_written) = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or((0, 0));
        FeedStats {
            written,
            dropped: self.shared.dropped.load(Ordering::Relaxed),
            messages_written,
            messages_dropped: self.shared.messages_dropped.load(Ordering::Relaxed),
        }
    }
}

impl Drop for FeedWriter {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;
    use robosync_records::topics;
    use std::sync::Mutex;

    fn series(rows: usize) -> RobotSeries {
        let mut s = RobotSeries::default();
        for k in 0..rows {
            for (i, c) in s.columns_mut().into_iter().enumerate() {
                c.push(k as f64 + 0.1 * i as f64 + 1e-17 * (k * i) as f64);
            }
        }
        s
    }

    #[test]
    fn a_record_carries_the_row_bit_for_bit() {
        let mut s = series(3);
        s.y_m[1] = f64::NAN;
        s.x_m[1] = -0.0;
        let b = encode_row(123_456_789, 0.02, &s, 1);
        assert_eq!(&b[..4], b"RSF1");
        let row = decode_row(&b, 0).unwrap();
        assert_eq!((row.stamp_ns, row.t_s), (123_456_789, 0.02));
        for (got, want) in row.series.columns().iter().zip(s.columns()) {
            assert_eq!(got.len(), 1);
            assert_eq!(got[0].to_bits(), want[1].to_bits());
        }
        // A row past the end encodes as NaN, not a panic.
        let past = decode_row(&encode_row(0, 0.0, &s, 9), 0).unwrap();
        assert!(past.series.x_m[0].is_nan());
    }

    #[test]
    fn a_bad_magic_or_a_cut_record_is_an_error_that_says_where() {
        let s = series(1);
        let mut bytes = encode_row(1, 0.0, &s, 0).to_vec();
        bytes.extend(encode_row(2, 0.01, &s, 0));
        let mut seen = Vec::new();
        assert_eq!(read_rows(&bytes[..], |r| seen.push(r.stamp_ns)).unwrap(), 2);
        assert_eq!(seen, [1, 2]);
        let e = read_rows(&bytes[..ROW_BYTES + 7], |_| {}).unwrap_err();
        assert!(
            matches!(
                e,
                FeedError::Truncated {
                    index: 1,
                    bytes: 7,
                    expected: ROW_BYTES
                }
            ),
            "{e}"
        );
        bytes[ROW_BYTES] = b'X';
        let e = read_rows(&bytes[..], |_| {}).unwrap_err();
        assert!(matches!(e, FeedError::Magic { index: 1, .. }), "{e}");
        assert!(e.to_string().contains("record 1"), "{e}");
        assert_eq!(read_rows(&[][..], |_| {}).unwrap(), 0);
    }

    /// A writer that takes nothing until released.
    struct Gate(Arc<Mutex<Vec<u8>>>, Arc<std::sync::Barrier>, bool);
    impl Write for Gate {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            if !self.2 {
                self.1.wait();
                self.2 = true;
            }
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_stuck_pipe_drops_the_newest_rows_and_never_blocks_the_pusher() {
        let out = Arc::new(Mutex::new(Vec::new()));
        let gate = Arc::new(std::sync::Barrier::new(2));
        let w = FeedWriter::start(Gate(out.clone(), gate.clone(), false)).unwrap();
        let s = series(1);
        // The writer thread holds one row at the gate; the queue takes FEED_QUEUE more.
        let pushed = FEED_QUEUE as u64 + 500;
        for k in 0..pushed {
            w.push(k, 0.0, &s, 0);
        }
        gate.wait();
        let stats = w.finish();
        assert_eq!(stats.written + stats.dropped, pushed);
        assert!(
            stats.dropped >= 499 && stats.written >= FEED_QUEUE as u64,
            "{stats:?}"
        );
        let bytes = out.lock().unwrap().clone();
        let mut stamps = Vec::new();
        read_rows(&bytes[..], |r| stamps.push(r.stamp_ns)).unwrap();
        assert_eq!(stamps.len() as u64, stats.written);
        // The oldest rows went through, in order.
        assert!(stamps.windows(2).all(|w| w[0] < w[1]) && stamps[0] == 0);
    }

    #[test]
    fn messages_and_rows_interleave_and_a_bad_message_record_says_where() {
        let s = series(2);
        let mut bytes = encode_row(1, 0.0, &s, 0).to_vec();
        bytes.extend(encode_message(2, "/link/frames", br#"{"sequence":3}"#).unwrap());
        bytes.extend(encode_message(3, "/robots/a/odom", &[0, 1, 255]).unwrap());
        bytes.extend(encode_row(4, 0.02, &s, 1));
        let mut seen = Vec::new();
        assert_eq!(read_records(&bytes[..], |r| seen.push(r)).unwrap(), 4);
        assert!(matches!(&seen[0], Record::Row(r) if r.stamp_ns == 1));
        assert_eq!(
            seen[1],
            Record::Message(Message {
                stamp_ns: 2,
                topic: "/link/frames".into(),
                payload: br#"{"sequence":3}"#.to_vec()
            })
        );
        assert!(matches!(&seen[2], Record::Message(m) if m.payload == [0, 1, 255]));
        assert!(matches!(&seen[3], Record::Row(r) if r.stamp_ns == 4 && r.t_s == 0.02));
        assert_eq!(read_rows(&bytes[..], |_| {}).unwrap(), 2);
        // Cut inside the second message's payload.
        let cut = ROW_BYTES + MESSAGE_HEAD + 12 + 14 + MESSAGE_HEAD + 14 + 1;
        let e = read_records(&bytes[..cut], |_| {}).unwrap_err();
        assert!(matches!(e, FeedError::Truncated { index: 2, .. }), "{e}");
        // A length beyond the limit is refused before anything is allocated for it.
        let mut bad = encode_message(5, "/t", b"x").unwrap();
        bad[14..18].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = read_records(&bad[..], |_| {}).unwrap_err();
        assert!(matches!(e, FeedError::BadMessage { index: 0, .. }), "{e}");
        assert!(encode_message(0, &"t".repeat(MAX_TOPIC_LEN + 1), b"").is_none());
        assert!(encode_message(0, "/t", &vec![0; MAX_PAYLOAD_LEN + 1]).is_none());
    }

    #[test]
    fn a_stuck_pipe_drops_messages_without_taking_the_rows_room() {
        let out = Arc::new(Mutex::new(Vec::new()));
        let gate = Arc::new(std::sync::Barrier::new(2));
        let w = FeedWriter::start(Gate(out.clone(), gate.clone(), false)).unwrap();
        let s = series(1);
        // A flood of messages first: at most MESSAGE_QUEUE (+1 at the gate) are kept.
        let flood = MESSAGE_QUEUE as u64 + 300;
        for k in 0..flood {
            w.push_message(k, "/link/frames", b"{}");
        }
        // The rows still find their whole queue.
        for k in 0..FEED_QUEUE as u64 {
            w.push(k, 0.0, &s, 0);
        }
        gate.wait();
        let st = w.finish();
        assert_eq!(st.dropped, 0, "{st:?}");
        assert_eq!(st.written, FEED_QUEUE as u64);
        assert_eq!(st.messages_written + st.messages_dropped, flood);
        assert!(st.messages_dropped >= 299, "{st:?}");
        let bytes = out.lock().unwrap().clone();
        let (mut rows, mut msgs) = (0, 0);
        read_records(&bytes[..], |r| match r {
            Record::Row(_) => rows += 1,
            Record::Message(_) => msgs += 1,
        })
        .unwrap();
        assert_eq!((rows, msgs), (st.written, st.messages_written));
    }

    /// A pipe whose reader has gone: every write fails.
    struct Closed;
    impl Write for Closed {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> io::Result<()> {
            Err(io::ErrorKind::BrokenPipe.into())
        }
    }

    #[test]
    fn a_closed_pipe_costs_the_pusher_nothing_and_every_loss_is_counted() {
        let w = FeedWriter::start(Closed).unwrap();
        let s = series(1);
        let (rows, messages) = (3 * FEED_QUEUE as u64, 2 * MESSAGE_QUEUE as u64);
        for k in 0..rows {
            w.push(k, 0.0, &s, 0);
        }
        for k in 0..messages {
            w.push_message(k, topics::LINK_FRAMES, b"{}");
        }
        // Too long for a record: dropped at once, counted with the others.
        w.push_message(0, topics::LINK_FRAMES, &vec![0; MAX_PAYLOAD_LEN + 1]);
        let st = w.finish();
        assert_eq!((st.written, st.dropped), (0, rows), "{st:?}");
        assert_eq!(
            (st.messages_written, st.messages_dropped),
            (0, messages + 1),
            "{st:?}"
        );
    }

    #[test]
    fn a_pipe_that_keeps_up_gets_every_row_and_message_once_in_order() {
        let out = Arc::new(Mutex::new(Vec::new()));
        struct Shared(Arc<Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let w = FeedWriter::start(Shared(out.clone())).unwrap();
        let s = series(4);
        // Fewer than either queue holds: nothing may be dropped, whatever the thread's pace.
        let (rows, messages) = (FEED_QUEUE as u64 / 2, MESSAGE_QUEUE as u64 / 2);
        for k in 0..rows.max(messages) {
            if k < rows {
                w.push(k, k as f64 * 0.01, &s, (k % 4) as usize);
            }
            if k < messages {
                w.push_message(
                    k,
                    &topics::robot_link("f1"),
                    format!("{{\"k\":{k}}}").as_bytes(),
                );
            }
        }
        let st = w.finish();
        assert_eq!(
            st,
            FeedStats {
                written: rows,
                dropped: 0,
                messages_written: messages,
                messages_dropped: 0
            }
        );
        let bytes = out.lock().unwrap().clone();
        let (mut row_stamps, mut message_stamps) = (Vec::new(), Vec::new());
        read_records(&bytes[..], |r| match r {
            Record::Row(r) => row_stamps.push(r.stamp_ns),
            Record::Message(m) => {
                assert_eq!(m.topic, topics::robot_link("f1"));
                message_stamps.push(m.stamp_ns)
            }
        })
        .unwrap();
        assert_eq!(row_stamps, (0..rows).collect::<Vec<_>>());
        assert_eq!(message_stamps, (0..messages).collect::<Vec<_>>());
    }
}
