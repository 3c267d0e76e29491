//! The live feed: a node's recorded rows, from its process to the one that serves them.
//!
//! `robosync fleet --live` runs one Foxglove server for the whole fleet, while each robot is a
//! child process. Every child writes the rows it records to its standard output (a pipe the
//! parent holds) in the fixed-size binary record below; the parent reads every child's pipe
//! on a thread of its own and publishes the rows on that robot's channels of its one
//! [`LiveServer`](crate::LiveServer). No port, no key: the pipe belongs to the two processes.
//!
//! The control step never waits for the pipe. [`FeedWriter::push`] encodes the row and
//! hands it to a bounded queue of [`FEED_QUEUE`] rows (`try_send`); a writer thread drains
//! the queue into the pipe. When the parent does not keep up, the queue fills and the newest
//! rows are dropped and counted ([`FeedStats::dropped`]); the robot steps on.
//!
//! One record, little-endian, [`ROW_BYTES`] = 100 bytes:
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

use crate::LiveRobot;
use robosync_records::RobotSeries;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The first four bytes of every record.
pub const MAGIC: [u8; 4] = *b"RSF1";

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
    /// A record does not start with [`MAGIC`] (the stream is not a feed, or lost its place).
    #[error("live feed record {index} starts with {found:02x?}, not {MAGIC:02x?}")]
    Magic {
        /// Records read before it.
        index: u64,
        /// Its first four bytes.
        found: [u8; 4],
    },
    /// The stream ended inside a record.
    #[error("live feed ends {bytes} bytes into record {index} (a record is {ROW_BYTES} bytes)")]
    Truncated {
        /// Records read before it.
        index: u64,
        /// Bytes of it that arrived.
        bytes: usize,
    },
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

/// Reads records from `r` until it ends, handing each to `on_row`; returns how many.
/// A clean end falls between records.
pub fn read_rows(mut r: impl Read, mut on_row: impl FnMut(Row)) -> Result<u64, FeedError> {
    let mut n = 0u64;
    let mut buf = [0u8; ROW_BYTES];
    loop {
        let mut got = 0;
        while got < ROW_BYTES {
            match r.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(m) => got += m,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
        match got {
            0 => return Ok(n),
            ROW_BYTES => {}
            bytes => return Err(FeedError::Truncated { index: n, bytes }),
        }
        on_row(decode_row(&buf, n)?);
        n += 1;
    }
}

/// Publishes every row of feed `r` on `robot`'s channels until the feed ends; returns the
/// rows published.
pub fn serve(r: impl Read, robot: &LiveRobot) -> Result<u64, FeedError> {
    read_rows(r, |row| {
        robot.publish(row.stamp_ns, row.t_s, &row.series, 0)
    })
}

/// What a [`FeedWriter`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FeedStats {
    /// Rows written to the pipe.
    pub written: u64,
    /// Rows dropped because the queue was full (or the pipe had closed).
    pub dropped: u64,
}

/// The child's end of the feed: a bounded queue and the thread that writes it out.
#[derive(Debug)]
pub struct FeedWriter {
    tx: Option<SyncSender<RowRecord>>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<u64>>,
}

fn drain(rx: Receiver<RowRecord>, mut w: impl Write, dropped: &AtomicU64) -> u64 {
    let mut written = 0u64;
    let mut open = true;
    while let Ok(row) = rx.recv() {
        // Write what is queued, then flush once: one system call for a burst.
        for row in std::iter::once(row).chain(rx.try_iter()) {
            if open && w.write_all(&row).is_ok() {
                written += 1;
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
    written
}

impl FeedWriter {
    /// Starts the writer thread on `w` (the child's standard output, say).
    pub fn start(w: impl Write + Send + 'static) -> io::Result<Self> {
        let (tx, rx) = sync_channel::<RowRecord>(FEED_QUEUE);
        let dropped = Arc::new(AtomicU64::new(0));
        let d = dropped.clone();
        let thread = std::thread::Builder::new()
            .name("live-feed".into())
            .spawn(move || drain(rx, w, &d))?;
        Ok(Self {
            tx: Some(tx),
            dropped,
            thread: Some(thread),
        })
    }

    /// Queues row `k` of `s`; never blocks (a full queue drops the row and counts it).
    pub fn push(&self, stamp_ns: u64, t_s: f64, s: &RobotSeries, k: usize) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(encode_row(stamp_ns, t_s, s, k)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Writes out what is queued, closes the queue and returns the counts.
    pub fn finish(mut self) -> FeedStats {
        self.tx = None;
        let written = self.thread.take().and_then(|t| t.join().ok()).unwrap_or(0);
        FeedStats {
            written,
            dropped: self.dropped.load(Ordering::Relaxed),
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
            matches!(e, FeedError::Truncated { index: 1, bytes: 7 }),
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
}
