//! A log file that is a valid MCAP file at every moment of its writing.
//!
//! The MCAP specification's advice for crash safety is to close chunks often and to keep a file
//! readable without its summary. [`CrashSafeFile`] goes one step further: whenever the writer
//! flushes (a chunk closed, every `flush_every` frames), what it wrote since the last flush is
//! written in one system call together with a provisional end — a `DataEnd` record and a
//! `Footer` with no summary (`summary_start = 0`), then the end magic. A process killed at any
//! instant (SIGKILL, a power cut after the page cache is written) leaves at its path a complete
//! MCAP file of every chunk closed so far, which any MCAP reader opens: without a summary, a
//! reader reads it linearly. The next flush writes over the provisional end;
//! [`CrashSafeFile::complete`] writes the real summary and footer in its place.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};

/// The provisional end: `DataEnd { crc: 0 }`, `Footer { 0, 0, 0 }`, the magic (41 bytes).
fn provisional_end() -> Vec<u8> {
    let mut end = Vec::with_capacity(41);
    end.push(0x0f); // DataEnd
    end.extend_from_slice(&4u64.to_le_bytes());
    end.extend_from_slice(&0u32.to_le_bytes()); // data section CRC not computed
    end.push(0x02); // Footer
    end.extend_from_slice(&20u64.to_le_bytes());
    end.extend_from_slice(&[0; 20]); // no summary, no summary offsets, no CRC
    end.extend_from_slice(b"\x89MCAP0\r\n");
    end
}

/// A file written through a buffer of everything since the last flush (seeks are served inside
/// it), each flush appending the buffer and a provisional end in one write.
#[derive(Debug)]
pub struct CrashSafeFile {
    file: File,
    /// Bytes of the log in the file (the provisional end after them is not counted).
    base: u64,
    /// What was written since the last flush.
    pending: Vec<u8>,
    /// The writer's position, from the file's start.
    cursor: u64,
}

impl CrashSafeFile {
    /// Writes to `file` from its start (it is truncated).
    ///
    /// # Errors
    /// The file cannot be truncated.
    pub fn new(file: File) -> io::Result<Self> {
        file.set_len(0)?;
        Ok(Self { file, base: 0, pending: Vec::new(), cursor: 0 })
    }

    fn write_at_base(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.file.seek(SeekFrom::Start(self.base))?;
        self.file.write_all(bytes)
    }

    /// Writes what is pending without a provisional end (the writer has written its summary and
    /// footer), trims the file to the log, and syncs it.
    ///
    /// # Errors
    /// The file's error.
    pub fn complete(&mut self) -> io::Result<()> {
        let pending = std::mem::take(&mut self.pending);
        self.write_at_base(&pending)?;
        self.base += pending.len() as u64;
        self.file.set_len(self.base)?;
        self.file.sync_all()
    }
}

impl Write for CrashSafeFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let at = usize::try_from(self.cursor - self.base).map_err(io::Error::other)?;
        let end = at + buf.len();
        if self.pending.len() < end {
            self.pending.resize(end, 0);
        }
        self.pending[at..end].copy_from_slice(buf);
        self.cursor += buf.len() as u64;
        Ok(buf.len())
    }

    /// Appends what was written since the last flush and a provisional end, in one write.
    fn flush(&mut self) -> io::Result<()> {
        let mut out = std::mem::take(&mut self.pending);
        let logged = out.len() as u64;
        out.extend_from_slice(&provisional_end());
        self.write_at_base(&out)?;
        self.file.flush()?;
        self.base += logged;
        self.cursor = self.cursor.max(self.base);
        Ok(())
    }
}

impl Seek for CrashSafeFile {
    /// Within what was written since the last flush (a chunk's header is filled in after its
    /// records); not before it: that part is in the file.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let end = self.base + self.pending.len() as u64;
        let target = match pos {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => end.checked_add_signed(d),
            SeekFrom::Current(d) => self.cursor.checked_add_signed(d),
        };
        match target {
            Some(t) if t >= self.base && t <= end => {
                self.cursor = t;
                Ok(t)
            }
            _ => {
                Err(io::Error::new(io::ErrorKind::InvalidInput, "seek outside the unflushed part of the log"))
            }
        }
    }
}
