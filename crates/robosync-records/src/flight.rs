//! The flight recorder: an MCAP recording written as the run goes, chunk by chunk, so that a
//! process killed at any instant (SIGKILL, the OOM killer, a panic) leaves a file that every
//! MCAP stream reader reads up to its last complete chunk; and [`recover`], which turns such
//! a file back into a complete, indexed recording.
//!
//! # What is on disk, and when
//!
//! ```text
//! magic "\x89MCAP0\r\n"   Header (profile "", library "robosync <version>")
//! Metadata "robosync"    version, scenario TOML, summary JSON (at the start: who is recording)
//! Schema, Channel …      each written the moment it is added, before any message of it
//! Chunk                  uncompressed records (messages) with their CRC-32, one per flush
//! Chunk …
//! Metadata "robosync"    at a clean end: the final summary (a node's counters and stop reason)
//! DataEnd, Footer, magic at a clean end only
//! ```
//!
//! Messages go into the open chunk, which lives in memory until [`FlightRecorder::flush`]
//! writes it as one `write` call (the caller flushes at least every second; a chunk that
//! reaches [`FLUSH_BYTES`] is written at once). So memory is bounded by one chunk whatever
//! the run's length, and a kill loses at most what the last flush had not written. The
//! stream has no summary and no index: those would have to grow with the run. [`recover`]
//! rebuilds them — from a cleanly finished file or a truncated one alike — and a node that
//! ends normally runs it on its own file (`robosync replay --recover` on a file a killed node
//! left).
//!
//! What a kill does not lose is in the operating system's page cache the moment `flush`
//! returns; a power cut loses what the kernel had not written back yet (the recorder does not
//! `fsync`, which could stall a control step for tens of milliseconds).
//!
//! Byte layout: the MCAP specification (records are `opcode u8, length u64 LE, content`;
//! strings `u32 LE length, UTF-8`; maps `u32 LE byte length, entries`), chunks with
//! compression `""`.

use crate::mcap::{write_atomically, RecordingError};
use robosync_scenario::Scenario;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The MCAP magic bytes, at both ends of a file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A chunk this large is written at once, bytes (memory is bounded by one chunk).
pub const FLUSH_BYTES: usize = 1 << 20;

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_METADATA: u8 = 0x0C;
const OP_DATA_END: u8 = 0x0F;

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

fn put_map(b: &mut Vec<u8>, m: &BTreeMap<String, String>) {
    let mut entries = Vec::new();
    for (k, v) in m {
        put_str(&mut entries, k);
        put_str(&mut entries, v);
    }
    b.extend_from_slice(&(entries.len() as u32).to_le_bytes());
    b.extend_from_slice(&entries);
}

fn record(out: &mut Vec<u8>, op: u8, content: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(content.len() as u64).to_le_bytes());
    out.extend_from_slice(content);
}

/// An MCAP recording written as it goes (see the [module docs](self)).
pub struct FlightRecorder<W: Write> {
    out: W,
    /// Records of the open chunk.
    chunk: Vec<u8>,
    /// Log times of the open chunk's first and last messages, ns.
    chunk_times: Option<(u64, u64)>,
    schemas: BTreeMap<String, u16>,
    channels: u16,
    sequence: u32,
    /// Bytes written to `out` so far.
    written: u64,
    /// Messages written so far (in chunks on `out` or in the open one).
    messages: u64,
}

impl<W: Write> std::fmt::Debug for FlightRecorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightRecorder")
            .field("written", &self.written)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl FlightRecorder<fs::File> {
    /// A flight recording at `path` (created, or truncated when it exists).
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(|source| RecordingError::Io {
                action: "creating",
                path: parent.to_path_buf(),
                source,
            })?;
        }
        let f = fs::File::create(path).map_err(|source| RecordingError::Io {
            action: "creating",
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(f)
    }
}

impl<W: Write> FlightRecorder<W> {
    /// A recording on `out`: the magic and the header are written at once.
    pub fn new(out: W) -> Result<Self, RecordingError> {
        let mut r = Self {
            out,
            chunk: Vec::new(),
            chunk_times: None,
            schemas: BTreeMap::new(),
            channels: 0,
            sequence: 0,
            written: 0,
            messages: 0,
        };
        let mut b = MAGIC.to_vec();
        let mut header = Vec::new();
        put_str(&mut header, "");
        put_str(
            &mut header,
            &format!("robosync {}", env!("CARGO_PKG_VERSION")),
        );
        record(&mut b, OP_HEADER, &header);
        r.emit(&b)?;
        Ok(r)
    }

    fn emit(&mut self, bytes: &[u8]) -> Result<(), RecordingError> {
        let io = |source| RecordingError::Io {
            action: "writing",
            path: PathBuf::from("the flight recording"),
            source,
        };
        self.out.write_all(bytes).map_err(io)?;
        self.out.flush().map_err(io)?;
        self.written += bytes.len() as u64;
        Ok(())
    }

    fn schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16, RecordingError> {
        if let Some(&id) = self.schemas.get(name) {
            return Ok(id);
        }
        let id = self.schemas.len() as u16 + 1;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        put_str(&mut c, name);
        put_str(&mut c, encoding);
        c.extend_from_slice(&(data.len() as u32).to_le_bytes());
        c.extend_from_slice(data);
        let mut b = Vec::new();
        record(&mut b, OP_SCHEMA, &c);
        self.emit(&b)?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    fn channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        encoding: &str,
    ) -> Result<u16, RecordingError> {
        let id = self.channels + 1;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        c.extend_from_slice(&schema_id.to_le_bytes());
        put_str(&mut c, topic);
        put_str(&mut c, encoding);
        put_map(&mut c, &BTreeMap::new());
        let mut b = Vec::new();
        record(&mut b, OP_CHANNEL, &c);
        self.emit(&b)?;
        self.channels = id;
        Ok(id)
    }

    /// A channel of JSON messages described by a JSON schema named `schema_name`.
    pub fn json_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &Value,
    ) -> Result<u16, RecordingError> {
        let data = serde_json::to_vec(schema)?;
        let sid = self.schema(schema_name, "jsonschema", &data)?;
        self.channel(sid, topic, "json")
    }

    /// A channel of ROS 2 messages in CDR, with the `.msg` definition of `ros_type`.
    pub fn ros2_channel(
        &mut self,
        topic: &str,
        ros_type: &str,
        definition: &str,
    ) -> Result<u16, RecordingError> {
        let sid = self.schema(ros_type, "ros2msg", definition.as_bytes())?;
        self.channel(sid, topic, "cdr")
    }

    /// One message on `channel` at log time `log_time_ns`, into the open chunk (written at
    /// once when the chunk reaches [`FLUSH_BYTES`]).
    pub fn write(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        self.sequence = self.sequence.wrapping_add(1);
        let mut c = Vec::with_capacity(22 + data.len());
        c.extend_from_slice(&channel.to_le_bytes());
        c.extend_from_slice(&self.sequence.to_le_bytes());
        c.extend_from_slice(&log_time_ns.to_le_bytes());
        c.extend_from_slice(&log_time_ns.to_le_bytes());
        c.extend_from_slice(data);
        record(&mut self.chunk, OP_MESSAGE, &c);
        self.chunk_times = Some(match self.chunk_times {
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
            None => (log_time_ns, log_time_ns),
        });
        self.messages += 1;
        if self.chunk.len() >= FLUSH_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// One JSON message.
    pub fn write_json(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        value: &Value,
    ) -> Result<(), RecordingError> {
        let data = serde_json::to_vec(value)?;
        self.write(channel, log_time_ns, &data)
    }

    /// A metadata record (after the open chunk, which is written first).
    pub fn metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        self.flush()?;
        let mut c = Vec::new();
        put_str(&mut c, name);
        put_map(&mut c, entries);
        let mut b = Vec::new();
        record(&mut b, OP_METADATA, &c);
        self.emit(&b)
    }

    /// The `robosync` metadata record: version, scenario TOML and summary JSON (the last one
    /// in a file is the one readers take).
    pub fn run_metadata(
        &mut self,
        scenario: &Scenario,
        summary: &Value,
    ) -> Result<(), RecordingError> {
        let toml = scenario
            .to_toml()
            .map_err(|e| RecordingError::NotARecording(format!("encoding the scenario: {e}")))?;
        let mut m = BTreeMap::new();
        m.insert("version".into(), env!("CARGO_PKG_VERSION").into());
        m.insert("scenario_toml".into(), toml);
        m.insert("summary_json".into(), serde_json::to_string(summary)?);
        self.metadata("robosync", &m)
    }

    /// Writes the open chunk (if it holds a message) in one `write` and flushes the output.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        let Some((start, end)) = self.chunk_times.take() else {
            return Ok(());
        };
        let records = std::mem::take(&mut self.chunk);
        let mut c = Vec::with_capacity(records.len() + 40);
        c.extend_from_slice(&start.to_le_bytes());
        c.extend_from_slice(&end.to_le_bytes());
        c.extend_from_slice(&(records.len() as u64).to_le_bytes());
        c.extend_from_slice(&crc32fast::hash(&records).to_le_bytes());
        put_str(&mut c, "");
        c.extend_from_slice(&(records.len() as u64).to_le_bytes());
        c.extend_from_slice(&records);
        let mut b = Vec::with_capacity(c.len() + 9);
        record(&mut b, OP_CHUNK, &c);
        self.emit(&b)?;
        // Keep the allocation for the next chunk.
        self.chunk = records;
        self.chunk.clear();
        Ok(())
    }

    /// Bytes written to the output so far (the open chunk not included).
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Bytes of the open chunk, not yet written.
    pub fn buffered(&self) -> usize {
        self.chunk.len()
    }

    /// Messages recorded so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the open chunk, the data end and the footer (no summary: [`recover`] makes
    /// one); the recording is complete.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.flush()?;
        let mut b = Vec::new();
        record(&mut b, OP_DATA_END, &0u32.to_le_bytes());
        record(&mut b, OP_FOOTER, &[0u8; 20]);
        b.extend_from_slice(MAGIC);
        self.emit(&b)?;
        Ok(self.out)
    }
}

/// What [`recover`] found in a recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Recovered {
    /// Messages kept (every message of every complete chunk).
    pub messages: u64,
    /// Channels.
    pub channels: usize,
    /// Log time of the last message kept, s (`None` without messages).
    pub last_s: Option<f64>,
    /// Whether the file ended cleanly (a footer and the closing magic); false for the file of
    /// a process that was killed.
    pub complete: bool,
    /// Bytes at the end that held no complete record (an unfinished chunk), dropped.
    pub dropped_bytes: u64,
}

/// Reads every complete record of `bytes` — an MCAP file, finished or cut off anywhere — and
/// writes them to `output` as a complete recording with its summary and index (atomically:
/// `output` may be the input's own path). The `robosync` metadata is kept (the last one).
pub fn recover(bytes: &[u8], output: &Path) -> Result<Recovered, RecordingError> {
    use ::mcap::read::{LinearReader, Options};
    use ::mcap::records::Record;
    let complete = bytes.len() >= 16 && bytes.ends_with(MAGIC) && bytes.starts_with(MAGIC);
    if !bytes.starts_with(MAGIC) {
        return Err(RecordingError::NotARecording(
            "not an MCAP file: it does not start with the MCAP magic bytes".into(),
        ));
    }
    // The valid prefix: every whole record; a chunk cut off at the end is dropped.
    let prefix = &bytes[..whole_records_end(bytes)];
    let mut meta: Vec<::mcap::records::Metadata> = Vec::new();
    for rec in LinearReader::new_with_options(prefix, Options::IgnoreEndMagic.into())? {
        match rec {
            Ok(Record::Metadata(m)) => meta.push(m),
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let mut messages = 0u64;
    let mut last_ns: Option<u64> = None;
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    write_atomically(output, |rec| {
        for m in &meta {
            rec.metadata(&m.name, m.metadata.clone())?;
        }
        let stream =
            ::mcap::MessageStream::new_with_options(prefix, Options::IgnoreEndMagic.into())?;
        for m in stream {
            let Ok(m) = m else { break };
            let id = match channels.get(&m.channel.id) {
                Some(&id) => id,
                None => {
                    let id = match &m.channel.schema {
                        Some(s) if s.encoding == "jsonschema" => {
                            let schema: Value = serde_json::from_slice(&s.data)?;
                            rec.json_channel(&m.channel.topic, &s.name, &schema)?
                        }
                        Some(s) => rec.ros2_channel(
                            &m.channel.topic,
                            &s.name,
                            &String::from_utf8_lossy(&s.data),
                        )?,
                        None => rec.json_channel(&m.channel.topic, "", &Value::Null)?,
                    };
                    channels.insert(m.channel.id, id);
                    id
                }
            };
            rec.write(id, m.log_time, &m.data)?;
            messages += 1;
            last_ns = Some(last_ns.map_or(m.log_time, |t| t.max(m.log_time)));
        }
        Ok(())
    })?;
    Ok(Recovered {
        messages,
        channels: channels.len(),
        last_s: last_ns.map(|t| t as f64 * 1e-9),
        complete,
        dropped_bytes: (bytes.len() - prefix.len()).saturating_sub(if complete {
            MAGIC.len()
        } else {
            0
        }) as u64,
    })
}

/// Hands every message of the complete records of `bytes` (an MCAP file, finished or cut off
/// anywhere) to `f` with its topic and log time, in file order; how many there were.
pub fn for_each_message(
    bytes: &[u8],
    mut f: impl FnMut(&str, u64, &[u8]) -> Result<(), RecordingError>,
) -> Result<u64, RecordingError> {
    use ::mcap::read::Options;
    if !bytes.starts_with(MAGIC) {
        return Err(RecordingError::NotARecording(
            "not an MCAP file: it does not start with the MCAP magic bytes".into(),
        ));
    }
    let prefix = &bytes[..whole_records_end(bytes)];
    let mut n = 0;
    for m in ::mcap::MessageStream::new_with_options(prefix, Options::IgnoreEndMagic.into())? {
        let Ok(m) = m else { break };
        f(&m.channel.topic, m.log_time, &m.data)?;
        n += 1;
    }
    Ok(n)
}

/// The length of the magic and every whole record after it (a record is whole when its
/// opcode, its length and all of its content are there).
fn whole_records_end(bytes: &[u8]) -> usize {
    if !bytes.starts_with(MAGIC) {
        return 0;
    }
    let mut at = MAGIC.len();
    while let Some(head) = bytes.get(at..at + 9) {
        let mut len = [0u8; 8];
        len.copy_from_slice(&head[1..9]);
        let Some(next) = usize::try_from(u64::from_le_bytes(len))
            .ok()
            .and_then(|n| (at + 9).checked_add(n))
            .filter(|&n| n <= bytes.len())
        else {
            break;
        };
        at = next;
    }
    at
}

/// [`recover`] of the file at `input` into `output`.
pub fn recover_file(input: &Path, output: &Path) -> Result<Recovered, RecordingError> {
    let bytes = fs::read(input).map_err(|source| RecordingError::Io {
        action: "reading",
        path: input.to_path_buf(),
        source,
    })?;
    recover(&bytes, output)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;
    use serde_json::json;

    /// A recording of `chunks` chunks of 10 messages each on two channels, flushed after
    /// each; its bytes and the length after each chunk.
    fn recording(chunks: u64) -> (Vec<u8>, Vec<usize>) {
        let mut r = FlightRecorder::new(Vec::new()).unwrap();
        let mut m = BTreeMap::new();
        m.insert(
            "summary_json".to_string(),
            "{\"node\":\"leader\"}".to_string(),
        );
        r.metadata("robosync", &m).unwrap();
        let a = r
            .json_channel("/a", "robosync.A", &json!({"type": "object"}))
            .unwrap();
        let b = r.ros2_channel("/b", "std_msgs/msg/Empty", "").unwrap();
        let mut ends = Vec::new();
        for c in 0..chunks {
            for k in 0..10u64 {
                let t = (c * 10 + k) * 1_000_000;
                r.write_json(a, t, &json!({"k": k})).unwrap();
                r.write(b, t, &[1, 2, 3]).unwrap();
            }
            r.flush().unwrap();
            ends.push(r.written() as usize);
        }
        (r.out.clone(), ends)
    }

    #[test]
    fn a_file_cut_anywhere_recovers_every_message_of_its_complete_chunks() {
        let dir = std::env::temp_dir().join(format!("robosync-flight-{}", std::process::id()));
        let (bytes, ends) = recording(4);
        let out = dir.join("recovered.mcap");
        // Every cut near a chunk's end, and every 13th byte in between.
        let near = |c: usize| ends.iter().any(|&e| c.abs_diff(e) <= 2);
        for cut in ((ends[0] - 40)..bytes.len()).filter(|&c| near(c) || c % 13 == 0) {
            let r = recover(&bytes[..cut], &out).unwrap();
            let whole = ends.iter().filter(|&&e| e <= cut).count() as u64;
            assert_eq!(r.messages, 20 * whole, "cut at {cut}");
            assert!(!r.complete);
            let back = crate::mcap::read_recording(&fs::read(&out).unwrap()).unwrap();
            let n: u64 = back.channels.iter().map(|c| c.messages).sum();
            assert_eq!(n, 20 * whole);
        }
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_finished_file_is_complete_and_its_recovery_has_a_summary_and_the_metadata() {
        let dir = std::env::temp_dir().join(format!("robosync-flight-f-{}", std::process::id()));
        let mut r = FlightRecorder::new(Vec::new()).unwrap();
        let a = r
            .json_channel("/a", "robosync.A", &json!({"type": "object"}))
            .unwrap();
        for k in 0..5u64 {
            r.write_json(a, k * 1_000_000_000, &json!({"k": k}))
                .unwrap();
        }
        let mut m = BTreeMap::new();
        m.insert("summary_json".to_string(), "{\"stop\":1}".to_string());
        r.metadata("robosync", &m).unwrap();
        let bytes = r.finish().unwrap();
        // Every MCAP reader reads the stream as it is.
        let n = ::mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(n, 5);
        let out = dir.join("done.mcap");
        let rec = recover(&bytes, &out).unwrap();
        assert!(rec.complete);
        assert_eq!((rec.messages, rec.channels, rec.dropped_bytes), (5, 1, 0));
        assert_eq!(rec.last_s, Some(4.0));
        let fixed = fs::read(&out).unwrap();
        let summary = ::mcap::Summary::read(&fixed).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().message_count, 5);
        assert!(!summary.chunk_indexes.is_empty());
        let back = crate::mcap::read_recording(&fixed).unwrap();
        assert_eq!(back.summary, Some(json!({"stop": 1})));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn memory_is_one_chunk_however_long_the_run() {
        let mut r = FlightRecorder::new(std::io::sink()).unwrap();
        let a = r
            .json_channel("/a", "robosync.A", &json!({"type": "object"}))
            .unwrap();
        let payload = vec![b'x'; 1000];
        for k in 0..20_000u64 {
            r.write(a, k, &payload).unwrap();
            assert!(r.buffered() < FLUSH_BYTES + 2000);
        }
        assert!(r.written() > 19_000_000);
    }

    #[test]
    fn not_an_mcap_file_is_an_error() {
        let out =
            std::env::temp_dir().join(format!("robosync-flight-never-{}.mcap", std::process::id()));
        assert!(recover(b"hello, world", &out).is_err());
        assert!(!out.exists());
    }
}
