//! The ranges a rig file's values must lie in, checked when it is parsed
//! ([`crate::calibration::resolve_rig`]), so a typo cannot make a process allocate gigabytes
//! or wait for hours. Each error names the file, the key and, for a camera, its serial.
//! The calibration's poses are held to [`MAX_TRANSLATION_M`] and [`ROTATION_TOLERANCE`].

use dexrig_fit::camera::Intrinsics;

use crate::error::CalibrationError;

/// The lowest frame rate (Hz): a frame slot lasts at most 1 s, so a capture process waiting
/// for its next slot sees a SIGTERM within a second.
pub const MIN_FPS: f64 = 1.0;
/// The highest frame rate (Hz).
pub const MAX_FPS: f64 = 1000.0;
/// The widest and tallest image (px).
pub const MAX_SIDE: u32 = 4096;
/// The most pixels a frame may have (width × height): the shared-memory frame limit,
/// [`dexrig_contract::MAX_PIXELS`] (1280 × 720).
pub const MAX_PIXELS: u64 = dexrig_contract::MAX_PIXELS as u64;
/// The longest camera serial (bytes): what a frame header holds,
/// [`dexrig_contract::SERIAL_LEN`].
pub const MAX_SERIAL_LEN: usize = dexrig_contract::SERIAL_LEN;

/// The farthest a camera (or the table frame) may be from the world origin, per coordinate
/// (m): the daemon's workspace and depth limit (`dexrig_track::config::MAX_EXTENT_M`, 100 m). A
/// rig is a few metres across; `1e300` is a corrupt or mistyped file.
pub const MAX_TRANSLATION_M: f64 = 100.0;

/// How far a calibration rotation may be from one: the largest entry of `R Rᵀ − I` and
/// `|det R − 1|` (DexYCB's extrinsics are written with 7 or more digits, so about 1e-7 off).
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Checks a translation (m): each coordinate finite and within ±[`MAX_TRANSLATION_M`]. The
/// error says which coordinate and the limit (the caller adds the file and key).
///
/// # Errors
/// A message naming the coordinate.
pub fn check_translation(t: [f64; 3]) -> Result<(), String> {
    for (axis, v) in ["x", "y", "z"].iter().zip(t) {
        if !(v.is_finite() && v.abs() <= MAX_TRANSLATION_M) {
            return Err(format!(
                "translation {axis} = {v:e} m is outside ±{MAX_TRANSLATION_M} m \
                 (MAX_TRANSLATION_M)"
            ));
        }
    }
    Ok(())
}

/// Checks that `r` is a rotation: finite, orthonormal and of determinant +1, each within
/// [`ROTATION_TOLERANCE`] (a reflection, a scaled rotation such as 2·I, or garbage is
/// refused). The error says how far off it is (the caller adds the file and key).
///
/// # Errors
/// A message with the measured error.
pub fn check_rotation(r: &nalgebra::Matrix3<f64>) -> Result<(), String> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err("the 3x3 part is not a rotation: it holds a non-finite value".into());
    }
    let ortho = (r * r.transpose() - nalgebra::Matrix3::identity()).amax();
    if ortho.is_nan() || ortho > ROTATION_TOLERANCE {
        return Err(format!(
            "the 3x3 part is not a rotation: R Rᵀ differs from the identity by {ortho:.3e} \
             (tolerance {ROTATION_TOLERANCE:e})"
        ));
    }
    let det = r.determinant();
    if det.is_nan() || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(format!(
            "the 3x3 part is not a rotation: its determinant is {det:.6} (a reflection or \
             scaled; tolerance {ROTATION_TOLERANCE:e})"
        ));
    }
    Ok(())
}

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
