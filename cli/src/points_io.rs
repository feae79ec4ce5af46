//! Raw point files: little-endian f32 x, y, z triples (metres), no header — the format the peer
//! benchmark scripts share.

use std::path::Path;

use dexrig_fit::math::Vec3;
use dexrig_fit::mesh::Mesh;
use dexrig_fit::rng::Rng;

/// Errors reading a point file.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// The file could not be read or written (the cause is in the message only, so `{:#}`
    /// chains do not repeat it).
    #[error("{path}: {cause}")]
    Io {
        /// File path.
        path: String,
        /// Cause.
        cause: std::io::Error,
    },
    /// Not a regular file (a FIFO, device or directory: refused without blocking), or it
    /// cannot be opened ([`dexrig_files`]'s rule; the message names the file, and there is no
    /// `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// More than [`MAX_POINTS`] points (a device such as `/dev/zero`, or the wrong file).
    #[error("{path}: more than {max} points ({max_mb} MB): not a point file for a benchmark")]
    TooLarge {
        /// File path.
        path: String,
        /// [`MAX_POINTS`].
        max: usize,
        /// The byte cap in MB.
        max_mb: usize,
    },
    /// The size is not a multiple of 12 bytes.
    #[error("{path}: {len} bytes is not a whole number of f32 xyz triples (12 bytes each)")]
    Size {
        /// File path.
        path: String,
        /// File length.
        len: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{path}: point {index} is not finite")]
    NonFinite {
        /// File path.
        path: String,
        /// Zero-based point index.
        index: usize,
    },
    /// The file holds no points.
    #[error("{path}: no points")]
    Empty {
        /// File path.
        path: String,
    },
}

/// Most points [`read_points`] reads (240 MB of f32 xyz); the benchmarks use 200,000.
pub const MAX_POINTS: usize = 20_000_000;

/// Reads a raw f32 xyz file of at most [`MAX_POINTS`] points, through the one file-reading
/// rule: a regular file only (a device such as `/dev/zero`, a FIFO or a directory is refused
/// at once, without blocking), refused over the cap by its size and capped while reading.
///
/// # Errors
/// IO errors, not a regular file, a file over the cap, a size that is not a multiple of 12,
/// non-finite coordinates, an empty file.
pub fn read_points(path: &Path) -> Result<Vec<Vec3>, PointsError> {
    use std::io::Read;
    let name = path.display().to_string();
    let io = |cause| PointsError::Io {
        path: name.clone(),
        cause,
    };
    let cap = MAX_POINTS * 12;
    let too_large = || PointsError::TooLarge {
        path: name.clone(),
        max: MAX_POINTS,
        max_mb: cap >> 20,
    };
    let file = dexrig_files::open_regular(path, "the point file").map_err(|e| match e {
        dexrig_files::FileError::Io { cause, .. } => io(cause),
        other => PointsError::File(other),
    })?;
    let len = file.metadata().map_err(io)?.len();
    if usize::try_from(len).map_or(true, |l| l > cap) {
        return Err(too_large());
    }
    let mut bytes = Vec::new();
    file.take(cap as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() > cap {
        return Err(too_large());
    }
    if bytes.len() % 12 != 0 {
        return Err(PointsError::Size {
            path: name,
            len: bytes.len(),
        });
    }
    if bytes.is_empty() {
        return Err(PointsError::Empty { path: name });
    }
    let mut out = Vec::with_capacity(bytes.len() / 12);
    for (index, c) in bytes.chunks_exact(12).enumerate() {
        let f = |k: usize| f32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
        let (x, y, z) = (f(0), f(4), f(8));
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(PointsError::NonFinite { path: name, index });
        }
        out.push(Vec3::new(f64::from(x), f64::from(y), f64::from(z)));
    }
    Ok(out)
}

/// Writes a raw f32 xyz file.
///
/// # Errors
/// IO errors.
pub fn write_points(path: &Path, points: &[Vec3]) -> Result<(), PointsError> {
    let mut bytes = Vec::with_capacity(points.len() * 12);
    for p in points {
        for c in [p.x, p.y, p.z] {
            bytes.extend_from_slice(&(c as f32).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).map_err(|cause| PointsError::Io {
        path: path.display().to_string(),
        cause,
    })
}

/// `n` points near the surface of `mesh`: area-weighted uniform samples on the triangles, each
/// displaced by an isotropic Gaussian of σ = `shell_m`/√3 (so RMS distance ≈ `shell_m`). Fixed
/// seed → same points.
pub fn near_surface_points(mesh: &Mesh, n: usize, shell_m: f64, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed);
    let mut cdf = Vec::with_capacity(mesh.faces().len());
    let mut acc = 0.0;
    for i in 0..mesh.faces().len() {
        if let Some([a, b, c]) = mesh.triangle(i) {
            acc += 0.5 * (b - a).cross(&(c - a)).norm();
        }
        cdf.push(acc);
    }
    let sigma = shell_m / 3f64.sqrt();
    (0..n)
        .filter_map(|_| {
            let r = rng.uniform() * acc;
            let i = cdf
                .partition_point(|c| *c < r)
                .min(cdf.len().saturating_sub(1));
            let [a, b, c] = mesh.triangle(i)?;
            let s = rng.uniform().sqrt();
            let r2 = rng.uniform();
            let p = a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2);
            Some(p + Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * sigma)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_bad_files() {
        let dir = std::env::temp_dir().join(format!("dexrig-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("p.bin");
        let pts = vec![Vec3::new(0.5, -0.25, 1.0), Vec3::new(0.0, 0.125, -2.0)];
        write_points(&p, &pts).unwrap();
        assert_eq!(read_points(&p).unwrap(), pts);
        std::fs::write(&p, [0u8; 13]).unwrap();
        assert!(matches!(
            read_points(&p),
            Err(PointsError::Size { len: 13, .. })
        ));
        let mut nan = Vec::new();
        for v in [0.0f32, f32::NAN, 1.0] {
            nan.extend_from_slice(&v.to_le_bytes());
        }
        std::fs::write(&p, &nan).unwrap();
        let e = read_points(&p).unwrap_err();
        assert!(e.to_string().contains("point 0"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A point file that is a FIFO, `/dev/zero` or a directory: refused at once, naming the
    /// file and what it is (a FIFO blocked for ever before).
    #[test]
    fn non_regular_point_files_are_refused_at_once() {
        let dir = std::env::temp_dir().join(format!("dexrig-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("p.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (fifo.as_path(), "a FIFO"),
            (Path::new("/dev/zero"), "a character device"),
            (dir.as_path(), "a directory"),
        ] {
            let e = read_points(p).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(&p.display().to_string()) && text.contains(needle),
                "{text}"
            );
            assert!(std::error::Error::source(&e).is_none(), "{text}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
