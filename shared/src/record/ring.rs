//! The ring file of the flight recorder: a preallocated, memory-mapped
//! (`MAP_SHARED`), locked file of fixed-size slots that the loop fills with
//! a plain copy — no syscall, no allocation.
//!
//! The pages of a `MAP_SHARED` file mapping belong to the kernel's page
//! cache, so a process killed at any instant (`kill -9`) loses nothing it
//! had copied: the file keeps every record written up to the kill, and
//! `omm record recover` reads them back.
//!
//! Layout (little-endian):
//!
//! | offset | field | type | meaning |
//! |---|---|---|---|
//! | 0 | magic | `[u8; 8]` | `OMMRING1` |
//! | 8 | version | u32 | 1 |
//! | 12 | payload_size | u32 | bytes of one record |
//! | 16 | slot_size | u32 | `payload_size + 8` rounded up to 8 |
//! | 20 | _pad | u32 | 0 |
//! | 24 | len | u64 | slots |
//! | 32 | epoch_offset_ns | i64 | `CLOCK_REALTIME − CLOCK_MONOTONIC` at creation [ns] |
//! | 40 | pid | u64 | the writing process |
//! | 64 | type_name | `[u8; 64]` | the record type, NUL-padded (e.g. `omm::ControllerCycle.v1`) |
//! | 128 | head | u64 | seq of the last record written (0 = none), stored after the record |
//! | 4096 | slots | `len × slot_size` | record `s` (1, 2, …) in slot `(s − 1) % len` |
//!
//! A slot is the record's bytes (whose first 8 bytes are its seq, set by
//! [`RingWriter::push`]) followed by the CRC-32 of those bytes and 4 bytes
//! of padding. A record whose CRC or seq does not match is torn (the process
//! died while copying it) or was overwritten; readers skip it.

use super::PlainRecord;
use memmap2::MmapRaw;
use std::fs::OpenOptions;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;

/// Magic of a ring file.
pub const RING_MAGIC: [u8; 8] = *b"OMMRING1";
/// Bytes before the first slot.
pub const RING_HEADER_BYTES: usize = 4096;
const OFF_HEAD: usize = 128;
const OFF_TYPE: usize = 64;

/// A ring file mapped into memory.
#[derive(Debug)]
struct Map {
    raw: MmapRaw,
    path: PathBuf,
    len: u64,
    slot_size: usize,
    payload_size: usize,
    locked: bool,
}

// SAFETY: the mapping is plain shared memory; writers and readers follow the
// seq/CRC protocol above and never create references into it (only raw
// pointer copies), so sharing the pointer between threads is sound.
unsafe impl Send for Map {}
unsafe impl Sync for Map {}

impl Map {
    fn base(&self) -> *mut u8 {
        self.raw.as_mut_ptr()
    }

    fn head(&self) -> &AtomicU64 {
        // SAFETY: offset 128 is inside the 4096-byte header and 8-aligned
        // (the mapping is page aligned); AtomicU64 has the layout of u64.
        unsafe { &*(self.base().add(OFF_HEAD) as *const AtomicU64) }
    }

    fn slot(&self, seq: u64) -> *mut u8 {
        let i = ((seq - 1) % self.len) as usize;
        // SAFETY: i < len, the file holds len slots after the header.
        unsafe { self.base().add(RING_HEADER_BYTES + i * self.slot_size) }
    }
}

fn slot_size(payload: usize) -> usize {
    (payload + 8).div_ceil(8) * 8
}

/// Why a ring file cannot be created or opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RingError(pub String);

impl std::fmt::Display for RingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RingError {}

/// `CLOCK_REALTIME − CLOCK_MONOTONIC` now [ns]: add it to a monotonic stamp
/// to get Unix-epoch nanoseconds (MCAP `log_time`).
pub fn epoch_offset_ns() -> i64 {
    let mono = crate::ipc::monotonic_ns() as i128;
    let real = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    (real - mono) as i64
}

/// The loop's end of a ring: [`RingWriter::push`] copies one record.
#[derive(Debug)]
pub struct RingWriter<T: PlainRecord> {
    map: Arc<Map>,
    next: u64,
    _t: PhantomData<T>,
}

impl<T: PlainRecord> RingWriter<T> {
    /// Creates (or truncates) `path` with `len` slots for `T`, writes every
    /// page (so no page fault waits for the disk later) and locks the
    /// mapping in memory (`mlock`; a refusal is reported by
    /// [`RingWriter::locked`], the ring works anyway). Not real-time safe.
    pub fn create(path: &Path, len: u64) -> Result<Self, RingError> {
        let err = |e: std::io::Error| RingError(format!("{}: {e}", path.display()));
        if len == 0 {
            return Err(RingError(format!("{}: ring length 0", path.display())));
        }
        let payload = std::mem::size_of::<T>();
        let ss = slot_size(payload);
        let bytes = RING_HEADER_BYTES as u64 + len * ss as u64;
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(err)?;
        f.set_len(bytes).map_err(err)?;
        let raw = MmapRaw::map_raw(&f).map_err(err)?;
        // SAFETY: the mapping is `bytes` long and writable; nothing else
        // uses it yet. Zeroing every byte allocates the page-cache pages now.
        unsafe { std::ptr::write_bytes(raw.as_mut_ptr(), 0, bytes as usize) };
        // SAFETY: mlock on our own mapping.
        let locked =
            unsafe { libc::mlock(raw.as_mut_ptr() as *const libc::c_void, bytes as usize) } == 0;
        let mut hdr = [0u8; 128];
        hdr[..8].copy_from_slice(&RING_MAGIC);
        hdr[8..12].copy_from_slice(&1u32.to_le_bytes());
        hdr[12..16].copy_from_slice(&(payload as u32).to_le_bytes());
        hdr[16..20].copy_from_slice(&(ss as u32).to_le_bytes());
        hdr[24..32].copy_from_slice(&len.to_le_bytes());
        hdr[32..40].copy_from_slice(&epoch_offset_ns().to_le_bytes());
        hdr[40..48].copy_from_slice(&u64::from(std::process::id()).to_le_bytes());
        let name = T::TYPE_NAME.as_bytes();
        hdr[OFF_TYPE..OFF_TYPE + name.len().min(63)].copy_from_slice(&name[..name.len().min(63)]);
        // SAFETY: the header fits in the mapping.
        unsafe { std::ptr::copy_nonoverlapping(hdr.as_ptr(), raw.as_mut_ptr(), hdr.len()) };
        Ok(Self {
            map: Arc::new(Map {
                raw,
                path: path.to_path_buf(),
                len,
                slot_size: ss,
                payload_size: payload,
                locked,
            }),
            next: 1,
            _t: PhantomData,
        })
    }

    /// True when `mlock` succeeded.
    pub fn locked(&self) -> bool {
        self.map.locked
    }

    /// Slots.
    pub fn len(&self) -> u64 {
        self.map.len
    }

    /// Never true (a ring has at least one slot).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Bytes of the file.
    pub fn file_bytes(&self) -> u64 {
        RING_HEADER_BYTES as u64 + self.map.len * self.map.slot_size as u64
    }

    /// The seq the next [`RingWriter::push`] will give its record.
    #[inline]
    pub fn next_seq(&self) -> u64 {
        self.next
    }

    /// A reader of the same mapping (for the writer thread).
    pub fn reader(&self) -> RingReader<T> {
        RingReader {
            map: self.map.clone(),
            epoch_offset_ns: epoch_offset_ns_of(&self.map),
            _t: PhantomData,
        }
    }

    /// Copies `rec` into the next slot with its seq (the record's first 8
    /// bytes) and CRC, then publishes the seq in the header. Returns the seq.
    ///
    /// Real-time safe: a copy into locked memory, no syscall, no allocation.
    #[inline]
    pub fn push(&mut self, rec: &T) -> u64 {
        let seq = self.next;
        self.next += 1;
        let bytes = rec.as_bytes();
        let mut h = crc32fast::Hasher::new();
        h.update(&seq.to_le_bytes());
        h.update(&bytes[8..]);
        let crc = h.finalize();
        let slot = self.map.slot(seq);
        // SAFETY: the slot holds payload_size + 8 bytes; the payload is
        // `size_of::<T>() == payload_size` bytes.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), slot, bytes.len());
            std::ptr::copy_nonoverlapping(seq.to_le_bytes().as_ptr(), slot, 8);
            std::ptr::copy_nonoverlapping(crc.to_le_bytes().as_ptr(), slot.add(bytes.len()), 4);
        }
        fence(Ordering::Release);
        self.map.head().store(seq, Ordering::Release);
        seq
    }

    /// The ring file.
    pub fn path(&self) -> &Path {
        &self.map.path
    }
}

fn epoch_offset_ns_of(map: &Map) -> i64 {
    let mut b = [0u8; 8];
    // SAFETY: offset 32..40 is in the header.
    unsafe { std::ptr::copy_nonoverlapping(map.base().add(32), b.as_mut_ptr(), 8) };
    i64::from_le_bytes(b)
}

/// What reading one seq of a ring gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slot<T> {
    /// The record, intact.
    Ok(T),
    /// Not written yet (seq beyond the head).
    NotYet,
    /// Overwritten by a newer record (the reader fell a whole ring behind).
    Overwritten,
    /// The slot's CRC or seq does not match: a torn record.
    Torn,
}

/// A reader of a ring: the recorder's writer thread (same process) or
/// `omm record recover` (after the process died).
#[derive(Debug)]
pub struct RingReader<T: PlainRecord> {
    map: Arc<Map>,
    epoch_offset_ns: i64,
    _t: PhantomData<T>,
}

impl<T: PlainRecord> RingReader<T> {
    /// Opens a ring file written by [`RingWriter`] (of another, possibly
    /// dead, process) read-write-shared. The file must hold records of `T`.
    /// Not real-time safe.
    pub fn open(path: &Path) -> Result<Self, RingError> {
        let p = path.display();
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| RingError(format!("{p}: {e}")))?;
        let flen = f
            .metadata()
            .map_err(|e| RingError(format!("{p}: {e}")))?
            .len();
        if flen < RING_HEADER_BYTES as u64 {
            return Err(RingError(format!(
                "{p}: not an omm ring file ({flen} bytes, shorter than its {RING_HEADER_BYTES}-byte header)"
            )));
        }
        let raw = MmapRaw::map_raw(&f).map_err(|e| RingError(format!("{p}: {e}")))?;
        let mut hdr = [0u8; 128];
        // SAFETY: the file is at least the header long.
        unsafe { std::ptr::copy_nonoverlapping(raw.as_ptr(), hdr.as_mut_ptr(), 128) };
        if hdr[..8] != RING_MAGIC {
            return Err(RingError(format!("{p}: not an omm ring file (bad magic)")));
        }
        let u32_at = |o: usize| u32::from_le_bytes(hdr[o..o + 4].try_into().unwrap());
        let version = u32_at(8);
        if version != 1 {
            return Err(RingError(format!(
                "{p}: ring version {version}, this omm reads version 1"
            )));
        }
        let payload = u32_at(12) as usize;
        let ss = u32_at(16) as usize;
        let len = u64::from_le_bytes(hdr[24..32].try_into().unwrap());
        let name_end = hdr[OFF_TYPE..].iter().position(|&b| b == 0).unwrap_or(64);
        let name = String::from_utf8_lossy(&hdr[OFF_TYPE..OFF_TYPE + name_end]).to_string();
        if name != T::TYPE_NAME || payload != std::mem::size_of::<T>() || ss != slot_size(payload) {
            return Err(RingError(format!(
                "{p}: holds {name} records of {payload} bytes, expected {} of {} bytes",
                T::TYPE_NAME,
                std::mem::size_of::<T>()
            )));
        }
        let need = RING_HEADER_BYTES as u64 + len * ss as u64;
        if len == 0 || flen < need {
            return Err(RingError(format!(
                "{p}: truncated ring file: {flen} bytes, its header says {len} slots = {need} bytes"
            )));
        }
        let map = Arc::new(Map {
            raw,
            path: path.to_path_buf(),
            len,
            slot_size: ss,
            payload_size: payload,
            locked: false,
        });
        Ok(Self {
            epoch_offset_ns: epoch_offset_ns_of(&map),
            map,
            _t: PhantomData,
        })
    }

    /// Seq of the last record published (0 = none).
    pub fn head(&self) -> u64 {
        self.map.head().load(Ordering::Acquire)
    }

    /// Slots.
    pub fn len(&self) -> u64 {
        self.map.len
    }

    /// Never true.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// `CLOCK_REALTIME − CLOCK_MONOTONIC` of the writing process [ns].
    pub fn epoch_offset_ns(&self) -> i64 {
        self.epoch_offset_ns
    }

    /// The ring file.
    pub fn path(&self) -> &Path {
        &self.map.path
    }

    /// Reads record `seq`, checking its seq and CRC. A record written but
    /// not yet published in the head (the writer died between the two) is
    /// read like any other. Not real-time safe (but allocation-free).
    pub fn read(&self, seq: u64) -> Slot<T> {
        if seq == 0 {
            return Slot::NotYet;
        }
        let head = self.head();
        if seq > head + 1 {
            return Slot::NotYet;
        }
        if head >= self.map.len && seq <= head - self.map.len {
            return Slot::Overwritten;
        }
        let mut buf = T::zeroed();
        let mut crc = [0u8; 4];
        let slot = self.map.slot(seq);
        fence(Ordering::Acquire);
        // SAFETY: the slot holds payload_size + 4 readable bytes; `buf` is
        // a plain record of payload_size bytes (every bit pattern valid).
        unsafe {
            std::ptr::copy_nonoverlapping(
                slot,
                (&mut buf as *mut T).cast::<u8>(),
                self.map.payload_size,
            );
            std::ptr::copy_nonoverlapping(slot.add(self.map.payload_size), crc.as_mut_ptr(), 4);
        }
        fence(Ordering::Acquire);
        let head2 = self.head();
        if head2 >= self.map.len && seq <= head2 - self.map.len {
            return Slot::Overwritten;
        }
        let bytes = buf.as_bytes();
        let got = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        let mut h = crc32fast::Hasher::new();
        h.update(&bytes[..8]);
        h.update(&bytes[8..]);
        if got != seq || h.finalize() != u32::from_le_bytes(crc) {
            if seq == head + 1 {
                return Slot::NotYet;
            }
            return Slot::Torn;
        }
        Slot::Ok(buf)
    }

    /// The oldest seq still in the ring (1 before the ring wrapped).
    pub fn oldest(&self) -> u64 {
        let head = self.head();
        if head > self.map.len {
            head - self.map.len + 1
        } else {
            1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::PlantCycle;

    fn rec(v: u64) -> PlantCycle {
        let mut r = PlantCycle::zeroed();
        r.stamp_ns = v;
        r
    }

    #[test]
    fn records_read_back_torn_ones_are_detected_and_wrapping_loses_the_oldest() {
        let dir = std::env::temp_dir().join(format!("omm-ring-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.ring");
        let mut w = RingWriter::<PlantCycle>::create(&path, 4).unwrap();
        for v in 1..=3 {
            assert_eq!(w.push(&rec(v * 10)), v);
        }
        let r = RingReader::<PlantCycle>::open(&path).unwrap();
        assert_eq!(r.head(), 3);
        assert_eq!(
            r.read(2),
            Slot::Ok({
                let mut x = rec(20);
                x.seq = 2;
                x
            })
        );
        assert_eq!(r.read(4), Slot::NotYet);
        // A byte flipped inside record 2 (as if the writer died mid-copy).
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .unwrap();
        let m = MmapRaw::map_raw(&f).unwrap();
        let off = RING_HEADER_BYTES + slot_size(std::mem::size_of::<PlantCycle>()) + 40;
        // SAFETY: inside the file.
        unsafe { *m.as_mut_ptr().add(off) ^= 0xff };
        assert_eq!(r.read(2), Slot::Torn);
        assert!(matches!(r.read(3), Slot::Ok(_)));
        // Wrap: 4 slots, 7 records: 1..=3 are gone.
        for v in 4..=7 {
            w.push(&rec(v));
        }
        assert_eq!(r.oldest(), 4);
        assert_eq!(r.read(3), Slot::Overwritten);
        assert!(matches!(r.read(7), Slot::Ok(x) if x.stamp_ns == 7));
        // Another record type is refused with the file named.
        let e = RingReader::<crate::record::ControllerCycle>::open(&path).unwrap_err();
        assert!(
            e.0.contains("t.ring") && e.0.contains("omm::PlantCycle.v1"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
