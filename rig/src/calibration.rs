//! Calibration: DexYCB's per-serial intrinsics YAML and extrinsics YAML (which tags its
//! matrices `!!python/tuple`), and dexrig's own rig file (TOML) that lists the cameras and
//! refers to them.
//!
//! DexYCB conventions: depth is aligned to colour, so the `color` intrinsics apply to depth
//! (dex-ycb-toolkit #41). Extrinsics are row-major 3×4 camera → world, "world" being the
//! master camera's frame; `apriltag` is the table frame in world.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dexrig_fit::camera::Intrinsics;
use dexrig_fit::math::{Pose, Vec3};

pub use crate::error::CalibrationError;

#[derive(serde::Deserialize)]
struct YamlCam {
    fx: f64,
    fy: f64,
    ppx: f64,
    ppy: f64,
}

#[derive(serde::Deserialize)]
struct YamlIntrinsics {
    color: YamlCam,
}

#[derive(serde::Deserialize)]
struct YamlExtrinsics {
    extrinsics: BTreeMap<String, Vec<f64>>,
    master: String,
}

/// Largest calibration file read or parsed: 1 MiB. DexYCB's intrinsics files are about 300
/// bytes and an `extrinsics.yml` about 1 KB; the cap bounds what a file can make the YAML
/// parser allocate (serde-saphyr's default budget also bounds alias expansion and nesting).
pub const MAX_CALIBRATION_BYTES: usize = 1 << 20;

/// Reads a rig or calibration file (`what` says which, for errors) through the one
/// file-reading rule ([`dexrig_files`]): a regular file only (a FIFO, device or directory is
/// refused without blocking), at most [`MAX_CALIBRATION_BYTES`], refused by its size before
/// reading and capped while reading (a file that grows cannot get past the cap).
fn read(path: &Path, what: &str) -> Result<String, CalibrationError> {
    let name = path.display().to_string();
    let file = dexrig_files::open_regular(path, what).map_err(CalibrationError::File)?;
    let cap = MAX_CALIBRATION_BYTES as u64;
    let len = file.metadata().map_or(0, |m| m.len());
    if len > cap {
        return Err(too_large(&name, len));
    }
    let bytes = match dexrig_files::read::read_open_capped(file, path, cap, what) {
        Ok(b) => b,
        Err(dexrig_files::FileError::TooLarge { .. }) => {
            // It grew past the cap while it was read.
            return Err(CalibrationError::Parse {
                path: name,
                message: format!(
                    "more than the {MAX_CALIBRATION_BYTES}-byte cap (MAX_CALIBRATION_BYTES) \
                     while it was read"
                ),
            });
        }
        Err(e) => return Err(CalibrationError::File(e)),
    };
    String::from_utf8(bytes).map_err(|e| CalibrationError::Parse {
        path: name,
        message: format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    })
}

fn too_large(path: &str, len: u64) -> CalibrationError {
    CalibrationError::Parse {
        path: path.to_owned(),
        message: format!(
            "{len} bytes, larger than the {MAX_CALIBRATION_BYTES}-byte cap \
             (MAX_CALIBRATION_BYTES)"
        ),
    }
}

/// Refuses YAML text over [`MAX_CALIBRATION_BYTES`] before parsing it.
fn check_size(text: &str, path: &str) -> Result<(), CalibrationError> {
    if text.len() > MAX_CALIBRATION_BYTES {
        return Err(too_large(path, text.len() as u64));
    }
    Ok(())
}

/// Parses a DexYCB intrinsics file (`<serial>_640x480.yml`): the `color` block's fx, fy, ppx,
/// ppy, for a `width × height` image.
///
/// # Errors
/// Malformed YAML, a missing key, or non-positive / non-finite values; text over
/// [`MAX_CALIBRATION_BYTES`].
pub fn parse_intrinsics(
    text: &str,
    path: &str,
    width: u32,
    height: u32,
) -> Result<Intrinsics, CalibrationError> {
    check_size(text, path)?;
    let y: YamlIntrinsics = serde_saphyr::from_str(text).map_err(|e| CalibrationError::Parse {
        path: path.to_owned(),
        message: yaml_error_text(&e),
    })?;
    let c = y.color;
    for (key, v) in [
        ("color.fx", c.fx),
        ("color.fy", c.fy),
        ("color.ppx", c.ppx),
        ("color.ppy", c.ppy),
    ] {
        if !v.is_finite() || v <= 0.0 {
            return Err(CalibrationError::Value {
                path: path.to_owned(),
                key: key.into(),
                message: format!("{v} is not a positive number"),
            });
        }
    }
    Ok(Intrinsics {
        width,
        height,
        fx: c.fx,
        fy: c.fy,
        cx: c.ppx,
        cy: c.ppy,
    })
}

/// DexYCB extrinsics: camera → world per serial, the table frame, and the master serial.
#[derive(Debug, Clone, PartialEq)]
pub struct Extrinsics {
    /// `T_world_camera` per serial.
    pub cameras: BTreeMap<String, Pose>,
    /// `T_world_table` (the AprilTag frame), if present.
    pub table: Option<Pose>,
    /// The master camera's serial (world = its frame).
    pub master: String,
}

fn pose_3x4(v: &[f64], path: &str, key: &str) -> Result<Pose, CalibrationError> {
    let bad = |message: String| CalibrationError::Value {
        path: path.to_owned(),
        key: key.to_owned(),
        message,
    };
    if v.len() != 12 {
        return Err(bad(format!(
            "expected 12 values (row-major 3x4), found {}",
            v.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(bad(format!("value {i} is {}: not a finite number", v[i])));
    }
    crate::limits::check_translation([v[3], v[7], v[11]]).map_err(bad)?;
    let r = nalgebra::Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    crate::limits::check_rotation(&r).map_err(bad)?;
    let rot = dexrig_fit::math::nearest_rotation(&r);
    Ok(Pose::from_parts(Vec3::new(v[3], v[7], v[11]).into(), rot))
}

/// Parses a DexYCB `extrinsics.yml`.
///
/// # Errors
/// Malformed YAML, a matrix that is not 12 finite values with a rotation part, a missing
/// master; text over [`MAX_CALIBRATION_BYTES`].
pub fn parse_extrinsics(text: &str, path: &str) -> Result<Extrinsics, CalibrationError> {
    check_size(text, path)?;
    let y: YamlExtrinsics = serde_saphyr::from_str(text).map_err(|e| CalibrationError::Parse {
        path: path.to_owned(),
        message: yaml_error_text(&e),
    })?;
    let mut cameras = BTreeMap::new();
    let mut table = None;
    for (k, v) in &y.extrinsics {
        let p = pose_3x4(v, path, &format!("extrinsics.{k}"))?;
        if k == "apriltag" {
            table = Some(p);
        } else {
            cameras.insert(k.clone(), p);
        }
    }
    if !cameras.contains_key(&y.master) {
        return Err(CalibrationError::Value {
            path: path.to_owned(),
            key: "master".into(),
            message: format!("master camera '{}' has no extrinsics", y.master),
        });
    }
    Ok(Extrinsics {
        cameras,
        table,
        master: y.master,
    })
}

/// dexrig's rig file.
///
/// ```toml
/// [rig]
/// id = "rig1"                       # service-name prefix ("" for none)
/// fps = 30.0
/// intrinsics_dir = "calibration/intrinsics"      # holds <serial>_640x480.yml
/// extrinsics = "calibration/extrinsics_20200702/extrinsics.yml"
/// width = 640
/// height = 480
///
/// [[camera]]
/// serial = "836212060125"
/// ```
/// Relative paths are relative to the rig file.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigFile {
    /// Rig-wide settings.
    pub rig: RigSection,
    /// The cameras.
    #[serde(default)]
    pub camera: Vec<CameraEntry>,
}

/// `[rig]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    /// Service-name prefix.
    #[serde(default)]
    pub id: String,
    /// Frame rate (Hz).
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Folder of `<serial>_<W>x<H>.yml` intrinsics.
    pub intrinsics_dir: PathBuf,
    /// DexYCB extrinsics file.
    pub extrinsics: PathBuf,
    /// Image width (px).
    #[serde(default = "default_width")]
    pub width: u32,
    /// Image height (px).
    #[serde(default = "default_height")]
    pub height: u32,
}

fn default_fps() -> f64 {
    30.0
}
fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}

/// `[[camera]]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraEntry {
    /// Serial number.
    pub serial: String,
}

/// A rig with every camera's calibration resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Service-name prefix.
    pub id: String,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Cameras in file order.
    pub cameras: Vec<dexrig_fit::camera::Camera>,
    /// `T_world_table`, if the extrinsics have it.
    pub table: Option<Pose>,
}

/// Loads a rig file and every calibration it refers to.
///
/// # Errors
/// Unknown keys, a duplicate camera, a camera without intrinsics or extrinsics, and every
/// calibration file error, each naming its file and key or camera.
pub fn load_rig(path: &Path) -> Result<Rig, CalibrationError> {
    let name = path.display().to_string();
    let text = read(path, "the rig file")?;
    let rig: RigFile = toml::from_str(&text).map_err(|e| CalibrationError::Parse {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    resolve_rig(&rig, base, &name)
}

/// Resolves a rig file's content (read from `name`, or inline in another file): every
/// camera's calibration, with relative paths taken against `base`.
///
/// # Errors
/// As [`load_rig`].
pub fn resolve_rig(rig: &RigFile, base: &Path, name: &str) -> Result<Rig, CalibrationError> {
    let name = name.to_owned();
    crate::limits::check_fps(rig.rig.fps, &name, "rig.fps")?;
    crate::limits::check_size(
        rig.rig.width,
        rig.rig.height,
        &name,
        "rig.width",
        "rig.height",
    )?;
    for c in &rig.camera {
        crate::limits::check_serial(&c.serial, &name)?;
    }
    let ext_path = base.join(&rig.rig.extrinsics);
    let ext = parse_extrinsics(
        &read(&ext_path, "the extrinsics file")?,
        &ext_path.display().to_string(),
    )?;
    let mut cameras = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for c in &rig.camera {
        if !seen.insert(c.serial.clone()) {
            return Err(CalibrationError::Camera {
                path: name,
                serial: c.serial.clone(),
                message: "listed twice".into(),
            });
        }
        let pose = *ext
            .cameras
            .get(&c.serial)
            .ok_or_else(|| CalibrationError::Camera {
                path: name.clone(),
                serial: c.serial.clone(),
                message: format!("no extrinsics in {}", ext_path.display()),
            })?;
        let ip = base.join(&rig.rig.intrinsics_dir).join(format!(
            "{}_{}x{}.yml",
            c.serial, rig.rig.width, rig.rig.height
        ));
        if !ip.is_file() {
            return Err(CalibrationError::Camera {
                path: name,
                serial: c.serial.clone(),
                message: format!("no intrinsics file {}", ip.display()),
            });
        }
        let intrinsics = parse_intrinsics(
            &read(&ip, "the intrinsics file")?,
            &ip.display().to_string(),
            rig.rig.width,
            rig.rig.height,
        )?;
        crate::limits::check_intrinsics(&intrinsics, &name, &c.serial, &ip.display().to_string())?;
        cameras.push(dexrig_fit::camera::Camera {
            serial: c.serial.clone(),
            intrinsics,
            pose,
        });
    }
    Ok(Rig {
        id: rig.rig.id.clone(),
        fps: rig.rig.fps,
        cameras,
        table: ext.table,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXT: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\n  apriltag: !!python/tuple\n  - 0.0\n  - -1.0\n  - 0.0\n  - 0.5\n  - 1.0\n  - 0.0\n  - 0.0\n  - 0.0\n  - 0.0\n  - 0.0\n  - 1.0\n  - 0.9\nmaster: '840412060917'\n";
    const INTR: &str = "color:\n  fx: 616.3\n  fy: 616.2\n  ppx: 313.0\n  ppy: 238.0\ndepth:\n  fx: 386.0\n  fy: 386.0\n  ppx: 320.0\n  ppy: 240.0\n";

    /// Cameras look down at the table: their rotations are far from the identity (a flip
    /// about x is 180° from it). Each must come back as written, to 1e-12.
    #[test]
    fn extrinsics_of_cameras_looking_down_come_back_exact() {
        let cases = [
            nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
            nalgebra::UnitQuaternion::from_euler_angles(3.0, 0.2, -2.5),
            nalgebra::UnitQuaternion::from_euler_angles(-2.9, 0.1, 1.9),
            nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(Vec3::new(0.3, -0.9, 0.2)),
                3.1,
            ),
            // Exactly 180° about an axis off the coordinate axes: the camera facing the
            // master camera across the table (from_matrix returned the identity here).
            nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(Vec3::new(
                    0.0,
                    0.903_669_682_532_634,
                    -0.428_230_200_793_181_7,
                )),
                std::f64::consts::PI,
            ),
        ];
        for (i, q) in cases.iter().enumerate() {
            let m = q.to_rotation_matrix();
            let m = m.matrix();
            let v: Vec<String> = (0..3)
                .flat_map(|r| {
                    (0..3)
                        .map(move |c| format!("{:?}", m[(r, c)]))
                        .chain(std::iter::once(format!("{:?}", 0.1 * r as f64)))
                })
                .collect();
            let text = format!(
                "extrinsics:\n  'a': !!python/tuple [{}]\nmaster: 'a'\n",
                v.join(", ")
            );
            let e = parse_extrinsics(&text, "extrinsics.yml").unwrap();
            let got = e.cameras["a"].rotation;
            assert!(
                got.angle_to(q) < 1e-12,
                "case {i}: {} rad off",
                got.angle_to(q)
            );
        }
        // A sim ring camera's line as written (`{:?}` of its 3×4): 180° from the identity,
        // which `Rotation3::from_matrix` (iterating from the identity) returned unchanged.
        let text = "extrinsics:\n  'a': !!python/tuple [-1.0, 3.8774631646885e-17, -4.739121645730388e-17, 3.367778697655222e-17, 6.123233995736767e-17, 0.6332377902572628, -0.773957299203321, 0.55, -3.0814879110195774e-33, -0.773957299203321, -0.6332377902572628, 0.55]\nmaster: 'a'\n";
        let e = parse_extrinsics(text, "extrinsics.yml").unwrap();
        let r = e.cameras["a"].rotation.to_rotation_matrix();
        let want = nalgebra::Matrix3::new(
            -1.0,
            0.0,
            0.0,
            0.0,
            0.633_237_790_257_262_8,
            -0.773_957_299_203_321,
            0.0,
            -0.773_957_299_203_321,
            -0.633_237_790_257_262_8,
        );
        assert!((r.matrix() - want).norm() < 1e-12, "{r}");
    }

    #[test]
    fn dexycb_yaml_with_python_tuples() {
        let e = parse_extrinsics(EXT, "extrinsics.yml").unwrap();
        assert_eq!(e.master, "840412060917");
        let p = e.cameras["836212060125"];
        assert!((p.translation.vector - Vec3::new(0.1, 0.2, 0.3)).norm() < 1e-12);
        let t = e.table.unwrap();
        assert!((t.rotation * Vec3::x() - Vec3::y()).norm() < 1e-12);
        let k = parse_intrinsics(INTR, "x.yml", 640, 480).unwrap();
        assert_eq!(
            (k.fx, k.cx),
            (616.3, 313.0),
            "colour intrinsics apply to aligned depth"
        );
    }

    #[test]
    fn bad_calibration_names_file_and_key() {
        let e = parse_extrinsics(
            &EXT.replace("0.1, 0.0, 1.0, 0.0, 0.2,", "0.1, 0.0, 1.0,"),
            "ext.yml",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("ext.yml") && e.to_string().contains("extrinsics.836212060125"),
            "{e}"
        );
        let e = parse_extrinsics(
            &EXT.replace("master: '840412060917'", "master: '1'"),
            "ext.yml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("master"), "{e}");
        let e =
            parse_intrinsics(&INTR.replace("fx: 616.3", "fx: -1"), "in.yml", 640, 480).unwrap_err();
        assert!(e.to_string().contains("color.fx"), "{e}");
        assert!(parse_intrinsics("color: [", "in.yml", 640, 480)
            .unwrap_err()
            .to_string()
            .contains("in.yml"));
    }

    #[test]
    fn rig_file_resolves_and_rejects_bad_configs() {
        let dir = std::env::temp_dir().join(format!("dexrig-rig-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("intr")).unwrap();
        std::fs::write(dir.join("ext.yml"), EXT).unwrap();
        std::fs::write(dir.join("intr/836212060125_640x480.yml"), INTR).unwrap();
        std::fs::write(dir.join("intr/840412060917_640x480.yml"), INTR).unwrap();
        let good = "[rig]\nid = \"r1\"\nintrinsics_dir = \"intr\"\nextrinsics = \"ext.yml\"\n\n[[camera]]\nserial = \"836212060125\"\n\n[[camera]]\nserial = \"840412060917\"\n";
        std::fs::write(dir.join("rig.toml"), good).unwrap();
        let rig = load_rig(&dir.join("rig.toml")).unwrap();
        assert_eq!(rig.cameras.len(), 2);
        assert_eq!(rig.id, "r1");
        let check = |text: &str, needle: &str| {
            std::fs::write(dir.join("bad.toml"), text).unwrap();
            let e = load_rig(&dir.join("bad.toml")).unwrap_err().to_string();
            assert!(
                e.contains(needle) && e.contains("bad.toml") || e.contains(needle),
                "{e}"
            );
        };
        check(&good.replace("id = ", "colour = \"x\"\nid = "), "colour");
        check(
            &format!("{good}\n[[camera]]\nserial = \"836212060125\"\n"),
            "listed twice",
        );
        check(
            &format!("{good}\n[[camera]]\nserial = \"999\"\n"),
            "no extrinsics",
        );
        std::fs::remove_file(dir.join("intr/840412060917_640x480.yml")).unwrap();
        check(good, "no intrinsics file");
        std::fs::remove_dir_all(&dir).ok();
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dexrig-rig-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A rig file (and a calibration file) that is a FIFO, a device, a directory or over the
    /// cap is refused at once, naming the file; nothing blocks or reads without end.
    #[test]
    fn non_regular_and_oversized_files_are_refused_without_reading() {
        let dir = temp_dir("files");
        let fifo = dir.join("rig.fifo");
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
            let e = load_rig(p).unwrap_err().to_string();
            assert!(
                e.contains(&p.display().to_string()) && e.contains(needle),
                "{e}"
            );
            assert!(e.contains("the rig file"), "{e}");
        }
        // An extrinsics file that is a FIFO.
        let rig = "[rig]\nintrinsics_dir = \".\"\nextrinsics = \"rig.fifo\"\n";
        std::fs::write(dir.join("r.toml"), rig).unwrap();
        let e = load_rig(&dir.join("r.toml")).unwrap_err().to_string();
        assert!(e.contains("rig.fifo") && e.contains("a FIFO"), "{e}");
        // Over the cap (a sparse file: refused by its size, never read).
        let big = dir.join("big.toml");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(MAX_CALIBRATION_BYTES as u64 + 1).unwrap();
        let e = load_rig(&big).unwrap_err().to_string();
        assert!(
            e.contains("big.toml") && e.contains("MAX_CALIBRATION_BYTES"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Extrinsics with a translation of 1e300 m, beyond the rig limit, or not finite, and
    /// 3x3 parts that are not rotations (2·I, a reflection, a shear), are refused naming the
    /// file and the camera's key.
    #[test]
    fn extrinsics_beyond_the_rig_limits_are_refused() {
        let line = |v: [f64; 12]| {
            let v: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
            format!(
                "extrinsics:\n  'cam1': !!python/tuple [{}]\nmaster: 'cam1'\n",
                v.join(", ")
            )
        };
        let id = |t: f64| [1.0, 0.0, 0.0, t, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        assert!(parse_extrinsics(&line(id(99.0)), "ext.yml").is_ok());
        for (text, needle) in [
            (line(id(1e300)), "MAX_TRANSLATION_M"),
            (line(id(-101.0)), "MAX_TRANSLATION_M"),
            (
                line([2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0]),
                "not a rotation",
            ),
            (
                line([-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
                "determinant",
            ),
            (
                line([1.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
                "not a rotation",
            ),
            (
                "extrinsics:\n  'cam1': !!python/tuple [1.0, 0.0, 0.0, .inf, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\nmaster: 'cam1'\n".to_string(),
                "not a finite number",
            ),
        ] {
            let e = parse_extrinsics(&text, "ext.yml").unwrap_err().to_string();
            assert!(
                e.contains("ext.yml") && e.contains("extrinsics.cam1") && e.contains(needle),
                "{text}: {e}"
            );
        }
    }
}

/// A YAML parser error as text for a person: serde-saphyr prints a breached budget (an alias
/// bomb, 100,000 levels of nesting) in Debug form (`budget breached: Nodes { nodes: 250001 }`);
/// that part becomes `too large or too deeply nested for the YAML parser's limits (nodes
/// 250001)`. Other errors are their Display text.
pub fn yaml_error_text(e: &impl std::fmt::Display) -> String {
    const MARK: &str = "budget breached: ";
    let mut s = e.to_string();
    let mut from = 0;
    // Every occurrence: serde-saphyr repeats the message under its source snippet.
    while let Some(k) = s[from..].find(MARK) {
        let i = from + k;
        let rest = &s[i + MARK.len()..];
        let (detail, used) = match rest.split_once(" {") {
            Some((name, tail)) if !name.contains(char::is_whitespace) => {
                let (fields, _) = tail.split_once('}').unwrap_or((tail, ""));
                let used = name.len() + 2 + fields.len() + usize::from(tail.contains('}'));
                let fields = fields.trim().replace(':', "");
                let detail = if fields.is_empty() {
                    name.to_lowercase()
                } else {
                    fields
                };
                (detail, used)
            }
            _ => {
                let end = rest
                    .find(|c: char| !c.is_ascii_alphanumeric())
                    .unwrap_or(rest.len());
                (rest[..end].to_lowercase(), end)
            }
        };
        let text =
            format!("too large or too deeply nested for the YAML parser's limits ({detail})");
        s.replace_range(i..i + MARK.len() + used.min(rest.len()), &text);
        from = i + text.len();
    }
    s
}

#[cfg(test)]
mod yaml_error_tests {
    #[test]
    fn budget_breach_is_not_debug_text() {
        let t = super::yaml_error_text(&"at line 3: budget breached: Nodes { nodes: 250001 }");
        assert_eq!(
            t,
            "at line 3: too large or too deeply nested for the YAML parser's limits (nodes 250001)"
        );
        assert!(!t.contains('{'));
        let t = super::yaml_error_text(&"budget breached: SequenceUnbalanced");
        assert!(t.contains("(sequenceunbalanced)"), "{t}");
        assert_eq!(super::yaml_error_text(&"plain"), "plain");
        let t = super::yaml_error_text(
            &"line 6: budget breached: Depth { depth: 65 }\n  ^ budget breached: Depth { depth: 65 }",
        );
        assert!(
            !t.contains('{') && t.matches("(depth 65)").count() == 2,
            "{t}"
        );
    }
}
