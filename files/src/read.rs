//! Reading the user's files: regular files only, capped while reading.

use std::fs::File;
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

use crate::{kind_name, FileError};

fn io(path: &Path, what: &str, op: &'static str, cause: std::io::Error) -> FileError {
    FileError::Io {
        path: path.to_path_buf(),
        what: what.to_owned(),
        op,
        cause,
    }
}

/// Opens `path` for reading, refusing anything but a regular file (after following symbolic
/// links) with [`FileError::NotRegular`]. The open itself never blocks (`O_NONBLOCK`, so a
/// FIFO swapped in after the check cannot hang it) and the opened file is checked again.
/// `what` says what the file is for, for the error (`"the configuration"`).
///
/// # Errors
/// The file is missing, unreadable, or not a regular file.
pub fn open_regular(path: &Path, what: &str) -> Result<File, FileError> {
    let meta = std::fs::metadata(path).map_err(|e| io(path, what, "open", e))?;
    let not_regular = |ft| FileError::NotRegular {
        path: path.to_path_buf(),
        what: what.to_owned(),
        kind: kind_name(ft),
    };
    if !meta.is_file() {
        return Err(not_regular(meta.file_type()));
    }
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(|e| io(path, what, "open", e))?;
    let meta = file.metadata().map_err(|e| io(path, what, "open", e))?;
    if !meta.is_file() {
        return Err(not_regular(meta.file_type()));
    }
    Ok(file)
}

/// Reads at most `cap` bytes of `file` (already opened; `path` and `what` name it in
/// errors); more is [`FileError::TooLarge`], found while reading (a file that grows, or a
/// `/proc` file whose size says 0, cannot get past the cap).
///
/// # Errors
/// A read error, or more than `cap` bytes.
pub fn read_open_capped(
    file: File,
    path: &Path,
    cap: u64,
    what: &str,
) -> Result<Vec<u8>, FileError> {
    let hint = file.metadata().map(|m| m.len()).unwrap_or(0).min(cap);
    let mut buf = Vec::with_capacity(usize::try_from(hint).unwrap_or(0));
    file.take(cap.saturating_add(1))
        .read_to_end(&mut buf)
        .map_err(|e| io(path, what, "read", e))?;
    if buf.len() as u64 > cap {
        return Err(FileError::TooLarge {
            path: path.to_path_buf(),
            what: what.to_owned(),
            cap,
        });
    }
    Ok(buf)
}

/// The bytes of the regular file `path`, at most `cap` of them ([`open_regular`], then a
/// capped read). `what` says what the file is for, for the error.
///
/// # Errors
/// See [`open_regular`]; more than `cap` bytes is [`FileError::TooLarge`].
pub fn read_capped(path: &Path, cap: u64, what: &str) -> Result<Vec<u8>, FileError> {
    let file = open_regular(path, what)?;
    read_open_capped(file, path, cap, what)
}

/// [`read_capped`] as UTF-8 text.
///
/// # Errors
/// See [`read_capped`]; text that is not UTF-8 is an [`FileError::Io`] of kind `InvalidData`.
pub fn read_to_string_capped(path: &Path, cap: u64, what: &str) -> Result<String, FileError> {
    let bytes = read_capped(path, cap, what)?;
    String::from_utf8(bytes).map_err(|e| {
        io(
            path,
            what,
            "read",
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn refuses_fifo_dir_device_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("f");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        let e = read_capped(&fifo, 10, "the configuration").unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
        assert!(e.to_string().contains("the configuration"), "{e}");
        let e = read_capped(dir.path(), 10, "x").unwrap_err();
        assert!(e.to_string().contains("a directory"), "{e}");
        let e = read_capped(Path::new("/dev/zero"), 10, "x").unwrap_err();
        assert!(e.to_string().contains("a character device"), "{e}");
    }

    #[test]
    fn caps_while_reading() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a");
        std::fs::write(&p, [1u8; 11]).unwrap();
        assert_eq!(read_capped(&p, 11, "x").unwrap().len(), 11);
        let e = read_capped(&p, 10, "the file").unwrap_err();
        assert!(matches!(e, FileError::TooLarge { cap: 10, .. }), "{e}");
        assert!(e.to_string().contains(p.to_str().unwrap()), "{e}");
        let e = read_capped(&dir.path().join("missing"), 10, "x").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
    }
}
