//! The ranges a rig file's values must lie in, checked when it is parsed
//! ([`crate::calibration::resolve_rig`]), so a typo cannot make a process allocate gigabytes
//! or wait for hours. Each error names the file, the key and, for a camera, its serial.

use dexrig_fit::camera::Intrinsics;

use crate::calibration::CalibrationError;

/// The lowest frame rate (Hz): a frame slot lasts at most 1 s, so a capture process waiting
/// for its next slot sees a SIGTERM within a second.
pub const MIN_FPS: f64 = 1.0;
/// The highest frame rate (Hz).
pub const MAX_FPS: f64 = 1000.0;
/// The widest and tallest image (px).
pub const MAX_SIDE: u32 = 4096;
/// The most pixels a frame may have (width × height): the shared-memory frame limit,
/// [`dexrig_ipc_schema::MAX_PIXELS`] (1280 × 720).
pub const MAX_PIXELS: u64 = dexrig_ipc_schema::MAX_PIXELS as u64;
/// The longest camera serial (bytes): what a frame header holds,
/// [`dexrig_ipc_schema::SERIAL_LEN`].
pub const MAX_SERIAL_LEN: usize = dexrig_ipc_schema::SERIAL_LEN;

/// Checks a frame rate (Hz) from `key` of `path`: finite, [`MIN_FPS`]–[`MAX_FPS`].
///
/// # Errors
/// [`CalibrationError::Value`] naming the file and the key.
pub fn check_fps(fps: f64, path: &str, key: &str) -> Result<(), CalibrationError> {
    if (MIN_FPS..=MAX_FPS).contains(&fps) {
        return Ok(());
    }
    Err(CalibrationError::Value {
        path: path.to_owned(),
        key: key.to_owned(),
        message: format!("{fps} is outside {MIN_FPS}–{MAX_FPS} frames per second"),
    })
}

/// Checks an image size (px) from `key_w`/`key_h` of `path`: each side 1–[`MAX_SIDE`], at
/// most [`MAX_PIXELS`] pixels.
///
/// # Errors
/// [`CalibrationError::Value`] naming the file and the key.
pub fn check_size(
    width: u32,
    height: u32,
    path: &str,
    key_w: &str,
    key_h: &str,
) -> Result<(), CalibrationError> {
    let bad = |key: &str, message: String| CalibrationError::Value {
        path: path.to_owned(),
        key: key.to_owned(),
        message,
    };
    for (key, v) in [(key_w, width), (key_h, height)] {
        if !(1..=MAX_SIDE).contains(&v) {
            return Err(bad(key, format!("{v} px is outside 1–{MAX_SIDE}")));
        }
    }
    let n = u64::from(width) * u64::from(height);
    if n > MAX_PIXELS {
        return Err(bad(
            key_w,
            format!("{width} × {height} = {n} pixels, more than the {MAX_PIXELS} (1280 × 720) a frame may have"),
        ));
    }
    Ok(())
}

/// Checks a camera's serial (from `path`): 1–[`MAX_SERIAL_LEN`] bytes of ASCII letters,
/// digits, `-` and `_` (it becomes part of the camera's service name).
///
/// # Errors
/// [`CalibrationError::Camera`] naming the file and the serial.
pub fn check_serial(serial: &str, path: &str) -> Result<(), CalibrationError> {
    let ok = !serial.is_empty()
        && serial.len() <= MAX_SERIAL_LEN
        && serial
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        return Ok(());
    }
    Err(CalibrationError::Camera {
        path: path.to_owned(),
        serial: serial.chars().take(64).collect(),
        message: format!(
            "key 'camera.serial': give 1–{MAX_SERIAL_LEN} letters, digits, '-' or '_'"
        ),
    })
}

/// Checks a camera's intrinsics (pinhole, px) read from `source` for camera `serial` of the
/// rig file `path`: focal lengths finite, positive and at most 100 × the image's larger side,
/// the principal point inside the image.
///
/// # Errors
/// [`CalibrationError::Camera`] naming the rig file, the camera, the intrinsics file and
/// the key.
pub fn check_intrinsics(
    k: &Intrinsics,
    path: &str,
    serial: &str,
    source: &str,
) -> Result<(), CalibrationError> {
    let side = f64::from(k.width.max(k.height));
    let checks = [
        ("color.fx", k.fx, f64::MIN_POSITIVE, 100.0 * side),
        ("color.fy", k.fy, f64::MIN_POSITIVE, 100.0 * side),
        ("color.ppx", k.cx, 0.0, f64::from(k.width)),
        ("color.ppy", k.cy, 0.0, f64::from(k.height)),
    ];
    for (key, v, lo, hi) in checks {
        if !(lo..=hi).contains(&v) {
            return Err(CalibrationError::Camera {
                path: path.to_owned(),
                serial: serial.to_owned(),
                message: format!(
                    "{source}: key '{key}': {v} px is outside {}–{hi} for a {}x{} image",
                    if lo > 0.0 {
                        "0 (exclusive)".to_string()
                    } else {
                        lo.to_string()
                    },
                    k.width,
                    k.height
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_checked_and_named() {
        assert!(check_fps(30.0, "r.toml", "rig.fps").is_ok());
        for bad in [0.0, 1e-5, f64::NAN, f64::INFINITY, 1001.0, -1.0] {
            let e = check_fps(bad, "r.toml", "rig.fps").unwrap_err().to_string();
            assert!(e.contains("r.toml") && e.contains("rig.fps"), "{e}");
        }
        assert!(check_size(1280, 720, "r.toml", "rig.width", "rig.height").is_ok());
        let e = check_size(100_000, 100_000, "r.toml", "rig.width", "rig.height")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rig.width") && e.contains("100000"), "{e}");
        let e = check_size(4096, 4096, "r.toml", "rig.width", "rig.height")
            .unwrap_err()
            .to_string();
        assert!(e.contains("pixels"), "{e}");
        assert!(check_size(640, 0, "r.toml", "rig.width", "rig.height")
            .unwrap_err()
            .to_string()
            .contains("rig.height"));
        assert!(check_serial("836212060125", "r.toml").is_ok());
        for bad in ["", "a/b", "x y", &"9".repeat(33)] {
            assert!(check_serial(bad, "r.toml").is_err(), "{bad}");
        }
        let mut k = Intrinsics::d415_640x480();
        assert!(check_intrinsics(&k, "r.toml", "S1", "S1.yml").is_ok());
        k.cx = 1e9;
        let e = check_intrinsics(&k, "r.toml", "S1", "S1.yml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("r.toml") && e.contains("S1") && e.contains("color.ppx"),
            "{e}"
        );
    }
}
