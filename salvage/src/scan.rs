//! The salvaging scanner: a linear read of every record that still parses, resyncing past
//! whatever does not.

use std::borrow::Cow;
use std::collections::{HashMap, HashSet, VecDeque};
use std::fmt::Display;
use std::fs::File;
use std::io::{self, Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{self, op, MessageHeader, Metadata};
use mcap::{Attachment, Channel, Message, Schema};

use crate::parse::{chunk_head, parse_body, Body, ChunkHead, Cur, PErr};
use crate::source::Source;
use crate::{RecoverReport, SalvageError};

/// The largest record body that is ever loaded into memory (1 GiB). A longer record that is
/// still plausible is counted as lost.
pub const MAX_RECORD_LEN: u64 = 1 << 30;

/// The largest uncompressed chunk that is ever decompressed (1 GiB). Decompression is
/// bounded by `min(uncompressed_size, MAX_CHUNK_UNCOMPRESSED)` and fails, never panics, when
/// the output would be longer.
pub const MAX_CHUNK_UNCOMPRESSED: u64 = 1 << 30;

/// How many errors a report keeps (it counts them all in `errors_total`).
pub const MAX_REPORTED_ERRORS: usize = 20;

/// How much of a candidate record is read to check its header fields before its whole body.
const PREFIX: usize = 4096;

/// One salvaged record. Schemas come before the channels that use them, and channels
/// before their first message.
#[derive(Debug)]
pub enum Salvaged {
    /// A schema (its original id is kept).
    Schema(Arc<Schema<'static>>),
    /// A channel (its original id is kept), with its schema if that was salvaged.
    Channel(Arc<Channel<'static>>),
    /// A message, with its channel.
    Message(Message<'static>),
    /// A metadata record.
    Metadata(Metadata),
    /// An attachment.
    Attachment(Attachment<'static>),
}

/// A salvaged record and where it came from.
#[derive(Debug)]
pub struct SalvagedItem {
    /// File offset of the top-level record it was read from (for a record inside a chunk,
    /// the chunk's offset).
    pub offset: u64,
    /// Whether a CRC covered its bytes: a chunk or attachment whose stored CRC was non-zero
    /// and matched, or a schema/channel from a CRC-checked summary. Top-level records and
    /// records of chunks without a CRC are unverified: they parsed cleanly, but MCAP has no
    /// checksum of their own to prove their bytes unchanged.
    pub verified: bool,
    /// The record.
    pub record: Salvaged,
}

/// A record inside a chunk, or a top-level schema/channel/message.
enum Inner {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel(records::Channel),
    Message {
        header: MessageHeader,
        data: Vec<u8>,
    },
}

/// A record that was read cleanly at some offset.
enum Accepted {
    Header(String),
    TopLevel(Inner),
    Chunk {
        inner: Vec<Inner>,
        verified: bool,
        inner_error: Option<String>,
    },
    MessageIndex {
        channel_id: u16,
        entries: u64,
    },
    Metadata(Metadata),
    Attachment(Attachment<'static>, bool),
    Private(u8),
    /// Summary and index records (their opcode): nothing to salvage.
    Other(u8),
}

enum Outcome {
    Accept(u64, Accepted),
    /// A chunk whose header and extent are plausible but whose body is unreadable.
    LostChunk(u64, String),
    Reject(Cow<'static, str>),
}

impl Outcome {
    /// A rejection for a fixed reason.
    fn reject(why: &'static str) -> Self {
        Outcome::Reject(Cow::Borrowed(why))
    }
}

/// A step of [`Salvager::try_record`]: `Ok(Err(outcome))` settles the candidate record
/// with that outcome (the later steps are skipped); `Err` is an I/O error reading the input.
type Step<T> = io::Result<Result<T, Outcome>>;

/// A candidate record whose extent and opcode passed [`Salvager::candidate`]: what the
/// later steps of [`Salvager::try_record`] check it by.
struct Candidate {
    /// Opcode, a known one (0x01..=0x0F).
    opcode: u8,
    /// Declared body length (bytes).
    rec_len: u64,
    /// `rec_len` as a `usize`.
    rl: usize,
    /// File offset of the body (just after the 9-byte record header).
    body_off: u64,
    /// File offset just past the body (inside the file, or at its end).
    end: u64,
    /// Read inside an unreadable stretch: the stricter checks apply.
    resync: bool,
}

/// Message Index records after a chunk: whose they are.
#[derive(Default)]
struct Group {
    /// The chunk they index was not salvaged.
    lost: bool,
    /// That lost chunk was already counted.
    has_chunk: bool,
    channels: HashSet<u16>,
    entries: u64,
}

struct FallbackSchema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

/// Reads a (possibly broken) MCAP file linearly and yields every record that can be
/// salvaged, in file order, as an iterator of [`SalvagedItem`]s. It never panics on any
/// input and allocates at most what the file really holds (bounded by
/// [`MAX_RECORD_LEN`] / [`MAX_CHUNK_UNCOMPRESSED`]). Unreadable bytes are skipped by
/// scanning forward, byte by byte, to the next offset where a record parses cleanly.
///
/// The iterator's `Err` items are I/O errors reading the input (after one, it ends).
/// Everything about the file's damage goes into [`Salvager::report`], complete once the
/// iterator is exhausted.
pub struct Salvager<R> {
    src: Source<R>,
    path: PathBuf,
    pos: u64,
    done: bool,
    /// Start of the unreadable stretch being skipped, and why it was unreadable.
    bad: Option<(u64, Cow<'static, str>)>,
    queue: VecDeque<SalvagedItem>,
    schemas: HashMap<u16, Arc<Schema<'static>>>,
    channels: HashMap<u16, Arc<Channel<'static>>>,
    emitted_schemas: HashSet<u16>,
    emitted_channels: HashSet<u16>,
    fallback_schemas: HashMap<u16, FallbackSchema>,
    fallback_channels: HashMap<u16, records::Channel>,
    group: Group,
    /// Top-level messages salvaged since the last good chunk (they may be the messages of
    /// a chunk whose header was lost, which its message indexes then count).
    pending_toplevel: u64,
    summary_stats: Option<(u64, u32)>,
    /// The file has chunks: then schema, channel and message records are only ever inside
    /// them, and a resync never takes one at top level (inside compressed data, literal
    /// copies of records would be found).
    chunked: bool,
    /// A Data End record was read: the data section is complete up to it.
    saw_data_end: bool,
    /// Offset of a chunk recovered whole although its length ran past the end of the file.
    recovered_cut_chunk: Option<u64>,
    profile: Option<String>,
    report: RecoverReport,
}

impl Salvager<File> {
    /// Opens `path` for salvaging. It must be a regular file ([`dexrig_files::open_regular`]:
    /// a FIFO, a device such as `/dev/urandom`, or a directory is refused at once, without
    /// blocking; their length cannot be known, and the scanner reads by offset).
    ///
    /// # Errors
    /// [`SalvageError::Open`] if it cannot be opened or is not a regular file (the cause
    /// says which), [`SalvageError::NotMcap`] if it does not start with the MCAP magic,
    /// [`SalvageError::Read`] on a read error.
    pub fn open(path: &Path) -> Result<Self, SalvageError> {
        let file =
            dexrig_files::open_regular(path, "the recording").map_err(|e| SalvageError::Open {
                path: path.to_path_buf(),
                cause: open_cause(e),
            })?;
        Salvager::new(file, path)
    }
}

/// The cause of a [`dexrig_files::FileError`] from opening the input, without the path
/// (which [`SalvageError::Open`] names itself).
fn open_cause(e: dexrig_files::FileError) -> io::Error {
    match e {
        dexrig_files::FileError::Io { cause, .. } => cause,
        dexrig_files::FileError::NotRegular { what, kind, .. } => io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{what} must be a regular file, but this is {kind}"),
        ),
        other => io::Error::other(other.to_string()),
    }
}

impl<R: Read + Seek> Salvager<R> {
    /// Salvages from `reader`; `path` names it in errors. A file that is empty or ends
    /// inside the magic is an MCAP file that holds nothing.
    ///
    /// # Errors
    /// [`SalvageError::NotMcap`] if it does not start with the MCAP magic,
    /// [`SalvageError::Read`] on a read error, or for an input whose size reads as 0 but
    /// that yields bytes (a device opened by the caller: not "empty").
    pub fn new(reader: R, path: impl Into<PathBuf>) -> Result<Self, SalvageError> {
        let path = path.into();
        let read_err = |cause| SalvageError::Read {
            path: path.clone(),
            cause,
        };
        let mut src = Source::new(reader).map_err(read_err)?;
        if src.yields_past_its_length().map_err(read_err)? {
            return Err(read_err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "its size reads as 0 bytes but it yields data: not a regular file \
                 (a device or a pipe), so it cannot be read by offset",
            )));
        }
        let len = src.len();
        let head = src.peek(0, 8).map_err(read_err)?.to_vec();
        let n = head.len();
        let is_prefix = head.get(..) == mcap::MAGIC.get(..n);
        let mut damaged_magic = false;
        if !is_prefix {
            // Damaged magic: still an MCAP file if most of the magic is there, or it ends
            // with the magic, or a Header record follows.
            let matching = head.iter().zip(mcap::MAGIC).filter(|(a, b)| a == b).count();
            let tail_magic =
                len >= 16 && src.peek_aside(len - 8, 8).map_err(read_err)? == mcap::MAGIC;
            damaged_magic = n == 8 && (matching >= 5 || tail_magic || header_at_8(&mut src));
            if !damaged_magic {
                return Err(SalvageError::NotMcap { path });
            }
        }
        let mut s = Salvager {
            src,
            path,
            pos: n as u64,
            done: false,
            bad: None,
            queue: VecDeque::new(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            emitted_schemas: HashSet::new(),
            emitted_channels: HashSet::new(),
            fallback_schemas: HashMap::new(),
            fallback_channels: HashMap::new(),
            group: Group {
                lost: true,
                ..Group::default()
            },
            pending_toplevel: 0,
            summary_stats: None,
            chunked: false,
            saw_data_end: false,
            recovered_cut_chunk: None,
            profile: None,
            report: RecoverReport {
                bytes_total: len,
                ..RecoverReport::default()
            },
        };
        if damaged_magic {
            s.report.bytes_lost += 8;
            s.report.messages_lost_is_lower_bound = true;
            s.note(0, "the MCAP magic at the start is damaged");
        }
        if n < 8 {
            if n == 0 {
                s.note(0, "the file is empty");
            } else {
                s.bad = Some((0, Cow::Borrowed("the file ends inside the MCAP magic")));
            }
            s.pos = len;
            return Ok(s);
        }
        if let Err(source) = s.read_summary().and_then(|()| s.read_profile()) {
            return Err(SalvageError::Read {
                path: s.path,
                cause: source,
            });
        }
        Ok(s)
    }

    /// The profile of the input's Header record (`ros2`, …), if it was readable.
    pub fn profile(&self) -> Option<&str> {
        self.profile.as_deref()
    }

    /// The counts so far; final once the iterator has returned `None`.
    pub fn report(&self) -> &RecoverReport {
        &self.report
    }

    fn note(&mut self, offset: u64, msg: impl Display) {
        self.report.errors_total += 1;
        if self.report.errors.len() < MAX_REPORTED_ERRORS {
            self.report.errors.push(format!("offset {offset}: {msg}"));
        }
    }

    fn read_profile(&mut self) -> io::Result<()> {
        let head = self.src.peek(8, 9)?;
        let Some((&opcode, len)) = head.split_first() else {
            return Ok(());
        };
        let Ok(len) = <[u8; 8]>::try_from(len) else {
            return Ok(());
        };
        let len = u64::from_le_bytes(len);
        if opcode != op::HEADER || len > PREFIX as u64 || 17 + len > self.src.len() {
            return Ok(());
        }
        let body = self.src.peek(17, len as usize)?.to_vec();
        if let Ok(Body::Header { profile }) = parse_body(op::HEADER, &body, len as usize, false) {
            self.profile = Some(profile);
        }
        Ok(())
    }

    /// Reads the footer and, when it is intact, the summary's schemas, channels and
    /// statistics (channels there stand in for Channel records lost from the data section).
    fn read_summary(&mut self) -> io::Result<()> {
        let len = self.src.len();
        if len < 8 + 9 + 37 {
            return Ok(());
        }
        let footer_pos = len - 37;
        let tail = self.src.peek_aside(footer_pos, 37)?;
        if tail.len() != 37
            || tail.get(29..) != Some(mcap::MAGIC)
            || tail.first() != Some(&op::FOOTER)
            || le_u64(&tail, 1) != Some(20)
        {
            return Ok(());
        }
        let (Some(ss), Some(sos), Some(crc)) =
            (le_u64(&tail, 9), le_u64(&tail, 17), le_u32(&tail, 25))
        else {
            return Ok(());
        };
        let in_file = |o: u64| (8..=footer_pos).contains(&o);
        let ok = (ss == 0 || in_file(ss)) && (sos == 0 || (in_file(sos) && sos >= ss));
        if !ok {
            self.note(
                footer_pos,
                "the footer points outside the file; summary ignored",
            );
            return Ok(());
        }
        if ss != 0 && crc != 0 {
            let computed = self.crc_range(ss, footer_pos + 9 + 16)?;
            if computed != crc {
                self.note(
                    footer_pos,
                    format!("summary crc mismatch (stored {crc:08x}, computed {computed:08x}); summary ignored"),
                );
                return Ok(());
            }
        }
        self.report.had_summary = true;
        if ss == 0 {
            return Ok(());
        }
        let stop = if sos != 0 { sos } else { footer_pos };
        let mut p = ss;
        while p + 9 <= stop {
            let h = self.src.peek_aside(p, 9)?;
            let (Some(&opcode), Some(rec_len)) = (h.first(), le_u64(&h, 1)) else {
                break;
            };
            if rec_len > stop - p - 9 || rec_len > MAX_RECORD_LEN {
                break;
            }
            let body = self.src.read_vec(p + 9, rec_len as usize)?;
            match parse_body(opcode, &body, body.len(), false) {
                Ok(Body::Schema {
                    id,
                    name,
                    encoding,
                    data,
                }) if id != 0 => {
                    self.fallback_schemas.entry(id).or_insert(FallbackSchema {
                        name,
                        encoding,
                        data: data.to_vec(),
                    });
                }
                Ok(Body::Channel(c)) => {
                    self.fallback_channels.entry(c.id).or_insert(c);
                }
                Ok(Body::Statistics {
                    message_count,
                    chunk_count,
                }) => {
                    self.summary_stats = Some((message_count, chunk_count));
                    self.chunked |= chunk_count > 0;
                }
                Ok(Body::Index) if opcode == op::CHUNK_INDEX => self.chunked = true,
                Ok(_) => {}
                Err(_) => break,
            }
            p += 9 + rec_len;
        }
        Ok(())
    }

    fn crc_range(&mut self, from: u64, to: u64) -> io::Result<u32> {
        let mut h = crc32fast::Hasher::new();
        let mut p = from;
        while p < to {
            let n = (to - p).min(1 << 20) as usize;
            let buf = self.src.read_vec(p, n)?;
            h.update(&buf);
            p += n as u64;
        }
        Ok(h.finalize())
    }

    /// Whether a record (or the end of the file, or the trailing magic) plausibly starts at
    /// `q`: the check that a candidate record really ended where it says. `strong`, for
    /// records with no structure of their own to check their length against (messages,
    /// private records): the next record's length must fit in the file too, unless it is a
    /// message or chunk the file was cut inside.
    fn next_plausible(&mut self, q: u64, strong: bool) -> io::Result<bool> {
        let len = self.src.len();
        if q >= len {
            return Ok(q == len);
        }
        let h = self.src.peek_aside(q, 9)?;
        let Some(&first) = h.first() else {
            return Ok(false);
        };
        if mcap::MAGIC.starts_with(&h[..h.len().min(8)]) {
            return Ok(true);
        }
        let fits = le_u64(&h, 1).map(|l| l <= len - q - 9);
        if (op::HEADER..=op::DATA_END).contains(&first) {
            // Without `strong`, its length may run past the end: the file may be cut
            // inside it.
            return Ok(!strong
                || match fits {
                    None => true,
                    Some(fits) => fits || first == op::MESSAGE || first == op::CHUNK,
                });
        }
        if first >= 0x80 {
            return Ok(fits == Some(true));
        }
        Ok(false)
    }

    fn step(&mut self) -> io::Result<()> {
        let len = self.src.len();
        let pos = self.pos;
        if pos >= len {
            self.end_of_input();
            return Ok(());
        }
        let mut head = [0u8; 9];
        let got = {
            let h = self.src.peek(pos, 9)?;
            head[..h.len()].copy_from_slice(h);
            h.len()
        };
        if got >= 8 && head[..8] == *mcap::MAGIC {
            self.close_bad(pos);
            self.pos = pos + 8;
            return Ok(());
        }
        if got < 9 {
            if self.bad.is_none() {
                self.bad = Some((pos, Cow::Borrowed("the file ends inside a record header")));
            }
            self.pos = len;
            return Ok(());
        }
        let opcode = head[0];
        let mut l = [0u8; 8];
        l.copy_from_slice(&head[1..9]);
        let rec_len = u64::from_le_bytes(l);
        let resync = self.bad.is_some();
        if resync && !self.resync_opcode(opcode) {
            self.pos = pos + 1;
            return Ok(());
        }
        match self.try_record(pos, opcode, rec_len, resync)? {
            Outcome::Accept(end, acc) => self.commit(pos, end, acc),
            Outcome::LostChunk(end, why) => self.lose_chunk(pos, end, why),
            Outcome::Reject(why) => {
                if self.bad.is_none() {
                    self.bad = Some((pos, why));
                }
                self.pos = pos + 1;
            }
        }
        Ok(())
    }

    /// Whether a record with this opcode may end a resync.
    fn resync_opcode(&self, opcode: u8) -> bool {
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => !self.chunked,
            o => (op::HEADER..=op::DATA_END).contains(&o),
        }
    }

    /// The records still readable in a chunk cut off by the end of the file (the one a
    /// killed writer was in): decompressed as far as its bytes go. They are unverified.
    fn salvage_cut_chunk(&mut self, pos: u64, rec_len: u64) -> io::Result<()> {
        let len = self.src.len();
        let body_off = pos + 9;
        let prefix = self
            .src
            .peek(body_off, PREFIX.min((len - body_off) as usize))?
            .to_vec();
        let mut c = Cur::new(&prefix, prefix.len());
        let Ok(head) = chunk_head(&mut c) else {
            return Ok(());
        };
        if !matches!(head.compression.as_str(), "" | "zstd" | "lz4") {
            return Ok(());
        }
        // A chunk header, not some other record's bytes: its lengths agree, or they are all
        // still the placeholder of a writer that died inside the chunk.
        let consistent = rec_len.checked_sub(c.pos() as u64) == Some(head.records_len)
            && (!head.compression.is_empty() || head.records_len == head.uncompressed_size);
        let placeholder = rec_len == u64::MAX
            && head.records_len == u64::MAX
            && head.uncompressed_size == u64::MAX;
        let records_off = body_off + c.pos() as u64;
        let n = head.records_len.min(len - records_off).min(MAX_RECORD_LEN);
        let data = match self.src.read_vec(records_off, n as usize) {
            Ok(d) => d,
            Err(e) if e.kind() == io::ErrorKind::OutOfMemory => {
                if consistent || placeholder {
                    self.count_cut_chunk_lost();
                }
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let limit = head.uncompressed_size.min(MAX_CHUNK_UNCOMPRESSED) as usize;
        let out = match head.compression.as_str() {
            "" => {
                let mut d = data;
                d.truncate(limit);
                d
            }
            "zstd" => zstd_decode(&data, limit, true).unwrap_or_default(),
            _ => lz4_decode(&data, limit, true).unwrap_or_default(),
        };
        let (inner, inner_error) = parse_chunk_records(&out);
        // A chunk whose length field alone is corrupt decompresses to its declared size and
        // matches its CRC: then it is recovered whole, and verified.
        let verified = head.uncompressed_crc != 0
            && out.len() as u64 == head.uncompressed_size
            && inner_error.is_none()
            && crc32fast::hash(&out) == head.uncompressed_crc;
        if !verified && !consistent && !placeholder {
            return Ok(());
        }
        self.chunked = true;
        if verified {
            self.close_group();
            self.group.lost = false;
            self.pending_toplevel = 0;
            self.report.chunks_recovered += 1;
            self.recovered_cut_chunk = Some(pos);
        } else {
            self.count_cut_chunk_lost();
        }
        let (mut kept, mut unknown) = (0u64, 0u64);
        for i in inner {
            let is_message = matches!(i, Inner::Message { .. });
            if !self.take_inner(pos, i, verified) {
                unknown += 1;
            } else if is_message {
                kept += 1;
            }
        }
        self.report.messages_lost += unknown;
        if !verified {
            // Its message indexes, if they follow, count these too.
            self.pending_toplevel += kept + unknown;
        }
        let unknown = if unknown > 0 {
            format!(", {unknown} more on unknown channels")
        } else {
            String::new()
        };
        let what = if verified {
            "chunk length runs past the end of the file, but its records are whole (crc ok)"
        } else {
            "chunk cut off by the end of the file"
        };
        self.note(
            pos,
            format!("{what}: {kept} messages read from the {n} bytes there{unknown}"),
        );
        Ok(())
    }

    fn count_cut_chunk_lost(&mut self) {
        self.close_group();
        self.group.lost = true;
        self.group.has_chunk = true;
        self.report.chunks_lost += 1;
    }

    /// Reads the candidate record at file offset `pos` (opcode `opcode`, declared body
    /// length `rec_len` bytes): its extent and opcode ([`Salvager::candidate`]), its body
    /// ([`Salvager::load_body`]), then what it holds ([`Salvager::accept`]). With `resync`
    /// (inside an unreadable stretch) the stricter checks apply.
    fn try_record(
        &mut self,
        pos: u64,
        opcode: u8,
        rec_len: u64,
        resync: bool,
    ) -> io::Result<Outcome> {
        let cand = match self.candidate(pos, opcode, rec_len, resync)? {
            Ok(cand) => cand,
            Err(outcome) => return Ok(outcome),
        };
        let (body, exact) = match self.load_body(&cand)? {
            Ok(loaded) => loaded,
            Err(outcome) => return Ok(outcome),
        };
        let parsed = match parse_body(opcode, &body, cand.rl, exact) {
            Ok(b) => b,
            Err(PErr::Bad(why)) => return Ok(Outcome::reject(why)),
            Err(PErr::Short) => return Ok(Outcome::reject("record body is short")),
        };
        if resync && !plausible_after_resync(&parsed) {
            return Ok(Outcome::reject("implausible record"));
        }
        self.accept(&cand, parsed)
    }

    /// The first checks of a candidate record, from its 9-byte header alone: its body
    /// (`rec_len` bytes after file offset `pos + 9`) must lie inside the file and fit in a
    /// `usize`, and its opcode must be a known one; a private record (0x80 and up) is
    /// accepted here when a record plausibly follows it. A chunk cut off by the end of the
    /// file is salvaged as far as it goes ([`Salvager::salvage_cut_chunk`]) before it is
    /// rejected.
    fn candidate(&mut self, pos: u64, opcode: u8, rec_len: u64, resync: bool) -> Step<Candidate> {
        let body_off = pos + 9;
        let remaining = self.src.len() - body_off;
        if rec_len > remaining {
            if resync {
                return Ok(Err(Outcome::reject("")));
            }
            if opcode == op::CHUNK {
                // The chunk the writer was in when it died (its length is still the
                // placeholder), or one cut short.
                self.salvage_cut_chunk(pos, rec_len)?;
            }
            return Ok(Err(Outcome::Reject(Cow::Owned(format!(
                "record (opcode 0x{opcode:02x}) claims {rec_len} bytes, past the end of the file"
            )))));
        }
        let end = body_off + rec_len;
        let Ok(rl) = usize::try_from(rec_len) else {
            return Ok(Err(Outcome::reject("record too large for this machine")));
        };
        if !(op::HEADER..=op::DATA_END).contains(&opcode) {
            if opcode >= 0x80 && !resync && self.next_plausible(end, true)? {
                return Ok(Err(Outcome::Accept(end, Accepted::Private(opcode))));
            }
            return Ok(Err(Outcome::Reject(Cow::Owned(format!(
                "invalid opcode 0x{opcode:02x}"
            )))));
        }
        Ok(Ok(Candidate {
            opcode,
            rec_len,
            rl,
            body_off,
            end,
            resync,
        }))
    }

    /// The candidate's body and whether its fields must fill it exactly. The header fields
    /// are first checked from a prefix of at most [`PREFIX`] bytes
    /// ([`Salvager::check_prefix`]); only then is a longer body read whole, and never one
    /// over [`MAX_RECORD_LEN`] (a plausible chunk that long is counted as lost).
    fn load_body(&mut self, cand: &Candidate) -> Step<(Vec<u8>, bool)> {
        let prefix = self.src.peek(cand.body_off, PREFIX.min(cand.rl))?.to_vec();
        let (whole, exact) = match self.check_prefix(cand, &prefix)? {
            Ok(checked) => checked,
            Err(outcome) => return Ok(Err(outcome)),
        };
        if whole {
            return Ok(Ok((prefix, exact)));
        }
        if cand.rec_len > MAX_RECORD_LEN {
            if cand.opcode == op::CHUNK && self.next_plausible(cand.end, false)? {
                return Ok(Err(Outcome::LostChunk(
                    cand.end,
                    format!(
                        "chunk of {} bytes is over the {MAX_RECORD_LEN}-byte limit",
                        cand.rec_len
                    ),
                )));
            }
            return Ok(Err(Outcome::reject("record too large to load")));
        }
        match self.src.read_vec(cand.body_off, cand.rl) {
            Ok(v) => Ok(Ok((v, exact))),
            Err(e) if e.kind() == io::ErrorKind::OutOfMemory => {
                Ok(Err(Outcome::reject("record too large to load")))
            }
            Err(e) => Err(e),
        }
    }

    /// Checks the candidate's header fields in `prefix` (the first bytes of its body) and
    /// what follows its end: `(whole, exact)`, whether the prefix already holds the whole
    /// body and whether its fields must fill it exactly. Exact: no bytes after the known
    /// fields. Spec-wise records may grow trailing fields, so this is demanded only where a
    /// record's end is in doubt (while resyncing, or when no record follows it).
    fn check_prefix(&mut self, cand: &Candidate, prefix: &[u8]) -> Step<(bool, bool)> {
        let (opcode, rl, end, resync) = (cand.opcode, cand.rl, cand.end, cand.resync);
        let mut exact = resync;
        let mut pre = parse_body(opcode, prefix, rl, exact).map(|_| ());
        if let Err(PErr::Bad(why)) = pre {
            return Ok(Err(Outcome::reject(why)));
        }
        match opcode {
            op::MESSAGE => {
                // A message has no structure to check its length against: what follows it
                // must be a record.
                let cid = le_u16(prefix, 0).unwrap_or(0);
                if resync && !self.knows_channel(cid) {
                    return Ok(Err(Outcome::reject("message on an unknown channel")));
                }
                if !self.next_plausible(end, true)? {
                    return Ok(Err(Outcome::reject(
                        "no record starts where this message ends",
                    )));
                }
            }
            op::CHUNK | op::ATTACHMENT => {}
            _ => {
                if !self.next_plausible(end, false)? {
                    if resync {
                        return Ok(Err(Outcome::reject(
                            "no record starts where this record ends",
                        )));
                    }
                    // What follows is damaged; this record still stands if its fields fill
                    // it exactly.
                    exact = true;
                    pre = parse_body(opcode, prefix, rl, exact).map(|_| ());
                    if let Err(PErr::Bad(why)) = pre {
                        return Ok(Err(Outcome::reject(why)));
                    }
                }
            }
        }
        Ok(Ok((pre.is_ok(), exact)))
    }

    /// What a candidate whose body parsed (`parsed`) holds, as an outcome: a chunk goes on
    /// to [`Salvager::try_chunk`]; an attachment without a CRC stands only if a record
    /// plausibly follows it; byte fields are copied out of the body.
    fn accept(&mut self, cand: &Candidate, parsed: Body<'_>) -> io::Result<Outcome> {
        let end = cand.end;
        let acc = match parsed {
            Body::Chunk { head, records } => {
                return self.try_chunk(end, &head, records, cand.resync);
            }
            Body::Attachment {
                log_time,
                create_time,
                name,
                media_type,
                data,
                crc,
            } => {
                if crc == 0 && !self.next_plausible(end, false)? {
                    return Ok(Outcome::reject(
                        "no record starts where this attachment ends",
                    ));
                }
                Accepted::Attachment(
                    Attachment {
                        log_time,
                        create_time,
                        name,
                        media_type,
                        data: Cow::Owned(data.to_vec()),
                    },
                    crc != 0,
                )
            }
            Body::Header { profile } => Accepted::Header(profile),
            Body::Schema {
                id,
                name,
                encoding,
                data,
            } => Accepted::TopLevel(Inner::Schema {
                id,
                name,
                encoding,
                data: data.to_vec(),
            }),
            Body::Channel(c) => Accepted::TopLevel(Inner::Channel(c)),
            Body::Message { header, data } => Accepted::TopLevel(Inner::Message {
                header,
                data: data.to_vec(),
            }),
            Body::MessageIndex {
                channel_id,
                entries,
            } => Accepted::MessageIndex {
                channel_id,
                entries,
            },
            Body::Metadata(m) => Accepted::Metadata(m),
            Body::Footer | Body::Statistics { .. } | Body::Index => Accepted::Other(cand.opcode),
        };
        Ok(Outcome::Accept(end, acc))
    }

    fn try_chunk(
        &mut self,
        end: u64,
        head: &ChunkHead,
        records: &[u8],
        resync: bool,
    ) -> io::Result<Outcome> {
        let data = match decompress(head, records) {
            Ok(d) => d,
            Err(why) => {
                return Ok(if self.next_plausible(end, false)? {
                    Outcome::LostChunk(end, why)
                } else {
                    Outcome::Reject(Cow::Owned(why))
                });
            }
        };
        let verified = head.uncompressed_crc != 0;
        let (inner, inner_error) = parse_chunk_records(&data);
        if let Some(e) = &inner_error {
            // Without a CRC, records that do not parse mean the chunk is not what it seems.
            if resync || !verified {
                let why = format!("chunk records do not parse: {e}");
                return Ok(if !resync && self.next_plausible(end, false)? {
                    Outcome::LostChunk(end, why)
                } else {
                    Outcome::Reject(Cow::Owned(why))
                });
            }
        }
        if !verified && !self.next_plausible(end, false)? {
            return Ok(Outcome::Reject(Cow::Borrowed(
                "no record starts where this chunk ends",
            )));
        }
        Ok(Outcome::Accept(
            end,
            Accepted::Chunk {
                inner,
                verified,
                inner_error,
            },
        ))
    }

    /// Ends the unreadable stretch being skipped, if any, at `at`.
    fn close_bad(&mut self, at: u64) {
        let recovered = self.recovered_cut_chunk.take();
        if let Some((from, why)) = self.bad.take() {
            if recovered == Some(from) && at < self.src.len() {
                // The stretch began with a chunk whose length field alone was corrupt, and
                // which was recovered whole: the next record found is where it ended.
                self.note(
                    from,
                    format!("{why}; the chunk there was recovered by its crc, reading resumed at offset {at}"),
                );
                return;
            }
            let n = at - from;
            self.report.bytes_lost += n;
            self.report.messages_lost_is_lower_bound = true;
            let end = if at >= self.src.len() {
                "nothing readable after it".to_string()
            } else {
                format!("skipped to the next readable record at offset {at}")
            };
            self.note(from, format!("{why}; {n} bytes unreadable, {end}"));
        }
    }

    fn close_group(&mut self) {
        if self.group.lost {
            if self.group.entries > 0 {
                if !self.group.has_chunk {
                    self.report.chunks_lost += 1;
                }
                self.report.messages_lost +=
                    self.group.entries.saturating_sub(self.pending_toplevel);
                self.pending_toplevel = 0;
            } else if self.group.has_chunk {
                self.report.messages_lost_is_lower_bound = true;
            }
        }
        self.group.entries = 0;
        self.group.has_chunk = false;
        self.group.channels.clear();
    }

    fn lose_chunk(&mut self, pos: u64, end: u64, why: String) {
        self.chunked = true;
        self.close_bad(pos);
        self.close_group();
        self.group.lost = true;
        self.group.has_chunk = true;
        self.report.chunks_lost += 1;
        self.report.bytes_lost += end - pos;
        self.note(pos, format!("chunk lost: {why}"));
        self.pos = end;
    }

    fn commit(&mut self, pos: u64, end: u64, acc: Accepted) {
        self.close_bad(pos);
        self.pos = end;
        match acc {
            Accepted::Header(profile) => {
                if self.profile.is_none() {
                    self.profile = Some(profile);
                }
                self.close_group();
                self.group.lost = true;
            }
            Accepted::Other(opcode) => {
                self.saw_data_end |= opcode == op::DATA_END;
                self.close_group();
                self.group.lost = true;
            }
            Accepted::Private(opcode) => {
                self.report.bytes_lost += end - pos;
                self.note(
                    pos,
                    format!("skipped a private record (opcode 0x{opcode:02x})"),
                );
            }
            Accepted::TopLevel(inner) => {
                if matches!(inner, Inner::Message { .. }) {
                    // Message indexes after it (of a chunk whose header was lost) count it.
                    self.pending_toplevel += 1;
                }
                if !self.take_inner(pos, inner, false) {
                    self.report.messages_lost += 1;
                    self.report.bytes_lost += end - pos;
                    self.note(pos, "message on a channel whose Channel record was lost");
                }
            }
            Accepted::Chunk {
                inner,
                verified,
                inner_error,
            } => {
                self.chunked = true;
                self.close_group();
                self.group.lost = false;
                self.pending_toplevel = 0;
                self.report.chunks_recovered += 1;
                let mut unknown = 0u64;
                for i in inner {
                    if !self.take_inner(pos, i, verified) {
                        unknown += 1;
                    }
                }
                if unknown > 0 {
                    self.report.messages_lost += unknown;
                    self.note(
                        pos,
                        format!("{unknown} messages of this chunk are on channels whose Channel record was lost"),
                    );
                }
                if let Some(e) = inner_error {
                    self.report.messages_lost_is_lower_bound = true;
                    self.note(pos, format!("chunk read in part: {e}"));
                }
            }
            Accepted::MessageIndex {
                channel_id,
                entries,
            } => {
                if self.group.channels.contains(&channel_id) {
                    // A second index for a channel: these index a chunk that was lost.
                    self.close_group();
                    self.group.lost = true;
                }
                self.group.channels.insert(channel_id);
                if self.group.lost {
                    self.group.entries += entries;
                }
            }
            Accepted::Metadata(m) => {
                self.close_group();
                self.group.lost = true;
                self.report.metadata_recovered += 1;
                self.queue.push_back(SalvagedItem {
                    offset: pos,
                    verified: false,
                    record: Salvaged::Metadata(m),
                });
            }
            Accepted::Attachment(a, verified) => {
                self.close_group();
                self.group.lost = true;
                self.report.attachments_recovered += 1;
                self.queue.push_back(SalvagedItem {
                    offset: pos,
                    verified,
                    record: Salvaged::Attachment(a),
                });
            }
        }
    }

    /// Takes a schema, channel or message. False for a message whose channel is unknown.
    fn take_inner(&mut self, offset: u64, inner: Inner, verified: bool) -> bool {
        match inner {
            Inner::Schema {
                id,
                name,
                encoding,
                data,
            } => {
                if id == 0 {
                    self.note(offset, "schema record with the invalid id 0 ignored");
                    return true;
                }
                let schema = Arc::new(Schema {
                    id,
                    name,
                    encoding,
                    data: Cow::Owned(data),
                });
                match self.schemas.get(&id) {
                    Some(old) if **old != *schema => {
                        self.note(
                            offset,
                            format!("schema {id} redefined differently; the first kept"),
                        );
                    }
                    Some(_) => {}
                    None => {
                        self.schemas.insert(id, schema);
                    }
                }
                self.emit_schema(id, offset, verified);
                true
            }
            Inner::Channel(c) => {
                let id = c.id;
                let channel = self.build_channel(offset, c);
                match self.channels.get(&id) {
                    Some(old) if **old != *channel => {
                        self.note(
                            offset,
                            format!("channel {id} redefined differently; the first kept"),
                        );
                    }
                    Some(_) => {}
                    None => {
                        self.channels.insert(id, channel);
                    }
                }
                self.emit_channel(id, offset, verified);
                true
            }
            Inner::Message { header, data } => {
                if !self.knows_channel(header.channel_id) {
                    return false;
                }
                self.emit_channel(header.channel_id, offset, verified);
                let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                    return false;
                };
                self.report.messages_recovered += 1;
                if !verified {
                    self.report.messages_unverified += 1;
                }
                *self.report.topics.entry(channel.topic.clone()).or_insert(0) += 1;
                self.queue.push_back(SalvagedItem {
                    offset,
                    verified,
                    record: Salvaged::Message(Message {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: Cow::Owned(data),
                    }),
                });
                true
            }
        }
    }

    fn build_channel(&mut self, offset: u64, c: records::Channel) -> Arc<Channel<'static>> {
        let schema = if c.schema_id == 0 {
            None
        } else {
            let s = self.schema(c.schema_id);
            if s.is_none() {
                self.note(
                    offset,
                    format!(
                        "channel {} ({}) uses schema {}, which was lost; kept without a schema",
                        c.id, c.topic, c.schema_id
                    ),
                );
            }
            s
        };
        Arc::new(Channel {
            id: c.id,
            topic: c.topic,
            schema,
            message_encoding: c.message_encoding,
            metadata: c.metadata,
        })
    }

    /// A known schema, taking it from the summary if the data section lost it.
    fn schema(&mut self, id: u16) -> Option<Arc<Schema<'static>>> {
        if let Some(s) = self.schemas.get(&id) {
            return Some(s.clone());
        }
        let f = self.fallback_schemas.remove(&id)?;
        let s = Arc::new(Schema {
            id,
            name: f.name,
            encoding: f.encoding,
            data: Cow::Owned(f.data),
        });
        self.schemas.insert(id, s.clone());
        Some(s)
    }

    /// Whether a channel is known, taking it from the summary if the data section lost it.
    fn knows_channel(&mut self, id: u16) -> bool {
        if self.channels.contains_key(&id) {
            return true;
        }
        let Some(c) = self.fallback_channels.remove(&id) else {
            return false;
        };
        let footer = self.src.len().saturating_sub(37);
        let channel = self.build_channel(footer, c);
        self.channels.insert(id, channel);
        true
    }

    fn emit_schema(&mut self, id: u16, offset: u64, verified: bool) {
        if self.emitted_schemas.contains(&id) {
            return;
        }
        if let Some(s) = self.schemas.get(&id).cloned() {
            self.emitted_schemas.insert(id);
            self.report.schemas += 1;
            self.queue.push_back(SalvagedItem {
                offset,
                verified,
                record: Salvaged::Schema(s),
            });
        }
    }

    fn emit_channel(&mut self, id: u16, offset: u64, verified: bool) {
        if self.emitted_channels.contains(&id) {
            return;
        }
        let Some(c) = self.channels.get(&id).cloned() else {
            return;
        };
        if let Some(s) = &c.schema {
            self.emit_schema(s.id, offset, verified);
        }
        self.emitted_channels.insert(id);
        self.report.channels += 1;
        self.report.topics.entry(c.topic.clone()).or_insert(0);
        self.queue.push_back(SalvagedItem {
            offset,
            verified,
            record: Salvaged::Channel(c),
        });
    }

    fn end_of_input(&mut self) {
        let len = self.src.len();
        self.close_bad(len);
        self.close_group();
        // Channels known only from the summary, with no message salvaged: keep the topics.
        let mut rest: Vec<u16> = self.fallback_channels.keys().copied().collect();
        rest.sort_unstable();
        let footer = len.saturating_sub(37);
        for id in rest {
            if self.knows_channel(id) {
                self.emit_channel(id, footer, true);
            }
        }
        if !self.saw_data_end {
            // The file may have been cut at a record boundary: what came after is unknown.
            self.report.messages_lost_is_lower_bound = true;
        }
        if let Some((messages, chunks)) = self.summary_stats {
            if messages >= self.report.messages_recovered {
                self.report.messages_lost = messages - self.report.messages_recovered;
                self.report.messages_lost_is_lower_bound = false;
            }
            if u64::from(chunks) >= self.report.chunks_recovered {
                self.report.chunks_lost = u64::from(chunks) - self.report.chunks_recovered;
            }
        }
        self.done = true;
    }
}

impl<R: Read + Seek> Iterator for Salvager<R> {
    type Item = Result<SalvagedItem, SalvageError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(item) = self.queue.pop_front() {
                return Some(Ok(item));
            }
            if self.done {
                return None;
            }
            if let Err(source) = self.step() {
                self.done = true;
                return Some(Err(SalvageError::Read {
                    path: self.path.clone(),
                    cause: source,
                }));
            }
        }
    }
}

/// Extra checks for a record that would end a resync, against short runs of plausible
/// bytes (zeros, mostly) taken for an empty record.
fn plausible_after_resync(body: &Body<'_>) -> bool {
    let name_ok = |s: &str| !s.is_empty() && !s.chars().any(char::is_control);
    match body {
        Body::Schema { name, .. } => name_ok(name),
        Body::Channel(c) => name_ok(&c.topic),
        Body::Metadata(m) => name_ok(&m.name),
        Body::Attachment { name, crc, .. } => *crc != 0 || name_ok(name),
        _ => true,
    }
}

/// Whether a Header record parses at offset 8.
fn header_at_8<R: Read + Seek>(src: &mut Source<R>) -> bool {
    let Ok(head) = src.peek(8, 9 + PREFIX) else {
        return false;
    };
    let (Some(&opcode), Some(len)) = (head.first(), le_u64(head, 1)) else {
        return false;
    };
    let Some(body) = usize::try_from(len)
        .ok()
        .and_then(|l| l.checked_add(9))
        .and_then(|e| head.get(9..e))
    else {
        return false;
    };
    opcode == op::HEADER && parse_body(op::HEADER, body, body.len(), true).is_ok()
}

fn le_u16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?))
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// Decompresses a chunk's records, bounded by its declared size, and checks its CRC.
fn decompress<'a>(head: &ChunkHead, records: &'a [u8]) -> Result<Cow<'a, [u8]>, String> {
    if head.uncompressed_size > MAX_CHUNK_UNCOMPRESSED {
        return Err(format!(
            "chunk claims {} uncompressed bytes, over the {MAX_CHUNK_UNCOMPRESSED}-byte limit",
            head.uncompressed_size
        ));
    }
    let expected = head.uncompressed_size as usize;
    let data: Cow<'a, [u8]> = match head.compression.as_str() {
        "" => Cow::Borrowed(records),
        "zstd" => Cow::Owned(zstd_decode(records, expected, false)?),
        "lz4" => Cow::Owned(lz4_decode(records, expected, false)?),
        other => return Err(format!("unsupported chunk compression {other:?}")),
    };
    if data.len() != expected {
        return Err(format!(
            "chunk decompressed to {}{} bytes, its header says {expected}",
            if data.len() > expected {
                "more than "
            } else {
                ""
            },
            data.len().min(expected + 1),
        ));
    }
    if head.uncompressed_crc != 0 {
        let computed = crc32fast::hash(&data);
        if computed != head.uncompressed_crc {
            return Err(format!(
                "chunk crc mismatch (stored {:08x}, computed {computed:08x})",
                head.uncompressed_crc
            ));
        }
    }
    Ok(data)
}

/// The output buffer: its first capacity is a guess from the compressed size, so a
/// corrupt size field costs nothing until the data really decompresses that far.
fn new_output(limit: usize, compressed: usize) -> Result<Vec<u8>, String> {
    let guess = compressed.saturating_mul(4).max(64 << 10);
    let mut out = Vec::new();
    out.try_reserve_exact(limit.min(guess).min(64 << 20))
        .map_err(|e| format!("cannot allocate for the chunk: {e}"))?;
    Ok(out)
}

/// Decompresses zstd data to at most `limit` + 1 bytes (one more, to see an overlong
/// stream). With `partial`, a stream that breaks off returns what came before the break.
fn zstd_decode(records: &[u8], limit: usize, partial: bool) -> Result<Vec<u8>, String> {
    let mut dec = zstd::stream::read::Decoder::with_buffer(records)
        .map_err(|e| format!("zstd decoder: {e}"))?;
    // A frame's window need not exceed its content: allow the default (128 MiB) or what
    // the declared size needs, never more.
    let need = usize::BITS - limit.leading_zeros();
    dec.window_log_max(need.clamp(27, 31))
        .map_err(|e| format!("zstd decoder: {e}"))?;
    let mut out = new_output(limit, records.len())?;
    match dec.take(limit as u64 + 1).read_to_end(&mut out) {
        Ok(_) => Ok(out),
        Err(_) if partial => Ok(out),
        Err(e) => Err(format!("zstd decompression failed: {e}")),
    }
}

/// As [`zstd_decode`], for lz4 frames (usually one; several are decoded one after another).
fn lz4_decode(records: &[u8], limit: usize, partial: bool) -> Result<Vec<u8>, String> {
    let mut out = new_output(limit, records.len())?;
    let mut rest = records;
    while !rest.is_empty() && out.len() <= limit {
        let before = rest.len();
        let mut dec = lz4::Decoder::new(rest).map_err(|e| format!("lz4 decoder: {e}"))?;
        let room = (limit - out.len()) as u64 + 1;
        let read = (&mut dec).take(room).read_to_end(&mut out);
        let (r, _) = dec.finish();
        match read {
            Ok(_) => {}
            Err(_) if partial => break,
            Err(e) => return Err(format!("lz4 decompression failed: {e}")),
        }
        rest = r;
        if rest.len() == before {
            break;
        }
    }
    Ok(out)
}

/// The schema, channel and message records of a decompressed chunk, up to the first one
/// that does not parse (and why it did not).
fn parse_chunk_records(data: &[u8]) -> (Vec<Inner>, Option<String>) {
    let mut out = Vec::new();
    let mut c = 0usize;
    while c < data.len() {
        let (Some(&opcode), Some(l)) = (data.get(c), le_u64(data, c + 1)) else {
            return (
                out,
                Some(format!(
                    "chunk ends inside a record header (chunk offset {c})"
                )),
            );
        };
        let start = c + 9;
        let body = usize::try_from(l)
            .ok()
            .and_then(|l| start.checked_add(l))
            .and_then(|e| data.get(start..e));
        let Some(body) = body else {
            return (
                out,
                Some(format!("record runs past the chunk end (chunk offset {c})")),
            );
        };
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                match parse_body(opcode, body, body.len(), false) {
                    Ok(Body::Schema {
                        id,
                        name,
                        encoding,
                        data,
                    }) => out.push(Inner::Schema {
                        id,
                        name,
                        encoding,
                        data: data.to_vec(),
                    }),
                    Ok(Body::Channel(ch)) => out.push(Inner::Channel(ch)),
                    Ok(Body::Message { header, data }) => out.push(Inner::Message {
                        header,
                        data: data.to_vec(),
                    }),
                    _ => {
                        return (
                            out,
                            Some(format!(
                                "bad record (opcode 0x{opcode:02x}) at chunk offset {c}"
                            )),
                        );
                    }
                }
            }
            o if o >= 0x80 => {}
            o => {
                return (
                    out,
                    Some(format!(
                        "opcode 0x{o:02x} inside a chunk (chunk offset {c})"
                    )),
                );
            }
        }
        c = start + body.len();
    }
    (out, None)
}
