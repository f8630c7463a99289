//! The file under a recording, written so that it can always be ended: it
//! keeps [`RESERVE`] bytes allocated beyond the end of what it wrote
//! (`fallocate` with `FALLOC_FL_KEEP_SIZE`, the size unchanged), and a write
//! that cannot keep that reserve fails before writing anything. So on a
//! full disk the first failed write leaves the file whole up to its last
//! complete record, and the end of an MCAP file (data end, footer, magic:
//! [`ENDING_LEN`] bytes) fits in space the file already owns
//! ([`Ending::end_at`]).
//!
//! Where the file system has no `fallocate` (some network and FUSE file
//! systems) nothing is reserved: a full disk then may leave no room for the
//! ending, and the recorder says so.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::FileExt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Bytes kept allocated beyond what was written.
pub const RESERVE: u64 = 64 * 1024;
/// How far ahead of the need the allocation grows at once (fewer calls).
const STEP: u64 = 1 << 20;
/// Bytes of the summary-less MCAP ending: DataEnd (1 + 8 + 4), Footer
/// (1 + 8 + 8 + 8 + 4), magic (8).
pub const ENDING_LEN: u64 = 13 + 29 + 8;

/// What the writer and the file share: how far the file is written, and
/// whether writing has been stopped for good.
#[derive(Debug, Default)]
struct Shared {
    end: AtomicU64,
    stopped: AtomicBool,
    reserving: AtomicBool,
}

/// The file as the MCAP writer sees it.
#[derive(Debug)]
pub struct ReservedFile {
    file: File,
    pos: u64,
    allocated_to: u64,
    shared: Arc<Shared>,
}

/// The handle that ends the file at a record boundary.
#[derive(Debug)]
pub struct Ending {
    file: File,
    shared: Arc<Shared>,
}

impl ReservedFile {
    /// Wraps a new, empty `file` and reserves its first [`RESERVE`] bytes;
    /// also returns the handle that ends it. Fails when the reserve cannot
    /// be had for want of space.
    pub fn new(file: File) -> io::Result<(ReservedFile, Ending)> {
        let shared = Arc::new(Shared::default());
        let mut f = ReservedFile {
            file: file.try_clone()?,
            pos: 0,
            allocated_to: 0,
            shared: Arc::clone(&shared),
        };
        match allocate(&f.file, 0, RESERVE) {
            Ok(()) => {
                f.allocated_to = RESERVE;
                shared.reserving.store(true, Ordering::Relaxed);
            }
            Err(e) if unsupported(&e) => {}
            Err(e) => return Err(e),
        }
        Ok((f, Ending { file, shared }))
    }

    /// Makes sure `[pos, to + RESERVE)` is allocated.
    fn reserve_to(&mut self, to: u64) -> io::Result<()> {
        if !self.shared.reserving.load(Ordering::Relaxed) || to + RESERVE <= self.allocated_to {
            return Ok(());
        }
        let from = self.allocated_to;
        // A big step first; when that does not fit, exactly what is needed.
        allocate(&self.file, from, to + RESERVE + STEP - from)
            .or_else(|_| allocate(&self.file, from, to + RESERVE - from))?;
        self.allocated_to = to + RESERVE;
        Ok(())
    }
}

impl Write for ReservedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.shared.stopped.load(Ordering::Relaxed) {
            return Err(io::Error::other("the recording's file was ended"));
        }
        let to = self.pos + buf.len() as u64;
        // Refused whole, before a byte is written, when the reserve beyond
        // it cannot be kept.
        self.reserve_to(to)?;
        self.file.write_all(buf)?;
        self.pos = to;
        self.shared.end.fetch_max(to, Ordering::Relaxed);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for ReservedFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

impl Ending {
    /// How far the file is written (bytes from its start).
    pub fn written(&self) -> u64 {
        self.shared.end.load(Ordering::Relaxed)
    }

    /// Whether space beyond the written end is reserved.
    pub fn reserving(&self) -> bool {
        self.shared.reserving.load(Ordering::Relaxed)
    }

    /// Stops every further write through the [`ReservedFile`], then ends
    /// the file at `boundary` (the end of its last complete record): a
    /// DataEnd, a Footer without a summary section and the magic, and
    /// nothing after. MCAP readers open such a file and read it from its
    /// start (the PyPI reader does so by itself).
    pub fn end_at(&self, boundary: u64) -> io::Result<()> {
        self.shared.stopped.store(true, Ordering::Relaxed);
        let mut tail = Vec::with_capacity(ENDING_LEN as usize);
        // DataEnd: data_section_crc 0 (not computed).
        tail.push(mcap::records::op::DATA_END);
        tail.extend_from_slice(&4u64.to_le_bytes());
        tail.extend_from_slice(&0u32.to_le_bytes());
        // Footer: no summary section, no summary offsets, crc 0.
        tail.push(mcap::records::op::FOOTER);
        tail.extend_from_slice(&20u64.to_le_bytes());
        tail.extend_from_slice(&0u64.to_le_bytes());
        tail.extend_from_slice(&0u64.to_le_bytes());
        tail.extend_from_slice(&0u32.to_le_bytes());
        tail.extend_from_slice(mcap::MAGIC);
        debug_assert_eq!(tail.len() as u64, ENDING_LEN);
        self.file.write_all_at(&tail, boundary)?;
        self.file.set_len(boundary + ENDING_LEN)?;
        self.file.sync_all()
    }
}

fn allocate(file: &File, offset: u64, len: u64) -> io::Result<()> {
    let (Ok(offset), Ok(len)) = (libc::off_t::try_from(offset), libc::off_t::try_from(len)) else {
        return Err(io::Error::other(
            "recording larger than the file system allows",
        ));
    };
    // SAFETY: fallocate on a file descriptor this File owns; it changes
    // only the file's allocation (KEEP_SIZE: not its size).
    let r = unsafe { libc::fallocate(file.as_raw_fd(), libc::FALLOC_FL_KEEP_SIZE, offset, len) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The file system cannot reserve space (no `fallocate`, or not this mode).
fn unsupported(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EOPNOTSUPP | libc::ENOSYS))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ending_is_a_data_end_a_summaryless_footer_and_the_magic() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("x.mcap");
        let (mut f, end) = ReservedFile::new(File::create(&path).expect("create")).expect("wrap");
        f.write_all(b"0123456789").expect("write");
        assert_eq!(end.written(), 10);
        end.end_at(4).expect("end");
        assert!(f.write(b"more").is_err(), "no write after the end");
        let bytes = std::fs::read(&path).expect("read");
        assert_eq!(bytes.len() as u64, 4 + ENDING_LEN);
        assert_eq!(&bytes[..4], b"0123");
        assert_eq!(bytes[4], mcap::records::op::DATA_END);
        assert_eq!(bytes[17], mcap::records::op::FOOTER);
        assert_eq!(&bytes[bytes.len() - 8..], mcap::MAGIC);
    }
}
