//! Writing the user's files: never over an input, never over an existing file without
//! `--force`, never onto a device, FIFO or directory, and never a partial file.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use crate::{kind_name, FileError};

/// Temporary files not yet renamed into place, removed by [`cleanup_pending`].
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static SERIAL: AtomicU64 = AtomicU64::new(0);

/// What an output may replace.
#[derive(Debug, Clone, Copy)]
pub struct OutputRule<'a> {
    /// Replace an existing regular file (the command's `--force`).
    pub force: bool,
    /// The files the command reads: the output may never be one of them (compared by
    /// device and inode, so a symbolic or hard link to an input is caught too).
    pub inputs: &'a [&'a Path],
    /// What the output is, for errors (`"--out"`).
    pub what: &'a str,
}

fn io(path: &Path, what: &str, op: &'static str, cause: std::io::Error) -> FileError {
    FileError::Io {
        path: path.to_path_buf(),
        what: what.to_owned(),
        op,
        cause,
    }
}

/// Checks `out` against `rule` without touching it: a path that exists must be a regular
/// file (after links), must not be one of `rule.inputs`, and needs `rule.force`; its folder
/// must exist.
///
/// # Errors
/// [`FileError::NotRegular`], [`FileError::IsInput`], [`FileError::Exists`], or
/// [`FileError::Io`] for a missing folder.
pub fn check_output(out: &Path, rule: &OutputRule<'_>) -> Result<(), FileError> {
    let what = rule.what;
    match std::fs::metadata(out) {
        Ok(meta) => {
            if !meta.is_file() {
                return Err(FileError::NotRegular {
                    path: out.to_path_buf(),
                    what: what.to_owned(),
                    kind: kind_name(meta.file_type()),
                });
            }
            for input in rule.inputs {
                if let Ok(im) = std::fs::metadata(input) {
                    if im.dev() == meta.dev() && im.ino() == meta.ino() {
                        return Err(FileError::IsInput {
                            path: out.to_path_buf(),
                            what: what.to_owned(),
                            input: input.to_path_buf(),
                        });
                    }
                }
            }
            if !rule.force {
                return Err(FileError::Exists {
                    path: out.to_path_buf(),
                    what: what.to_owned(),
                });
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // A dangling symbolic link: refuse rather than write through it somewhere else.
            if let Ok(l) = std::fs::symlink_metadata(out) {
                return Err(FileError::NotRegular {
                    path: out.to_path_buf(),
                    what: what.to_owned(),
                    kind: if l.file_type().is_symlink() {
                        "a dangling symbolic link"
                    } else {
                        kind_name(l.file_type())
                    },
                });
            }
        }
        Err(e) => return Err(io(out, what, "create", e)),
    }
    let dir = parent_of(out);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(FileError::NotRegular {
            path: dir,
            what: format!("the folder of {what}"),
            kind: kind_name(m.file_type()),
        }),
        Err(e) => Err(io(&dir, &format!("the folder of {what}"), "open", e)),
    }
}

fn parent_of(out: &Path) -> PathBuf {
    match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// An output being written: a temporary file beside `out` (same folder, so the final
/// rename is atomic), renamed over `out` by [`OutputFile::commit`]. Dropped without a
/// commit (an error, a panic) it is removed, and `out` is as it was. [`cleanup_pending`]
/// removes it from a signal handler.
#[derive(Debug)]
pub struct OutputFile {
    out: PathBuf,
    tmp: PathBuf,
    what: String,
    file: Option<File>,
}

impl OutputFile {
    /// Checks `out` ([`check_output`]) and creates its temporary file.
    ///
    /// # Errors
    /// See [`check_output`]; the temporary file cannot be created.
    pub fn create(out: &Path, rule: &OutputRule<'_>) -> Result<OutputFile, FileError> {
        check_output(out, rule)?;
        let dir = parent_of(out);
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        let tmp = dir.join(format!(
            ".{name}.{}-{}.partial",
            std::process::id(),
            SERIAL.fetch_add(1, Ordering::Relaxed)
        ));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| io(&tmp, rule.what, "create", e))?;
        if let Ok(old) = std::fs::metadata(out) {
            let _ = file.set_permissions(old.permissions());
        }
        if let Ok(mut p) = PENDING.lock() {
            p.push(tmp.clone());
        }
        Ok(OutputFile {
            out: out.to_path_buf(),
            tmp,
            what: rule.what.to_owned(),
            file: Some(file),
        })
    }

    /// The temporary file's path, for writers that open a path themselves (they may
    /// truncate it; it exists and is this process's own).
    pub fn temp_path(&self) -> &Path {
        &self.tmp
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.out
    }

    /// The temporary file, for writing.
    ///
    /// # Panics
    /// Never: the file is held until [`OutputFile::commit`] consumes `self`.
    #[allow(clippy::expect_used)]
    pub fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("held until commit")
    }

    /// Flushes the temporary file to disk and renames it over the final path.
    ///
    /// # Errors
    /// The flush or the rename fails (the temporary file is then removed), or the final
    /// path became a device, FIFO or directory meanwhile (never replaced).
    pub fn commit(mut self) -> Result<PathBuf, FileError> {
        let what = self.what.clone();
        if let Some(mut f) = self.file.take() {
            f.flush().map_err(|e| io(&self.tmp, &what, "write", e))?;
            f.sync_all().map_err(|e| io(&self.tmp, &what, "write", e))?;
        } else {
            // Reopen to sync what a path writer wrote.
            if let Ok(f) = File::open(&self.tmp) {
                f.sync_all().map_err(|e| io(&self.tmp, &what, "write", e))?;
            }
        }
        if let Ok(m) = std::fs::metadata(&self.out) {
            if !m.is_file() {
                return Err(FileError::NotRegular {
                    path: self.out.clone(),
                    what,
                    kind: kind_name(m.file_type()),
                });
            }
        }
        std::fs::rename(&self.tmp, &self.out).map_err(|e| io(&self.out, &what, "rename", e))?;
        forget(&self.tmp);
        self.tmp = PathBuf::new();
        Ok(self.out.clone())
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file().flush()
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            self.file.take();
            let _ = std::fs::remove_file(&self.tmp);
            forget(&self.tmp);
        }
    }
}

fn forget(tmp: &Path) {
    if let Ok(mut p) = PENDING.lock() {
        p.retain(|x| x != tmp);
    }
}

/// Removes every temporary output file of this process not yet committed: call it from a
/// SIGINT/SIGTERM handler before exiting, so a killed command leaves no partial file.
pub fn cleanup_pending() {
    if let Ok(mut p) = PENDING.lock() {
        for t in p.drain(..) {
            let _ = std::fs::remove_file(&t);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn rule<'a>(force: bool, inputs: &'a [&'a Path]) -> OutputRule<'a> {
        OutputRule {
            force,
            inputs,
            what: "--out",
        }
    }

    #[test]
    fn refuses_existing_input_and_devices() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("a");
        std::fs::write(&a, "old").unwrap();
        let e = OutputFile::create(&a, &rule(false, &[])).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        let e = OutputFile::create(&a, &rule(true, &[&a])).unwrap_err();
        assert!(matches!(e, FileError::IsInput { .. }), "{e}");
        let link = d.path().join("l");
        std::os::unix::fs::symlink(&a, &link).unwrap();
        let e = OutputFile::create(&link, &rule(true, &[&a])).unwrap_err();
        assert!(matches!(e, FileError::IsInput { .. }), "{e}");
        let e = OutputFile::create(Path::new("/dev/null"), &rule(true, &[])).unwrap_err();
        assert!(e.to_string().contains("character device"), "{e}");
        let e = OutputFile::create(d.path(), &rule(true, &[])).unwrap_err();
        assert!(e.to_string().contains("directory"), "{e}");
        let e = OutputFile::create(&d.path().join("no/such"), &rule(true, &[])).unwrap_err();
        assert!(e.to_string().contains("no"), "{e}");
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old");
    }

    #[test]
    fn writes_atomically_and_cleans_up() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("a");
        std::fs::write(&a, "old").unwrap();
        {
            let mut o = OutputFile::create(&a, &rule(true, &[])).unwrap();
            o.write_all(b"half").unwrap();
            // dropped: no commit
        }
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old");
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
        let mut o = OutputFile::create(&a, &rule(true, &[])).unwrap();
        o.write_all(b"new").unwrap();
        let tmp = o.temp_path().to_path_buf();
        assert!(tmp.exists());
        o.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "new");
        assert!(!tmp.exists());
        let b = d.path().join("b");
        let o = OutputFile::create(&b, &rule(false, &[])).unwrap();
        let tmp = o.temp_path().to_path_buf();
        std::mem::forget(o);
        assert!(tmp.exists());
        cleanup_pending();
        assert!(!tmp.exists() && !b.exists());
    }
}
