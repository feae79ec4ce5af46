//! Random access to the input with a small read cache, so that probing every byte offset
//! while resyncing costs a memory access, not a system call.

use std::io::{self, Read, Seek, SeekFrom};

/// Size of the read cache.
const CACHE: usize = 256 * 1024;

/// The input file (or any `Read + Seek`), its length fixed when opened.
pub(crate) struct Source<R> {
    inner: R,
    len: u64,
    cache: Vec<u8>,
    cache_start: u64,
}

impl<R: Read + Seek> Source<R> {
    pub(crate) fn new(mut inner: R) -> io::Result<Self> {
        let len = inner.seek(SeekFrom::End(0))?;
        Ok(Source {
            inner,
            len,
            cache: Vec::new(),
            cache_start: 0,
        })
    }

    /// Whether an input whose length reads as 0 still yields a byte at its start: a device
    /// (`/dev/urandom`) or a `/proc` file, not an empty file. Reads one byte at most.
    pub(crate) fn yields_past_its_length(&mut self) -> io::Result<bool> {
        if self.len > 0 {
            return Ok(false);
        }
        self.inner.seek(SeekFrom::Start(0))?;
        let mut one = [0u8; 1];
        loop {
            match self.inner.read(&mut one) {
                Ok(n) => return Ok(n > 0),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(true),
                Err(e) => return Err(e),
            }
        }
    }

    /// The input's length in bytes.
    pub(crate) fn len(&self) -> u64 {
        self.len
    }

    /// Up to `n` bytes at `off` (fewer only at the end of the input); `n` is capped at a
    /// quarter of the cache.
    pub(crate) fn peek(&mut self, off: u64, n: usize) -> io::Result<&[u8]> {
        let n = n.min(CACHE / 4);
        let avail = self.len.saturating_sub(off).min(n as u64) as usize;
        let cached_end = self.cache_start + self.cache.len() as u64;
        if off < self.cache_start || off + avail as u64 > cached_end {
            self.fill(off)?;
        }
        let start = (off - self.cache_start) as usize;
        let end = (start + avail).min(self.cache.len());
        Ok(self.cache.get(start..end).unwrap_or(&[]))
    }

    fn fill(&mut self, off: u64) -> io::Result<()> {
        let want = self.len.saturating_sub(off).min(CACHE as u64) as usize;
        self.cache.clear();
        self.cache_start = off;
        self.inner.seek(SeekFrom::Start(off))?;
        (&mut self.inner)
            .take(want as u64)
            .read_to_end(&mut self.cache)?;
        Ok(())
    }

    /// Up to `n` (at most 64) bytes at `off`, read without replacing the cache: for a look
    /// far ahead (the start of the record after a candidate) in the middle of a scan.
    pub(crate) fn peek_aside(&mut self, off: u64, n: usize) -> io::Result<Vec<u8>> {
        let n = n.min(64);
        let avail = self.len.saturating_sub(off).min(n as u64) as usize;
        let cached_end = self.cache_start + self.cache.len() as u64;
        if off >= self.cache_start && off + avail as u64 <= cached_end {
            let start = (off - self.cache_start) as usize;
            return Ok(self.cache.get(start..start + avail).unwrap_or(&[]).to_vec());
        }
        let mut buf = Vec::with_capacity(avail);
        self.inner.seek(SeekFrom::Start(off))?;
        (&mut self.inner).take(avail as u64).read_to_end(&mut buf)?;
        Ok(buf)
    }

    /// Exactly `n` bytes at `off` into a new buffer. The caller has checked that they lie
    /// inside the input, so the allocation is bounded by the input's real size.
    pub(crate) fn read_vec(&mut self, off: u64, n: usize) -> io::Result<Vec<u8>> {
        if off.saturating_add(n as u64) > self.len {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "read past the end of the input",
            ));
        }
        if n <= CACHE / 4 {
            let s = self.peek(off, n)?;
            if s.len() == n {
                return Ok(s.to_vec());
            }
        }
        let mut buf = Vec::new();
        buf.try_reserve_exact(n)
            .map_err(|e| io::Error::new(io::ErrorKind::OutOfMemory, e.to_string()))?;
        self.inner.seek(SeekFrom::Start(off))?;
        (&mut self.inner).take(n as u64).read_to_end(&mut buf)?;
        if buf.len() != n {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the input got shorter while it was read",
            ));
        }
        Ok(buf)
    }
}
