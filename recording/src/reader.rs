//! The one reader of a dexrig recording: the file streamed in file order (never loaded whole)
//! by the salvaging scanner of `dexrig-salvage`, each message with its topic resolved
//! ([`Topic`]). No record is read past the end of the file or over its cap, so a corrupt
//! length allocates nothing and panics nothing; a damaged chunk is skipped (and named by
//! [`Reader::damage`]) and the read goes on at the next record that parses, so a damaged
//! file is read to where it breaks by every command (`dexrig fit`, `eval`, `export`,
//! `render`, the capture replay source).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::Path;

use dexrig_contract::recording::Topic;
use dexrig_salvage::{SalvageError, Salvaged, Salvager};

/// One item of the recording, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A metadata record (the `dexrig.config` record among them: [`crate::ConfigMetadata`]).
    Metadata(mcap::records::Metadata),
    /// A message.
    Message {
        /// Its channel's topic.
        topic: Topic,
        /// Log time (ns since the Unix epoch).
        log_ns: u64,
        /// Publish time (ns since the Unix epoch).
        publish_ns: u64,
        /// Its payload (empty when [`Reader::keep_payload`] said not to keep it).
        data: Vec<u8>,
    },
}

/// Why a recording cannot be read at all: its path and what is wrong, in words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ReadError {
    /// The recording.
    pub path: String,
    /// What is wrong (not an MCAP file, cannot be opened or read).
    pub message: String,
}

/// A recording being read (see the module's documentation).
pub struct Reader {
    path: String,
    salvager: Salvager<File>,
    topics: BTreeMap<u16, Topic>,
    bytes_read: u64,
    bytes_total: u64,
    keep: fn(&Topic) -> bool,
    /// Records salvaged so far (of any kind).
    records: u64,
    /// The read ended on an I/O error (named).
    failed: Option<String>,
}

impl std::fmt::Debug for Reader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reader")
            .field("path", &self.path)
            .field("bytes_read", &self.bytes_read)
            .field("bytes_total", &self.bytes_total)
            .finish_non_exhaustive()
    }
}

impl Reader {
    /// Opens `path` (a regular file: `dexrig-files`' reading rule), keeping every payload.
    ///
    /// # Errors
    /// Not a regular file, not an MCAP file, or unreadable.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let name = path.display().to_string();
        let read = |message: String| ReadError {
            path: name.clone(),
            message,
        };
        let file = dexrig_files::open_regular(path, "the recording")
            .map_err(|e| read(file_error_text(&e)))?;
        let bytes_total = file.metadata().map_or(0, |m| m.len());
        let salvager = Salvager::new(file, path).map_err(|e| match e {
            SalvageError::NotMcap { .. } => {
                read("not an MCAP file (it does not start with the MCAP magic)".into())
            }
            SalvageError::Open { cause, .. } | SalvageError::Read { cause, .. } => {
                read(format!("cannot read: {cause}"))
            }
            other => read(other.to_string()),
        })?;
        Ok(Self {
            path: name,
            salvager,
            topics: BTreeMap::new(),
            bytes_read: 0,
            bytes_total,
            keep: |_| true,
            records: 0,
            failed: None,
        })
    }

    /// Keeps only the payloads of the topics `keep` accepts; the others' messages come with
    /// empty data (their times and topic are still given).
    #[must_use]
    pub fn keep_payload(mut self, keep: fn(&Topic) -> bool) -> Self {
        self.keep = keep;
        self
    }

    /// The recording's path, as given.
    #[must_use]
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Bytes of the file read so far (the offset of the last record), and the file's size.
    #[must_use]
    pub fn progress(&self) -> (u64, u64) {
        (self.bytes_read, self.bytes_total)
    }

    /// What the read skipped as unreadable so far (chunks, messages and bytes lost, the first
    /// problems with their file offsets), or why it stopped; `None` while nothing was.
    #[must_use]
    pub fn damage(&self) -> Option<String> {
        match (&self.failed, self.salvager.report().damage_summary()) {
            (Some(f), Some(d)) => Some(format!("{d}; then {f}")),
            (Some(f), None) => Some(f.clone()),
            (None, d) => d,
        }
    }

    /// Records salvaged so far, of any kind (0 at the end: nothing in the file was readable).
    #[must_use]
    pub fn records(&self) -> u64 {
        self.records
    }

    /// The I/O error the read ended on, if it did (damage in the file is not one: see
    /// [`Reader::damage`]).
    #[must_use]
    pub fn failure(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    /// Problems noted so far (a count that grows with each damaged stretch).
    #[must_use]
    pub fn problems(&self) -> u64 {
        self.salvager.report().errors_total
    }
}

impl Iterator for Reader {
    type Item = Item;

    /// The next metadata record or message; `None` at the end of what is readable (see
    /// [`Reader::damage`]).
    fn next(&mut self) -> Option<Item> {
        if self.failed.is_some() {
            return None;
        }
        for item in &mut self.salvager {
            let item = match item {
                Ok(i) => i,
                Err(e) => {
                    self.failed = Some(e.to_string());
                    return None;
                }
            };
            self.bytes_read = self.bytes_read.max(item.offset);
            self.records += 1;
            match item.record {
                Salvaged::Channel(c) => {
                    self.topics.insert(c.id, Topic::parse(&c.topic));
                }
                Salvaged::Metadata(m) => return Some(Item::Metadata(m)),
                Salvaged::Message(m) => {
                    let topic = self
                        .topics
                        .entry(m.channel.id)
                        .or_insert_with(|| Topic::parse(&m.channel.topic))
                        .clone();
                    let data = if (self.keep)(&topic) {
                        m.data.into_owned()
                    } else {
                        Vec::new()
                    };
                    return Some(Item::Message {
                        topic,
                        log_ns: m.log_time,
                        publish_ns: m.publish_time,
                        data,
                    });
                }
                Salvaged::Schema(_) | Salvaged::Attachment(_) => {}
            }
        }
        self.bytes_read = self.bytes_total;
        None
    }
}

/// A `dexrig_files` error without the path (the caller's error names it).
fn file_error_text(e: &dexrig_files::FileError) -> String {
    let text = e.to_string();
    let prefix = format!("{}: ", e.path().display());
    text.strip_prefix(&prefix)
        .map_or(text.clone(), str::to_owned)
}
