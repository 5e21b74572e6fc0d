//! The MCAP side of the flight recorder: the writer thread that drains the
//! rings into `record.mcap` as the run goes, the tolerant reader (a file cut
//! short by a crash reads up to its last complete chunk), and the recovery
//! that completes such a file from the rings.
//!
//! Messages are CDR (`ros2msg` schemas, see [`super`]), in zstd-compressed
//! chunks; `log_time` and `publish_time` are Unix-epoch ns (the record's
//! monotonic stamp plus the ring's `epoch_offset_ns`). The run's
//! configuration and scenario are in the metadata record `omm.run` and as
//! attachments, written (and flushed to disk) before the first message.
//!
//! Not real-time: none of this runs on the loop thread.

use super::ring::{RingReader, Slot};
use super::PlainRecord;
use mcap::records::{MessageHeader, Metadata, Record};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// CDR encapsulation header: little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Name of the metadata record that describes the run.
pub const RUN_METADATA: &str = "omm.run";
/// Uncompressed bytes per MCAP chunk.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// A channel of a record file: a ring's record type on its topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    /// Topic.
    pub topic: String,
    /// ros2msg schema name.
    pub schema_name: String,
    /// ros2msg definition.
    pub schema: String,
    /// Record type name.
    pub type_name: String,
}

impl ChannelSpec {
    /// The channel of records `T`.
    pub fn of<T: PlainRecord>() -> Self {
        Self {
            topic: T::TOPIC.into(),
            schema_name: T::SCHEMA_NAME.into(),
            schema: T::SCHEMA.into(),
            type_name: T::TYPE_NAME.into(),
        }
    }
}

/// What describes a run inside its record: metadata and attachments.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunInfo {
    /// Key/value pairs of the `omm.run` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Attachments: (name, media type, bytes).
    pub attachments: Vec<(String, String, Vec<u8>)>,
}

fn mcap_err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("{}: {e}", path.display())
}

/// An MCAP record file being written.
pub struct RecordWriter {
    w: Writer<BufWriter<File>>,
    path: PathBuf,
    channels: Vec<(String, u16)>,
    buf: Vec<u8>,
    messages: u64,
}

impl std::fmt::Debug for RecordWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordWriter")
            .field("path", &self.path)
            .finish()
    }
}

impl RecordWriter {
    /// Creates `path` with `channels`, writes `info` and flushes it to disk.
    pub fn create(path: &Path, channels: &[ChannelSpec], info: &RunInfo) -> Result<Self, String> {
        let f = File::create(path).map_err(|e| mcap_err(path, e))?;
        let mut w = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            // Compress on the writer thread itself: mcap's default (a zstd
            // worker per physical CPU) spawned threads with 8 MiB stacks and
            // ~49 MB of job buffers, resident and locked under mlockall,
            // that the scheduler could put on the loop's core. One thread
            // compresses 1 kHz of records (≈ 0.7 MB/s) with room to spare.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("ros2")
            .library(concat!("omm ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(f))
            .map_err(|e| mcap_err(path, e))?;
        let mut ids = Vec::new();
        for c in channels {
            let sid = w
                .add_schema(&c.schema_name, "ros2msg", c.schema.as_bytes())
                .map_err(|e| mcap_err(path, e))?;
            let mut meta = BTreeMap::new();
            meta.insert("omm_type".to_string(), c.type_name.clone());
            let cid = w
                .add_channel(sid, &c.topic, "cdr", &meta)
                .map_err(|e| mcap_err(path, e))?;
            ids.push((c.topic.clone(), cid));
        }
        w.write_metadata(&Metadata {
            name: RUN_METADATA.into(),
            metadata: info.metadata.clone(),
        })
        .map_err(|e| mcap_err(path, e))?;
        for (name, media, data) in &info.attachments {
            w.attach(&Attachment {
                log_time: 0,
                create_time: 0,
                name: name.clone(),
                media_type: media.clone(),
                data: Cow::Borrowed(data),
            })
            .map_err(|e| mcap_err(path, e))?;
        }
        w.flush().map_err(|e| mcap_err(path, e))?;
        Ok(Self {
            w,
            path: path.to_path_buf(),
            channels: ids,
            buf: Vec::with_capacity(16 * 1024),
            messages: 0,
        })
    }

    /// Index of `topic` among the channels given at creation.
    pub fn channel(&self, topic: &str) -> Option<usize> {
        self.channels.iter().position(|(t, _)| t == topic)
    }

    /// Appends one record (its raw bytes) on channel `ch` at Unix-epoch `log_time`.
    pub fn write(&mut self, ch: usize, log_time: u64, record: &[u8]) -> Result<(), String> {
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_LE);
        self.buf.extend_from_slice(record);
        let seq = u64::from_le_bytes(record[..8].try_into().unwrap_or([0; 8]));
        self.w
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: self.channels[ch].1,
                    sequence: seq as u32,
                    log_time,
                    publish_time: log_time,
                },
                &self.buf,
            )
            .map_err(|e| mcap_err(&self.path, e))?;
        self.messages += 1;
        Ok(())
    }

    /// Ends the current chunk and writes it out: the file reads back up to here.
    pub fn flush(&mut self) -> Result<(), String> {
        self.w.flush().map_err(|e| mcap_err(&self.path, e))
    }

    /// Writes the summary and footer, syncs the file.
    pub fn finish(mut self) -> Result<u64, String> {
        self.w.finish().map_err(|e| mcap_err(&self.path, e))?;
        let f = self
            .w
            .into_inner()
            .into_inner()
            .map_err(|e| mcap_err(&self.path, e.error()))?;
        f.sync_all().map_err(|e| mcap_err(&self.path, e))?;
        Ok(self.messages)
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }
}

/// One message read back.
#[derive(Debug, Clone, Copy)]
pub struct Msg<'a> {
    /// Its topic.
    pub topic: &'a str,
    /// Unix-epoch ns.
    pub log_time: u64,
    /// The record's bytes (CDR header removed).
    pub record: &'a [u8],
}

/// What a read found besides the messages.
#[derive(Debug, Clone, Default)]
pub struct ReadInfo {
    /// The run description.
    pub run: RunInfo,
    /// Topic → type name of each channel.
    pub channels: BTreeMap<String, String>,
    /// Messages read.
    pub messages: u64,
    /// The file ended with its summary and footer.
    pub complete: bool,
    /// Why the read stopped early (truncation of a killed writer, or
    /// damage), if it did.
    pub cut_short: Option<String>,
    /// The read stopped at damage, not at a crash's cut: a chunk failed its
    /// CRC, or a file that has its end magic (its writer finished) could not
    /// be read to its end. The messages after the damage are lost;
    /// `omm record recover` cannot bring them back.
    pub damaged: bool,
}

/// The records of an MCAP file in order, chunks unpacked (what
/// `mcap::read::ChunkFlattener` yields), read so that damage ends the read
/// before any record of the damaged chunk: a crash leaves no end magic (not
/// required here), and a chunk whose bytes changed on disk fails its CRC,
/// which the writer always stores, before its records are yielded.
/// `ChunkFlattener` checks a chunk's CRC only after yielding its records
/// (its options do not offer the sans-io reader's prevalidation), hence
/// this loop, the one of `ChunkFlattener` with that option set.
struct Flattened<'a> {
    buf: &'a [u8],
    reader: mcap::sans_io::LinearReader,
}

impl<'a> Flattened<'a> {
    fn new(buf: &'a [u8]) -> Self {
        let opts = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true);
        Self {
            buf,
            reader: mcap::sans_io::LinearReader::new_with_options(opts),
        }
    }
}

impl Iterator for Flattened<'_> {
    type Item = Result<Record<'static>, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::LinearReadEvent;
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    return Some(mcap::parse_record(opcode, data).map(Record::into_owned));
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

/// Reads `path`, calling `on_msg` for each message of a channel whose type
/// is known to the caller (checked by `on_msg`). A file cut short by a
/// crash (no footer, a partial chunk) is read up to its last complete
/// record and `cut_short` says so; a file that is not MCAP, or not an omm
/// record, is an error naming the file and the problem.
pub fn read_record(
    path: &Path,
    on_msg: impl FnMut(Msg<'_>) -> Result<(), String>,
) -> Result<ReadInfo, String> {
    read_record_with(path, |_| {}, on_msg)
}

/// [`read_record`], calling `on_run` with the run description as soon as
/// it is read (before the first message of a file written by [`Recorder`]).
pub fn read_record_with(
    path: &Path,
    mut on_run: impl FnMut(&RunInfo),
    mut on_msg: impl FnMut(Msg<'_>) -> Result<(), String>,
) -> Result<ReadInfo, String> {
    let p = path.display();
    let f = File::open(path).map_err(|e| format!("{p}: {e}"))?;
    let len = f.metadata().map_err(|e| format!("{p}: {e}"))?.len();
    if len < 8 {
        return Err(format!("{p}: not an MCAP file ({len} bytes, no magic)"));
    }
    // SAFETY: a read-only map of a file nobody truncates while we read
    // (a recording being written only grows).
    let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| format!("{p}: {e}"))?;
    if map[..8] != mcap::MAGIC[..] {
        return Err(format!("{p}: not an MCAP file (bad magic)"));
    }
    let complete = map.len() >= 16 && map[map.len() - 8..] == mcap::MAGIC[..];
    let reader = Flattened::new(&map);
    let mut info = ReadInfo::default();
    let mut chans: BTreeMap<u16, String> = BTreeMap::new();
    let mut saw_end = false;
    for rec in reader {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                info.damaged = complete || matches!(e, mcap::McapError::BadChunkCrc { .. });
                info.cut_short = Some(if info.damaged {
                    format!("is damaged after {} messages ({e})", info.messages)
                } else {
                    format!(
                        "ends in a damaged or unfinished record after {} messages ({e})",
                        info.messages
                    )
                });
                break;
            }
        };
        match rec {
            Record::Channel(c) => {
                info.channels.insert(
                    c.topic.clone(),
                    c.metadata.get("omm_type").cloned().unwrap_or_default(),
                );
                chans.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let Some(topic) = chans.get(&header.channel_id) else {
                    return Err(format!(
                        "{p}: message {} on unknown channel {}",
                        info.messages, header.channel_id
                    ));
                };
                if data.len() < 12 || data[..2] != CDR_LE[..2] {
                    return Err(format!(
                        "{p}: message {} on {topic} is not little-endian CDR",
                        info.messages
                    ));
                }
                on_msg(Msg {
                    topic,
                    log_time: header.log_time,
                    record: &data[4..],
                })
                .map_err(|e| format!("{p}: {e}"))?;
                info.messages += 1;
            }
            Record::Metadata(m) if m.name == RUN_METADATA => {
                info.run.metadata = m.metadata;
                on_run(&info.run);
            }
            Record::Attachment { header, data, .. } => {
                info.run
                    .attachments
                    .push((header.name, header.media_type, data.into_owned()))
            }
            Record::DataEnd(_) => {
                saw_end = true;
                break;
            }
            _ => {}
        }
    }
    info.complete = complete && saw_end && info.cut_short.is_none();
    if !info.complete && info.cut_short.is_none() {
        info.cut_short = Some(format!(
            "has no summary and footer (its writer did not finish) after {} messages",
            info.messages
        ));
    }
    if info.run.metadata.is_empty() {
        return Err(format!(
            "{p}: an MCAP file, but not an omm record (no '{RUN_METADATA}' metadata)"
        ));
    }
    Ok(info)
}

/// A ring drained into a channel: anything that yields the records after a seq.
pub trait RingSource: Send {
    /// The channel.
    fn spec(&self) -> ChannelSpec;
    /// Seq of the last record published.
    fn head(&self) -> u64;
    /// The oldest seq still in the ring.
    fn oldest(&self) -> u64;
    /// Record `seq`: its bytes and monotonic stamp into `out`, or why not.
    fn read_into(&self, seq: u64, out: &mut Vec<u8>) -> SlotState;
    /// `CLOCK_REALTIME − CLOCK_MONOTONIC` of the writer [ns].
    fn epoch_offset_ns(&self) -> i64;
    /// The ring file.
    fn path(&self) -> PathBuf;
}

/// [`Slot`] without the record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotState {
    /// Read into the buffer; the monotonic stamp of the record [ns].
    Ok(u64),
    /// Not written yet.
    NotYet,
    /// Overwritten.
    Overwritten,
    /// Torn.
    Torn,
}

/// A record type's monotonic stamp (the `log_time` before the epoch offset).
pub trait Stamped: PlainRecord {
    /// `CLOCK_MONOTONIC` [ns] of the record.
    fn stamp_ns(&self) -> u64;
}

impl<T: Stamped> RingSource for RingReader<T> {
    fn spec(&self) -> ChannelSpec {
        ChannelSpec::of::<T>()
    }
    fn head(&self) -> u64 {
        RingReader::head(self)
    }
    fn oldest(&self) -> u64 {
        RingReader::oldest(self)
    }
    fn read_into(&self, seq: u64, out: &mut Vec<u8>) -> SlotState {
        match self.read(seq) {
            Slot::Ok(r) => {
                out.clear();
                out.extend_from_slice(r.as_bytes());
                SlotState::Ok(r.stamp_ns())
            }
            Slot::NotYet => SlotState::NotYet,
            Slot::Overwritten => SlotState::Overwritten,
            Slot::Torn => SlotState::Torn,
        }
    }
    fn epoch_offset_ns(&self) -> i64 {
        RingReader::epoch_offset_ns(self)
    }
    fn path(&self) -> PathBuf {
        RingReader::path(self).to_path_buf()
    }
}

/// Counts of one ring's drain.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DrainStats {
    /// Records written to the MCAP file.
    pub written: u64,
    /// Records lost: overwritten before they were drained.
    pub lost: u64,
    /// Torn records skipped.
    pub torn: u64,
    /// Seq of the last record written.
    pub last_seq: u64,
}

/// Writes every record of `src` after `after` that is published (and the
/// one after the head, if it is intact) to `w`; `on_record` sees each one.
fn drain(
    src: &dyn RingSource,
    ch: usize,
    w: &mut RecordWriter,
    st: &mut DrainStats,
    buf: &mut Vec<u8>,
    on_record: &mut dyn FnMut(usize, &[u8]),
    include_unpublished: bool,
) -> Result<(), String> {
    let head = src.head();
    let last = if include_unpublished { head + 1 } else { head };
    let mut seq = st.last_seq + 1;
    let oldest = src.oldest();
    if seq < oldest {
        st.lost += oldest - seq;
        seq = oldest;
    }
    let off = src.epoch_offset_ns();
    while seq <= last {
        match src.read_into(seq, buf) {
            SlotState::Ok(stamp) => {
                let t = (stamp as i128 + off as i128).max(0) as u64;
                w.write(ch, t, buf)?;
                on_record(ch, buf);
                st.written += 1;
                st.last_seq = seq;
            }
            SlotState::NotYet => break,
            SlotState::Overwritten => {
                st.lost += 1;
                st.last_seq = seq;
            }
            SlotState::Torn => {
                if seq > head {
                    break;
                }
                st.torn += 1;
                st.last_seq = seq;
            }
        }
        seq += 1;
    }
    Ok(())
}

/// What the writer thread did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecorderReport {
    /// The MCAP file.
    pub file: String,
    /// Per channel (topic order as given).
    pub channels: Vec<(String, DrainStats)>,
    /// Bytes of the finished file.
    pub bytes: u64,
    /// The first error, if writing failed (the ring still holds the records:
    /// `omm record recover` can complete the file).
    pub error: Option<String>,
}

/// What the writer thread calls with each record written: (channel index, bytes).
pub type OnRecord = Box<dyn FnMut(usize, &[u8]) + Send>;

/// Drains the rings into the MCAP file every `poll` and finishes a chunk
/// every `flush_every`, on its own (non-real-time) thread.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<RecorderReport>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").finish()
    }
}

/// How the writer thread runs.
#[derive(Debug, Clone, Copy)]
pub struct RecorderTiming {
    /// Drain the rings this often.
    pub poll: Duration,
    /// End a chunk (write it out) at least this often.
    pub flush_every: Duration,
}

impl Default for RecorderTiming {
    fn default() -> Self {
        Self {
            poll: Duration::from_millis(10),
            flush_every: Duration::from_secs(1),
        }
    }
}

impl Recorder {
    /// Creates the MCAP file (with `info`) and starts the writer thread over
    /// `rings`. `on_record(channel index, bytes)` sees every record written
    /// (the controller derives `trajectory.csv` from it). Not real-time safe.
    pub fn start(
        mcap_path: &Path,
        rings: Vec<Box<dyn RingSource>>,
        info: &RunInfo,
        timing: RecorderTiming,
        mut on_record: OnRecord,
    ) -> Result<Self, String> {
        let specs: Vec<ChannelSpec> = rings.iter().map(|r| r.spec()).collect();
        let mut w = RecordWriter::create(mcap_path, &specs, info)?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let file = mcap_path.display().to_string();
        let handle = std::thread::Builder::new()
            .name("omm-recorder".into())
            .spawn(move || {
                let mut stats = vec![DrainStats::default(); rings.len()];
                let mut buf = Vec::with_capacity(16 * 1024);
                let mut last_flush = std::time::Instant::now();
                let mut error = None;
                loop {
                    let stopping = stop2.load(Ordering::Acquire);
                    for (i, r) in rings.iter().enumerate() {
                        if error.is_none() {
                            if let Err(e) = drain(
                                r.as_ref(),
                                i,
                                &mut w,
                                &mut stats[i],
                                &mut buf,
                                &mut *on_record,
                                stopping,
                            ) {
                                error = Some(e);
                            }
                        }
                    }
                    if stopping {
                        break;
                    }
                    if error.is_none() && last_flush.elapsed() >= timing.flush_every {
                        if let Err(e) = w.flush() {
                            error = Some(e);
                        }
                        last_flush = std::time::Instant::now();
                    }
                    std::thread::sleep(timing.poll);
                }
                let path = PathBuf::from(&file);
                if error.is_none() {
                    if let Err(e) = w.finish() {
                        error = Some(e);
                    }
                }
                RecorderReport {
                    bytes: std::fs::metadata(&path).map_or(0, |m| m.len()),
                    file,
                    channels: rings.iter().map(|r| r.spec().topic).zip(stats).collect(),
                    error,
                }
            })
            .map_err(|e| format!("cannot start the recorder thread: {e}"))?;
        Ok(Self {
            stop,
            handle: Some(handle),
        })
    }

    /// Drains what is left, finishes the file and joins the thread.
    pub fn finish(mut self) -> RecorderReport {
        self.stop.store(true, Ordering::Release);
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(r)) => r,
            _ => RecorderReport {
                error: Some("the recorder thread panicked".into()),
                ..RecorderReport::default()
            },
        }
    }
}

/// What [`recover`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecoverReport {
    /// The MCAP file.
    pub file: String,
    /// The file was already complete and the rings held nothing newer: unchanged.
    pub already_complete: bool,
    /// Messages taken from the existing file.
    pub from_file: u64,
    /// Per ring: records appended from it.
    pub from_rings: Vec<(String, DrainStats)>,
    /// Why the existing file was cut short.
    pub was_cut_short: Option<String>,
}

/// Completes `mcap_path` from `rings`: keeps every message of the existing
/// file (up to its last complete chunk), appends each ring's records after
/// the last seq the file holds on its channel, and writes the summary and
/// footer (into a temporary file renamed over the original). Idempotent: a
/// complete file with nothing newer in the rings is left as it is.
pub fn recover(mcap_path: &Path, rings: Vec<Box<dyn RingSource>>) -> Result<RecoverReport, String> {
    let mut last: BTreeMap<String, u64> = BTreeMap::new();
    let probe = read_record(mcap_path, |m| {
        let s = u64::from_le_bytes(m.record[..8].try_into().unwrap());
        let e = last.entry(m.topic.to_string()).or_insert(0);
        *e = (*e).max(s);
        Ok(())
    })?;
    let newer = rings.iter().any(|r| {
        let l = last.get(&r.spec().topic).copied().unwrap_or(0);
        let mut b = Vec::new();
        r.head() > l || matches!(r.read_into(l + 1, &mut b), SlotState::Ok(_))
    });
    let mut report = RecoverReport {
        file: mcap_path.display().to_string(),
        was_cut_short: probe.cut_short.clone(),
        ..RecoverReport::default()
    };
    if probe.complete && !newer {
        report.already_complete = true;
        report.from_file = probe.messages;
        return Ok(report);
    }
    let tmp = mcap_path.with_extension("mcap.recovering");
    let mut specs: Vec<ChannelSpec> = rings.iter().map(|r| r.spec()).collect();
    for (topic, ty) in &probe.channels {
        if !specs.iter().any(|s| &s.topic == topic) {
            return Err(format!(
                "{}: channel {topic} ({ty}) has no ring to recover with",
                mcap_path.display()
            ));
        }
    }
    specs.sort_by_key(|s| {
        probe
            .channels
            .keys()
            .position(|t| t == &s.topic)
            .unwrap_or(usize::MAX)
    });
    let mut w = RecordWriter::create(&tmp, &specs, &probe.run)?;
    let mut copied = 0u64;
    let mut copy_err = None;
    let info = read_record(mcap_path, |m| {
        if copy_err.is_some() {
            return Ok(());
        }
        if let Some(ch) = w.channel(m.topic) {
            if let Err(e) = w.write(ch, m.log_time, m.record) {
                copy_err = Some(e);
            }
            copied += 1;
        }
        Ok(())
    })?;
    if let Some(e) = copy_err {
        return Err(e);
    }
    report.from_file = copied;
    debug_assert_eq!(info.messages, probe.messages);
    let mut buf = Vec::new();
    for r in &rings {
        let topic = r.spec().topic;
        let ch = w.channel(&topic).expect("registered above");
        let mut st = DrainStats {
            last_seq: last.get(&topic).copied().unwrap_or(0),
            ..DrainStats::default()
        };
        let before = st.last_seq;
        drain(
            r.as_ref(),
            ch,
            &mut w,
            &mut st,
            &mut buf,
            &mut |_, _| {},
            true,
        )?;
        if st.written == 0 {
            st.last_seq = before;
        }
        report.from_rings.push((topic, st));
    }
    w.finish()?;
    std::fs::rename(&tmp, mcap_path).map_err(|e| mcap_err(mcap_path, e))?;
    Ok(report)
}
