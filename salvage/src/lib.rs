//! `dexrig-salvage`: salvage everything readable from a broken MCAP file and rewrite it as a
//! valid one, with a summary and indexes.
//!
//! A recording can be broken in three ways: the writer was killed (no summary or footer, the
//! last chunk's length still the placeholder), the file was cut at any byte, or bytes were
//! corrupted anywhere. [`Salvager`] reads such a file linearly with its own bounds-checked
//! record scanner (it does not use the `mcap` crate's reader, which aborts or panics on some
//! corrupt input): every record that parses cleanly is kept, a chunk is kept only when it
//! decompresses to its declared size and matches its CRC, and after anything unreadable the
//! scanner moves forward byte by byte to the next offset where a record parses cleanly, so
//! one corrupt chunk in mid-file does not stop the read. [`recover`] writes what was salvaged
//! with [`mcap::Writer`] and returns a [`RecoverReport`] of what was kept and what was lost.
//!
//! Nothing here panics on any input, and no allocation is larger than what the file really
//! holds (record bodies are checked against the bytes left in the file before they are read;
//! decompression is bounded by the chunk's declared size and [`MAX_CHUNK_UNCOMPRESSED`]).
//!
//! ```no_run
//! use std::path::Path;
//! use dexrig_salvage::{Salvaged, Salvager};
//!
//! # fn main() -> Result<(), dexrig_salvage::SalvageError> {
//! // Rewrite a broken recording…
//! let report = dexrig_salvage::recover(Path::new("broken.mcap"), Path::new("fixed.mcap"))?;
//! println!("{} messages recovered, {} lost", report.messages_recovered, report.messages_lost);
//!
//! // …or just list what is salvageable.
//! let mut salvager = Salvager::open(Path::new("broken.mcap"))?;
//! for item in &mut salvager {
//!     if let Salvaged::Message(m) = item?.record {
//!         println!("{} {}", m.channel.topic, m.log_time);
//!     }
//! }
//! println!("{:?}", salvager.report().errors);
//! # Ok(())
//! # }
//! ```
//!
//! Limits: a message whose Channel record was lost (and is not in an intact summary) cannot
//! be kept; records over [`MAX_RECORD_LEN`] are counted as lost; two recordings concatenated
//! into one file are read as one.

mod parse;
mod scan;
mod source;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub use scan::{
    Salvaged, SalvagedItem, Salvager, MAX_CHUNK_UNCOMPRESSED, MAX_RECORD_LEN, MAX_REPORTED_ERRORS,
};

/// What a salvage found: kept, lost, and why.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecoverReport {
    /// Messages salvaged (and, from [`recover`], written).
    pub messages_recovered: u64,
    /// Messages known to be lost: in chunks that were unreadable (counted from the Message
    /// Index records after them), on channels whose Channel record was lost, or, when the
    /// input's summary was intact, its message count less those recovered.
    pub messages_lost: u64,
    /// Whether more messages may have been lost than `messages_lost` counts (bytes were
    /// unreadable and no intact summary gave the true total).
    pub messages_lost_is_lower_bound: bool,
    /// Recovered messages that no CRC covered (top-level messages, chunks without a CRC):
    /// they parsed cleanly, but their bytes cannot be proven unchanged.
    pub messages_unverified: u64,
    /// Chunks salvaged.
    pub chunks_recovered: u64,
    /// Chunks known to be lost (header readable, body not; cut off by the end of the file;
    /// or indexed by Message Index records with no chunk before them; or, with an intact
    /// summary, its chunk count less those recovered).
    pub chunks_lost: u64,
    /// Schemas salvaged.
    pub schemas: u64,
    /// Channels salvaged.
    pub channels: u64,
    /// Attachments salvaged.
    pub attachments_recovered: u64,
    /// Metadata records salvaged.
    pub metadata_recovered: u64,
    /// Size of the input.
    pub bytes_total: u64,
    /// Bytes of the input not part of any record that was read cleanly and kept: unreadable
    /// stretches, lost chunks, a cut-off tail, skipped private records, messages on unknown
    /// channels. (Index and summary records that parse count as read, not lost.)
    pub bytes_lost: u64,
    /// Whether the input ended with a valid footer (and its summary's CRC, if any, matched).
    pub had_summary: bool,
    /// Messages recovered per topic (every salvaged channel's topic, even with none).
    pub topics: BTreeMap<String, u64>,
    /// The first [`MAX_REPORTED_ERRORS`] problems, e.g. `offset 12345: chunk lost: chunk crc
    /// mismatch (…)`.
    pub errors: Vec<String>,
    /// How many problems there were in all.
    pub errors_total: u64,
}

/// Why a salvage could not run at all (damage inside the file is not an error: it is in the
/// [`RecoverReport`]).
#[derive(Debug, thiserror::Error)]
pub enum SalvageError {
    /// The input could not be opened.
    #[error("cannot open {}: {cause}", path.display())]
    Open {
        /// The input.
        path: PathBuf,
        /// Why (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// The input does not start with the MCAP magic.
    #[error("{} is not an MCAP file (it does not start with the MCAP magic)", path.display())]
    NotMcap {
        /// The input.
        path: PathBuf,
    },
    /// Reading the input failed (an I/O error, not damage in the file).
    #[error("reading {} failed: {cause}", path.display())]
    Read {
        /// The input.
        path: PathBuf,
        /// Why (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// The output could not be created or finished.
    #[error("cannot write {}: {cause}", path.display())]
    Create {
        /// The output.
        path: PathBuf,
        /// Why (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// Writing the output MCAP failed.
    #[error("writing {} failed: {cause}", path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// Why (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: mcap::McapError,
    },
    /// The output is the input.
    #[error("refusing to overwrite the input {} with the output", path.display())]
    SameFile {
        /// The input.
        path: PathBuf,
    },
}

/// How [`recover_with`] writes its output.
#[derive(Debug, Clone)]
pub struct RecoverOptions {
    /// Chunk compression (`None`: uncompressed chunks).
    pub compression: Option<mcap::Compression>,
    /// Target uncompressed chunk size in bytes.
    pub chunk_size: u64,
}

impl Default for RecoverOptions {
    fn default() -> Self {
        RecoverOptions {
            compression: Some(mcap::Compression::Zstd),
            chunk_size: mcap::WriteOptions::DEFAULT_CHUNK_SIZE,
        }
    }
}

/// Salvages `input` into a new, valid MCAP at `output` (zstd chunks, with summary,
/// statistics, chunk and message indexes) and reports what was recovered and lost.
/// The output is written to `output` + `.partial` and renamed when complete.
///
/// # Errors
/// [`SalvageError`] if the input cannot be opened or read, is not MCAP at all, is the
/// output, or the output cannot be written. Damage in the input is never an error.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, SalvageError> {
    recover_with(input, output, &RecoverOptions::default())
}

/// [`recover`] with the output's compression and chunk size chosen.
///
/// # Errors
/// As [`recover`].
pub fn recover_with(
    input: &Path,
    output: &Path,
    options: &RecoverOptions,
) -> Result<RecoverReport, SalvageError> {
    let salvager = Salvager::open(input)?;
    let mut partial = output.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    if let Ok(a) = input.canonicalize() {
        // Neither the output nor the temporary file next to it may be the input.
        for p in [output, partial.as_path()] {
            if p.canonicalize().is_ok_and(|b| a == b) {
                return Err(SalvageError::SameFile {
                    path: input.to_path_buf(),
                });
            }
        }
    }
    let result = write_salvaged(salvager, &partial, output, options);
    match result {
        Ok(report) => {
            std::fs::rename(&partial, output).map_err(|cause| SalvageError::Create {
                path: output.to_path_buf(),
                cause,
            })?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

/// What stopped [`copy_salvaged`]: reading the input, or writing the output.
#[derive(Debug)]
pub enum CopyError {
    /// The input could not be read (see [`SalvageError`]).
    Read(SalvageError),
    /// The writer failed.
    Write(mcap::McapError),
}

/// Writes every record `salvager` yields (schemas, channels with their ids, messages,
/// metadata, attachments) into `writer`, in file order; returns how many records it wrote.
/// The one copy loop of [`recover`] and `dexrig recover`.
///
/// # Errors
/// [`CopyError::Read`] if the input cannot be read, [`CopyError::Write`] if the writer fails.
pub fn copy_salvaged<R: std::io::Read + std::io::Seek, W: Write + std::io::Seek>(
    salvager: &mut Salvager<R>,
    writer: &mut mcap::Writer<W>,
) -> Result<u64, CopyError> {
    let mut kept = 0u64;
    for item in salvager {
        kept += 1;
        match item.map_err(CopyError::Read)?.record {
            Salvaged::Schema(s) => {
                writer
                    .add_schema_with_id(s.id, &s.name, &s.encoding, &s.data)
                    .map_err(CopyError::Write)?;
            }
            Salvaged::Channel(c) => {
                let schema_id = c.schema.as_ref().map_or(0, |s| s.id);
                writer
                    .add_channel_with_id(
                        c.id,
                        schema_id,
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata,
                    )
                    .map_err(CopyError::Write)?;
            }
            Salvaged::Message(m) => {
                let header = mcap::records::MessageHeader {
                    channel_id: m.channel.id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                };
                writer
                    .write_to_known_channel(&header, &m.data)
                    .map_err(CopyError::Write)?;
            }
            Salvaged::Metadata(m) => writer.write_metadata(&m).map_err(CopyError::Write)?,
            Salvaged::Attachment(a) => writer.attach(&a).map_err(CopyError::Write)?,
        }
    }
    Ok(kept)
}

fn write_salvaged(
    mut salvager: Salvager<File>,
    partial: &Path,
    output: &Path,
    options: &RecoverOptions,
) -> Result<RecoverReport, SalvageError> {
    let create = |cause| SalvageError::Create {
        path: output.to_path_buf(),
        cause,
    };
    let write = |cause| SalvageError::Write {
        path: output.to_path_buf(),
        cause,
    };
    let file = File::create(partial).map_err(create)?;
    let mut writer = mcap::WriteOptions::new()
        .compression(options.compression)
        .chunk_size(Some(options.chunk_size))
        .profile(salvager.profile().unwrap_or(""))
        .library(concat!("dexrig-salvage/", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(write)?;
    copy_salvaged(&mut salvager, &mut writer).map_err(|e| match e {
        CopyError::Read(e) => e,
        CopyError::Write(e) => write(e),
    })?;
    writer.finish().map_err(write)?;
    let file = writer
        .into_inner()
        .into_inner()
        .map_err(|e| create(e.into_error()))?;
    file.sync_all().map_err(create)?;
    drop(file);
    let mut report = salvager.report().clone();
    report.errors.shrink_to_fit();
    Ok(report)
}

impl RecoverReport {
    /// Whether nothing was lost: every byte read cleanly.
    pub fn is_clean(&self) -> bool {
        self.bytes_lost == 0 && self.messages_lost == 0 && self.chunks_lost == 0
    }

    /// One line saying what was skipped as unreadable, for a reader's warning: chunks,
    /// messages and bytes lost, then the first three problems with their file offsets;
    /// `None` when nothing was (no problem noted, no byte lost).
    pub fn damage_summary(&self) -> Option<String> {
        if self.errors_total == 0 && self.bytes_lost == 0 && self.chunks_lost == 0 {
            return None;
        }
        let mut s = format!(
            "skipped {} unreadable chunk(s), {}{} message(s), {} of {} bytes",
            self.chunks_lost,
            self.messages_lost,
            if self.messages_lost_is_lower_bound {
                " or more"
            } else {
                ""
            },
            self.bytes_lost,
            self.bytes_total
        );
        for e in self.errors.iter().take(3) {
            s.push_str("; ");
            s.push_str(e);
        }
        let more = self.errors_total.saturating_sub(3);
        if more > 0 {
            s.push_str(&format!("; {more} more problem(s)"));
        }
        Some(s)
    }

    /// Writes a short human-readable summary (what `dexrig recover` prints).
    ///
    /// # Errors
    /// Any error of `out`.
    pub fn write_human(&self, out: &mut impl Write) -> std::io::Result<()> {
        let lost = if self.messages_lost_is_lower_bound {
            format!("{} known lost (more may be)", self.messages_lost)
        } else {
            format!("{} lost", self.messages_lost)
        };
        writeln!(
            out,
            "messages: {} recovered ({} unverified), {lost}",
            self.messages_recovered, self.messages_unverified
        )?;
        writeln!(
            out,
            "chunks: {} recovered, {} lost; {} schemas, {} channels, {} attachments, {} metadata",
            self.chunks_recovered,
            self.chunks_lost,
            self.schemas,
            self.channels,
            self.attachments_recovered,
            self.metadata_recovered
        )?;
        let pct = if self.bytes_total > 0 {
            100.0 * self.bytes_lost as f64 / self.bytes_total as f64
        } else {
            0.0
        };
        writeln!(
            out,
            "bytes: {} of {} lost ({pct:.2}%); the input {}",
            self.bytes_lost,
            self.bytes_total,
            if self.had_summary {
                "had a valid summary"
            } else {
                "had no valid summary"
            }
        )?;
        for (topic, n) in &self.topics {
            writeln!(out, "  {topic}: {n} messages")?;
        }
        if self.errors_total > 0 {
            writeln!(out, "problems ({}):", self.errors_total)?;
            for e in &self.errors {
                writeln!(out, "  {e}")?;
            }
            let more = self.errors_total.saturating_sub(self.errors.len() as u64);
            if more > 0 {
                writeln!(out, "  … and {more} more")?;
            }
        }
        Ok(())
    }
}
