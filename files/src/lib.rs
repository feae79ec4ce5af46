//! `dexrig-files`: the one rule every dexrig command follows for the user's files.
//!
//! | module | rule |
//! |---|---|
//! | [`read`] | an input must be a regular file (a FIFO, device, socket or directory is refused without blocking); its bytes are capped while reading, never after; nothing is allocated beyond what the file holds |
//! | [`write`] | an existing output is refused unless `--force`; an output that is (or resolves to) an input is always refused; a device, FIFO or directory is refused and never unlinked; the output is written to a temporary file in the same folder and renamed on success, so a failed or killed command leaves no partial file and the old file stays intact |
//!
//! Errors ([`FileError`]) are Display text that names the file and the rule.

pub mod read;
pub mod write;

pub use read::{open_regular, read_capped, read_to_string_capped};
pub use write::{check_output, cleanup_pending, OutputFile, OutputRule};

use std::path::PathBuf;

/// What kind of file a path is, for errors (`"a FIFO"`, `"a directory"`, …).
pub fn kind_name(ft: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_symlink() {
        "a symbolic link"
    } else if ft.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

/// Why a file could not be read or written. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The path exists but is not a regular file.
    #[error("{path}: {what} must be a regular file, but this is {kind}")]
    NotRegular {
        /// The file.
        path: PathBuf,
        /// What the file was for (`"the configuration"`, `"--out"`).
        what: String,
        /// [`kind_name`] of it.
        kind: &'static str,
    },
    /// The file holds more bytes than its reader accepts.
    #[error("{path}: {what} is larger than its cap of {cap} bytes; refused")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What the file was for.
        what: String,
        /// The cap, bytes.
        cap: u64,
    },
    /// An input or output error, with its cause.
    #[error("{path}: cannot {op} {what}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the file was for.
        what: String,
        /// `"open"`, `"read"`, `"create"`, `"write"`, `"rename"` …
        op: &'static str,
        /// The cause (kept in the message only, so `{:#}` prints it once).
        cause: std::io::Error,
    },
    /// The output exists and `--force` was not given.
    #[error("{path}: {what} already exists; give --force to replace it")]
    Exists {
        /// The file.
        path: PathBuf,
        /// What the file was for.
        what: String,
    },
    /// The output is one of the command's inputs.
    #[error("{path}: {what} is the input {input}; write it somewhere else")]
    IsInput {
        /// The output as given.
        path: PathBuf,
        /// What the output was for.
        what: String,
        /// The input it resolves to.
        input: PathBuf,
    },
}

impl FileError {
    /// The file the error names.
    pub fn path(&self) -> &std::path::Path {
        match self {
            FileError::NotRegular { path, .. }
            | FileError::TooLarge { path, .. }
            | FileError::Io { path, .. }
            | FileError::Exists { path, .. }
            | FileError::IsInput { path, .. } => path,
        }
    }
}
