//! The `dexrig-capture` command line: `--rig-file` camera selection and the v4l source's
//! errors, run against a fake sysfs / dev tree (this host has no cameras).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::os::unix::fs::symlink;
use std::path::{Path, PathBuf};
use std::process::Command;

const INTR: &str = "color:\n  fx: 616.3\n  fy: 616.2\n  ppx: 313.0\n  ppy: 238.0\n";
const EXT: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\nmaster: '840412060917'\n";

struct Tmp(PathBuf);
impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A rig file with cameras 836212060125 and 840412060917, and a fake host where only
/// `present` is plugged in, as video0 (a regular file, not a device) + metadata video1.
fn setup(tag: &str, present: &str) -> Tmp {
    let d = std::env::temp_dir().join(format!("dexrig-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("intr")).unwrap();
    std::fs::write(d.join("ext.yml"), EXT).unwrap();
    for s in ["836212060125", "840412060917"] {
        std::fs::write(d.join(format!("intr/{s}_640x480.yml")), INTR).unwrap();
    }
    std::fs::write(
        d.join("rig.toml"),
        "[rig]\nid = \"cli\"\nintrinsics_dir = \"intr\"\nextrinsics = \"ext.yml\"\n\n[[camera]]\nserial = \"836212060125\"\n\n[[camera]]\nserial = \"840412060917\"\n",
    )
    .unwrap();
    let usb = d.join("sys/devices/usb2/2-1");
    std::fs::create_dir_all(d.join("sys/class/video4linux")).unwrap();
    std::fs::create_dir_all(d.join("dev")).unwrap();
    std::fs::create_dir_all(&usb).unwrap();
    std::fs::write(usb.join("serial"), format!("{present}\n")).unwrap();
    for (n, index) in [(0, 0), (1, 1)] {
        let v = usb.join(format!("2-1:1.0/video4linux/video{n}"));
        std::fs::create_dir_all(&v).unwrap();
        std::fs::write(v.join("index"), format!("{index}\n")).unwrap();
        std::fs::write(v.join("name"), "Intel(R) RealSense(TM) Depth Ca\n").unwrap();
        symlink("../..", v.join("device")).unwrap();
        symlink(&v, d.join(format!("sys/class/video4linux/video{n}"))).unwrap();
        std::fs::write(d.join(format!("dev/video{n}")), b"").unwrap();
    }
    Tmp(d)
}

/// Runs `dexrig-capture --source v4l` on the fake host; returns (exit code, stderr).
fn v4l(d: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dexrig-capture"))
        .args(["--source", "v4l", "--frames", "1"])
        .arg("--sysfs-root")
        .arg(d.join("sys"))
        .arg("--dev-root")
        .arg(d.join("dev"))
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn rig_file_camera_selects_the_serial_looked_for() {
    let t = setup("select", "836212060125");
    let rig = t.0.join("rig.toml");
    let rig = rig.to_str().unwrap();
    // Camera 1 of the rig file is 840412060917, which is not plugged in.
    let (code, err) = v4l(&t.0, &["--rig-file", rig, "--camera", "1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("camera 840412060917") && err.contains("serials seen: [836212060125]"),
        "{err}"
    );
    // The same by serial.
    let (_, err2) = v4l(&t.0, &["--rig-file", rig, "--serial", "840412060917"]);
    assert!(
        err2.contains("camera 840412060917 ") || err2.contains("camera 840412060917:"),
        "{err2}"
    );
    // Out of range, unknown serial, contradicting, and missing selections name the rig file.
    for (args, needle) in [
        (
            vec!["--camera", "5"],
            "--camera 5, but the rig has 2 cameras",
        ),
        (vec!["--serial", "1"], "no camera '1'"),
        (
            vec!["--camera", "0", "--serial", "840412060917"],
            "--camera 0 is 836212060125",
        ),
        (vec![], "say which camera"),
    ] {
        let mut a = vec!["--rig-file", rig];
        a.extend(args);
        let (code, err) = v4l(&t.0, &a);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains(needle) && err.contains("rig.toml"),
            "{needle}: {err}"
        );
    }
}

#[test]
fn v4l_node_that_is_not_a_camera_lists_the_formats_offered() {
    // The camera is "found", but /dev/video0 is a plain file: no formats, so no Z16.
    let t = setup("formats", "836212060125");
    let (code, err) = v4l(&t.0, &["--serial", "836212060125"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("camera 836212060125")
            && err.contains("no video node offers 'Z16 '")
            && err.contains("video0: []"),
        "{err}"
    );
}
