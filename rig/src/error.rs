//! The rig crate's one error: each names the file and the key or camera.

/// Calibration errors: each names the file and the key or camera.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("{path}: cannot read it: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// The file is not a regular file, or cannot be opened or read ([`dexrig_files`]'s rule;
    /// the message names the file and the rule, and has no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// The file is not valid YAML/TOML for its schema.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// Parser message (names the key).
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: key '{key}': {message}")]
    Value {
        /// File.
        path: String,
        /// Key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A camera of the rig file has no calibration, or appears twice.
    #[error("{path}: camera '{serial}': {message}")]
    Camera {
        /// Rig file.
        path: String,
        /// Serial.
        serial: String,
        /// What is wrong.
        message: String,
    },
}
