//! Finding a RealSense camera's V4L2 nodes by serial number, from sysfs or, failing that,
//! from udev's `/dev/v4l/by-id` symlinks. Both roots are parameters, so tests point them at
//! trees they write.
//!
//! # sysfs (preferred)
//! `<sysfs>/class/video4linux/videoN/` has `name` and `index`; its `device` link leads to the
//! USB *interface* directory (`…/2-1/2-1:1.0`), whose parent is the USB *device* directory
//! holding `serial` (the USB iSerialNumber; on D4xx this is the serial printed on the camera,
//! the one DexYCB's folders use; the `#[ignore]`d hardware test checks it on a rig). If the
//! parent has no `serial`, the grandparent is tried.
//!
//! uvcvideo numbers `index` per USB device: each streaming interface gets a video node and
//! then (kernel ≥ 4.16) its metadata node with the next index. So within one interface the
//! lowest index is the video node and the next one its metadata node. A D4xx has the depth
//! interface first (lowest index), then the colour interface (D415); the v4l source opens the
//! candidates in order and keeps the first that offers Z16.
//!
//! # `/dev/v4l/by-id` (fallback)
//! `usb-<vendor>_<model>_<serial>-video-index<N>` → `../../videoM`, with `N` the same
//! `index`; video and metadata nodes pair as (2k, 2k + 1).
//!
//! # `/dev/dexrig/<serial>-depth` (first, when present)
//! dexrig's udev rule (`systemd/99-dexrig-realsense.rules`) links each RealSense camera's
//! index-0 node (its depth node) by serial. When the link exists it is used ([`camera_at`]):
//! resolved, checked against sysfs' serial, paired with its metadata node. The same function
//! takes a path given outright (`dexrig-capture --device`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where to look (the real roots by default).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiscoveryRoots {
    /// sysfs mount (`/sys`).
    pub sysfs: PathBuf,
    /// devtmpfs mount (`/dev`): device nodes and `v4l/by-id`.
    pub dev: PathBuf,
}

impl Default for DiscoveryRoots {
    fn default() -> Self {
        Self {
            sysfs: PathBuf::from("/sys"),
            dev: PathBuf::from("/dev"),
        }
    }
}

/// One V4L2 video node as sysfs or by-id describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoNode {
    /// Device node (`<dev>/videoN`).
    pub path: PathBuf,
    /// sysfs `name` (the driver's card name, often truncated), empty from by-id.
    pub name: String,
    /// sysfs `index` (or by-id `video-index<N>`).
    pub index: u32,
    /// USB serial of the device the node belongs to, if found.
    pub serial: Option<String>,
    /// The USB interface (sysfs path of `device`), or `by-id` pairs' synthetic group.
    pub interface: String,
}

/// A video node and, when present, the metadata node of the same interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodePair {
    /// The streaming (capture) node.
    pub video: PathBuf,
    /// The UVC metadata node of the same interface.
    pub metadata: Option<PathBuf>,
    /// sysfs `name` of the video node.
    pub name: String,
}

/// One camera: its serial and candidate node pairs (one per USB streaming interface, in
/// index order; the depth interface comes first on a D4xx).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraNodes {
    /// Serial.
    pub serial: String,
    /// Node pairs, in index order.
    pub pairs: Vec<NodePair>,
    /// Found through `/dev/v4l/by-id` rather than sysfs.
    pub from_by_id: bool,
    /// The path the depth node was named by, when it was not searched for: the udev rule's
    /// `/dev/dexrig/<serial>-depth` or a `--device` path (then `pairs` holds that one node,
    /// resolved).
    pub via: Option<PathBuf>,
}

/// Discovery errors; each names the serial looked for.
#[derive(Debug, thiserror::Error)]
pub enum DiscoverError {
    /// No V4L2 device at all.
    #[error("camera {serial}: no V4L2 video devices ({sysfs} has none and {by_id} is empty or absent); is the camera plugged in and uvcvideo loaded?")]
    NoDevices {
        /// Camera looked for.
        serial: String,
        /// sysfs class directory searched.
        sysfs: String,
        /// by-id directory searched.
        by_id: String,
    },
    /// Devices, but none with this serial.
    #[error("camera {serial}: no V4L2 device with this serial; serials seen: [{}]; devices: {devices}", seen.join(", "))]
    NotFound {
        /// Camera looked for.
        serial: String,
        /// Serials of the devices that were found.
        seen: Vec<String>,
        /// How many video nodes were seen.
        devices: usize,
    },
    /// A device path given (or the udev link found) does not lead to a device node.
    #[error("camera {serial}: device {path}: {source} (the udev rule 99-dexrig-realsense.rules links a plugged-in camera's depth node as /dev/dexrig/<serial>-depth)")]
    Device {
        /// Camera looked for.
        serial: String,
        /// The path as given.
        path: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A device path given belongs to another camera (by its sysfs serial).
    #[error("camera {serial}: device {path} ({node}) is camera {found}'s")]
    OtherCamera {
        /// Camera looked for.
        serial: String,
        /// The path as given.
        path: String,
        /// The node it resolves to.
        node: String,
        /// The serial sysfs gives for it.
        found: String,
    },
    /// A sysfs or by-id entry could not be read.
    #[error("camera {serial}: {path}: {source}")]
    Io {
        /// Camera looked for.
        serial: String,
        /// Path.
        path: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

fn read_trim(p: &Path) -> Option<String> {
    std::fs::read_to_string(p).ok().map(|s| s.trim().to_owned())
}

/// The USB serial above a video node's `device` link: the interface's parent's `serial`, else
/// the grandparent's (a composite device), never above `sysfs`. Not higher: root hubs have a
/// `serial` too (their PCI address).
fn serial_above(device: &Path, sysfs: &Path) -> Option<String> {
    let canon_root = std::fs::canonicalize(sysfs).ok()?;
    let mut dir = std::fs::canonicalize(device).ok()?;
    for _ in 0..2 {
        if !(dir.pop() && dir.starts_with(&canon_root) && dir != canon_root) {
            break;
        }
        if let Some(s) = read_trim(&dir.join("serial")).filter(|s| !s.is_empty()) {
            return Some(s);
        }
    }
    None
}

/// Lists `dir`; `None` when it does not exist (no cameras there), an error naming it otherwise.
fn read_dir_if_present(
    dir: &std::path::Path,
    serial: &str,
) -> Result<Option<std::fs::ReadDir>, DiscoverError> {
    match std::fs::read_dir(dir) {
        Ok(rd) => Ok(Some(rd)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(DiscoverError::Io {
            serial: serial.to_owned(),
            path: dir.display().to_string(),
            source,
        }),
    }
}

/// Every video node under `<sysfs>/class/video4linux`, sorted by path. An absent class
/// directory gives an empty list; nodes whose `index` is unreadable are skipped.
///
/// # Errors
/// The class directory exists but cannot be listed.
pub fn scan_sysfs(roots: &DiscoveryRoots, serial: &str) -> Result<Vec<VideoNode>, DiscoverError> {
    let class = roots.sysfs.join("class/video4linux");
    let Some(rd) = read_dir_if_present(&class, serial)? else {
        return Ok(Vec::new());
    };
    let mut nodes = Vec::new();
    for entry in rd.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        if !file.starts_with("video") {
            continue;
        }
        let dir = entry.path();
        let Some(index) = read_trim(&dir.join("index")).and_then(|s| s.parse().ok()) else {
            continue;
        };
        let device = dir.join("device");
        let interface = std::fs::canonicalize(&device)
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        nodes.push(VideoNode {
            path: roots.dev.join(&file),
            name: read_trim(&dir.join("name")).unwrap_or_default(),
            index,
            serial: serial_above(&device, &roots.sysfs),
            interface,
        });
    }
    nodes.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(nodes)
}

/// Splits a by-id name `usb-…_<serial>-video-index<N>` into (`usb-…_<serial>`, N).
fn split_by_id(name: &str) -> Option<(&str, u32)> {
    let (stem, idx) = name.rsplit_once("-video-index")?;
    Some((stem, idx.parse().ok()?))
}

/// Every node under `<dev>/v4l/by-id`. The serial is the last `_`-separated word of the ID
/// (udev's `ID_SERIAL` is `<vendor>_<model>_<serial>`).
///
/// # Errors
/// The directory exists but cannot be listed.
pub fn scan_by_id(roots: &DiscoveryRoots, serial: &str) -> Result<Vec<VideoNode>, DiscoverError> {
    let dir = roots.dev.join("v4l/by-id");
    let Some(rd) = read_dir_if_present(&dir, serial)? else {
        return Ok(Vec::new());
    };
    let mut nodes = Vec::new();
    for entry in rd.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some((stem, index)) = split_by_id(&file) else {
            continue;
        };
        let Ok(target) = std::fs::read_link(entry.path()) else {
            continue;
        };
        // `../../video3` → `<dev>/video3`: keep the node name, under this dev root.
        let Some(node) = target.file_name() else {
            continue;
        };
        let id_serial = stem.rsplit('_').next().unwrap_or(stem).to_owned();
        nodes.push(VideoNode {
            path: roots.dev.join(node),
            name: String::new(),
            index,
            serial: Some(id_serial),
            // The pairing group: same device, indices 2k and 2k + 1.
            interface: format!("{stem}#{}", index / 2),
        });
    }
    nodes.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(nodes)
}

/// Groups nodes of one serial into (video, metadata) pairs per interface, in index order.
pub fn pair_nodes(nodes: &[VideoNode]) -> Vec<NodePair> {
    let mut by_iface: BTreeMap<&str, Vec<&VideoNode>> = BTreeMap::new();
    for n in nodes {
        by_iface.entry(n.interface.as_str()).or_default().push(n);
    }
    let mut pairs: Vec<(u32, NodePair)> = by_iface
        .into_values()
        .filter_map(|mut v| {
            v.sort_by_key(|n| n.index);
            let video = v.first()?;
            Some((
                video.index,
                NodePair {
                    video: video.path.clone(),
                    metadata: v.get(1).map(|m| m.path.clone()),
                    name: video.name.clone(),
                },
            ))
        })
        .collect();
    pairs.sort_by_key(|(i, _)| *i);
    pairs.into_iter().map(|(_, p)| p).collect()
}

/// The udev rule's stable name for a camera's depth node: `<dev>/dexrig/<serial>-depth`
/// (`systemd/99-dexrig-realsense.rules`).
pub fn udev_depth_link(roots: &DiscoveryRoots, serial: &str) -> PathBuf {
    roots.dev.join("dexrig").join(format!("{serial}-depth"))
}

/// The camera whose depth node is `path`, given outright (`--device`, or the udev link): the
/// path is resolved (symlinks followed, relative to the working folder). Its metadata node is
/// the one sysfs shows on the same USB interface with the next `index`; a node sysfs does not
/// know has none. A node sysfs gives another serial is refused.
///
/// # Errors
/// The path leads nowhere ([`DiscoverError::Device`], naming the path), or to another
/// camera's node ([`DiscoverError::OtherCamera`]).
pub fn camera_at(
    roots: &DiscoveryRoots,
    path: &Path,
    serial: &str,
) -> Result<CameraNodes, DiscoverError> {
    let device_err = |source| DiscoverError::Device {
        serial: serial.to_owned(),
        path: path.display().to_string(),
        source,
    };
    let node = std::fs::canonicalize(path).map_err(device_err)?;
    if node.is_dir() {
        return Err(device_err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{} is a folder, not a video node", node.display()),
        )));
    }
    let name = node.file_name().map(|n| n.to_owned());
    let sys = scan_sysfs(roots, serial)?;
    let me = sys
        .iter()
        .find(|n| n.path.file_name().map(|f| f.to_owned()) == name);
    let mut pair = NodePair {
        video: node.clone(),
        metadata: None,
        name: String::new(),
    };
    if let Some(me) = me {
        if let Some(found) = me.serial.as_deref().filter(|s| *s != serial) {
            return Err(DiscoverError::OtherCamera {
                serial: serial.to_owned(),
                path: path.display().to_string(),
                node: node.display().to_string(),
                found: found.to_owned(),
            });
        }
        pair.name = me.name.clone();
        pair.metadata = sys
            .iter()
            .find(|n| n.interface == me.interface && n.index == me.index + 1)
            .and_then(|m| Some(node.parent()?.join(m.path.file_name()?)));
    }
    Ok(CameraNodes {
        serial: serial.to_owned(),
        pairs: vec![pair],
        from_by_id: false,
        via: Some(path.to_owned()),
    })
}

/// Finds the camera with `serial`: the udev link `<dev>/dexrig/<serial>-depth` when there is
/// one ([`camera_at`]), else sysfs, then `/dev/v4l/by-id`.
///
/// # Errors
/// A udev link that leads nowhere, no video devices at all, or none with this serial (the
/// error lists the serials seen).
pub fn find_camera(roots: &DiscoveryRoots, serial: &str) -> Result<CameraNodes, DiscoverError> {
    let link = udev_depth_link(roots, serial);
    if std::fs::symlink_metadata(&link).is_ok() {
        return camera_at(roots, &link, serial);
    }
    let sys = scan_sysfs(roots, serial)?;
    let mine: Vec<VideoNode> = sys
        .iter()
        .filter(|n| n.serial.as_deref() == Some(serial))
        .cloned()
        .collect();
    if !mine.is_empty() {
        return Ok(CameraNodes {
            serial: serial.to_owned(),
            pairs: pair_nodes(&mine),
            from_by_id: false,
            via: None,
        });
    }
    let by_id = scan_by_id(roots, serial)?;
    let mine: Vec<VideoNode> = by_id
        .iter()
        .filter(|n| n.serial.as_deref() == Some(serial))
        .cloned()
        .collect();
    if !mine.is_empty() {
        return Ok(CameraNodes {
            serial: serial.to_owned(),
            pairs: pair_nodes(&mine),
            from_by_id: true,
            via: None,
        });
    }
    if sys.is_empty() && by_id.is_empty() {
        return Err(DiscoverError::NoDevices {
            serial: serial.to_owned(),
            sysfs: roots.sysfs.join("class/video4linux").display().to_string(),
            by_id: roots.dev.join("v4l/by-id").display().to_string(),
        });
    }
    let mut seen: Vec<String> = sys
        .iter()
        .chain(&by_id)
        .filter_map(|n| n.serial.clone())
        .collect();
    seen.sort();
    seen.dedup();
    Err(DiscoverError::NotFound {
        serial: serial.to_owned(),
        seen,
        devices: sys.len().max(by_id.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    struct Tree(PathBuf);

    impl Tree {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "dexrig-discover-{tag}-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(d.join("sys/class/video4linux")).unwrap();
            std::fs::create_dir_all(d.join("dev")).unwrap();
            Self(d)
        }
        fn roots(&self) -> DiscoveryRoots {
            DiscoveryRoots {
                sysfs: self.0.join("sys"),
                dev: self.0.join("dev"),
            }
        }
        /// A USB device `usb` (e.g. "2-1") with `serial`, and video node `video<n>` with
        /// `index` on interface `iface` (e.g. "1.0"), as the kernel lays them out.
        fn node(&self, usb: &str, serial: Option<&str>, iface: &str, n: u32, index: u32) {
            let dev = self.0.join("sys/devices/pci0000:00/usb2").join(usb);
            std::fs::create_dir_all(&dev).unwrap();
            if let Some(s) = serial {
                std::fs::write(dev.join("serial"), format!("{s}\n")).unwrap();
            }
            let last = Path::new(usb).file_name().unwrap().to_string_lossy();
            let ifdir = dev.join(format!("{last}:{iface}"));
            let vdir = ifdir.join(format!("video4linux/video{n}"));
            std::fs::create_dir_all(&vdir).unwrap();
            std::fs::write(vdir.join("name"), "Intel(R) RealSense(TM) Depth Ca\n").unwrap();
            std::fs::write(vdir.join("index"), format!("{index}\n")).unwrap();
            symlink("../..", vdir.join("device")).unwrap();
            symlink(
                &vdir,
                self.0.join(format!("sys/class/video4linux/video{n}")),
            )
            .unwrap();
        }
        fn by_id(&self, serial: &str, index: u32, n: u32) {
            let d = self.0.join("dev/v4l/by-id");
            std::fs::create_dir_all(&d).unwrap();
            symlink(
                format!("../../video{n}"),
                d.join(format!(
                    "usb-Intel_R__RealSense_TM__Depth_Camera_415_{serial}-video-index{index}"
                )),
            )
            .unwrap();
        }
    }

    impl Drop for Tree {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A D415: depth interface 1.0 (video0 + metadata video1), colour interface 1.3 (video2
    /// + metadata video3), node numbers offset by `base`.
    fn d415(t: &Tree, usb: &str, serial: &str, base: u32) {
        t.node(usb, Some(serial), "1.0", base, 0);
        t.node(usb, Some(serial), "1.0", base + 1, 1);
        t.node(usb, Some(serial), "1.3", base + 2, 2);
        t.node(usb, Some(serial), "1.3", base + 3, 3);
    }

    #[test]
    fn finds_depth_and_metadata_nodes_by_serial() {
        let t = Tree::new("one");
        d415(&t, "2-1", "836212060125", 0);
        let r = t.roots();
        let c = find_camera(&r, "836212060125").unwrap();
        assert!(!c.from_by_id);
        assert_eq!(c.pairs.len(), 2, "{c:?}");
        assert_eq!(c.pairs[0].video, r.dev.join("video0"));
        assert_eq!(c.pairs[0].metadata, Some(r.dev.join("video1")));
        assert_eq!(c.pairs[1].video, r.dev.join("video2"));
        assert_eq!(c.pairs[1].metadata, Some(r.dev.join("video3")));
        assert!(c.pairs[0].name.contains("RealSense"));
    }

    #[test]
    fn two_cameras_are_kept_apart() {
        let t = Tree::new("two");
        // Plugged in the "wrong" order: the second camera has the lower node numbers.
        d415(&t, "2-2", "840412060917", 0);
        d415(&t, "2-1", "836212060125", 4);
        let r = t.roots();
        let a = find_camera(&r, "836212060125").unwrap();
        assert_eq!(a.pairs[0].video, r.dev.join("video4"));
        assert_eq!(a.pairs[0].metadata, Some(r.dev.join("video5")));
        let b = find_camera(&r, "840412060917").unwrap();
        assert_eq!(b.pairs[0].video, r.dev.join("video0"));
        assert_eq!(b.pairs[0].metadata, Some(r.dev.join("video1")));
    }

    #[test]
    fn wrong_serial_lists_the_serials_seen() {
        let t = Tree::new("wrong");
        d415(&t, "2-1", "836212060125", 0);
        d415(&t, "2-2", "840412060917", 4);
        let e = find_camera(&t.roots(), "999").unwrap_err();
        let s = e.to_string();
        assert!(matches!(e, DiscoverError::NotFound { .. }), "{s}");
        assert!(
            s.contains("camera 999") && s.contains("836212060125, 840412060917"),
            "{s}"
        );
    }

    #[test]
    fn no_devices_names_both_places() {
        let t = Tree::new("none");
        let e = find_camera(&t.roots(), "836212060125").unwrap_err();
        let s = e.to_string();
        assert!(matches!(e, DiscoverError::NoDevices { .. }), "{s}");
        assert!(
            s.contains("836212060125") && s.contains("class/video4linux") && s.contains("by-id"),
            "{s}"
        );
    }

    #[test]
    fn serial_found_higher_up_and_old_kernel_without_metadata() {
        let t = Tree::new("hub");
        // No serial on the device dir itself; one on its parent (a composite device).
        t.node("2-1/2-1.4", None, "1.0", 0, 0);
        std::fs::write(
            t.0.join("sys/devices/pci0000:00/usb2/2-1/serial"),
            "836212060125\n",
        )
        .unwrap();
        let c = find_camera(&t.roots(), "836212060125").unwrap();
        assert_eq!(c.pairs.len(), 1);
        assert_eq!(c.pairs[0].metadata, None, "one node: no metadata node");
    }

    #[test]
    fn by_id_fallback_pairs_indices() {
        let t = Tree::new("byid");
        // sysfs knows the nodes but not the serial (no serial files anywhere).
        t.node("2-1", None, "1.0", 0, 0);
        t.node("2-1", None, "1.0", 1, 1);
        t.by_id("836212060125", 0, 0);
        t.by_id("836212060125", 1, 1);
        t.by_id("836212060125", 2, 2);
        t.by_id("836212060125", 3, 3);
        t.by_id("840412060917", 0, 7);
        let r = t.roots();
        let c = find_camera(&r, "836212060125").unwrap();
        assert!(c.from_by_id);
        assert_eq!(c.pairs.len(), 2, "{c:?}");
        assert_eq!(c.pairs[0].video, r.dev.join("video0"));
        assert_eq!(c.pairs[0].metadata, Some(r.dev.join("video1")));
        assert_eq!(c.pairs[1].video, r.dev.join("video2"));
        let d = find_camera(&r, "840412060917").unwrap();
        assert_eq!(d.pairs[0].video, r.dev.join("video7"));
        assert_eq!(d.pairs[0].metadata, None);
        let e = find_camera(&r, "1").unwrap_err().to_string();
        assert!(
            e.contains("836212060125") && e.contains("840412060917"),
            "{e}"
        );
    }

    /// Device node files `<dev>/video<n>` (canonicalize needs them to exist), and the udev
    /// rule's link `<dev>/dexrig/<serial>-depth` → `../video<target>`.
    fn udev_link(t: &Tree, serial: &str, target: u32, nodes: std::ops::Range<u32>) -> PathBuf {
        for n in nodes {
            std::fs::write(t.0.join(format!("dev/video{n}")), "").unwrap();
        }
        std::fs::create_dir_all(t.0.join("dev/dexrig")).unwrap();
        let link = udev_depth_link(&t.roots(), serial);
        symlink(format!("../video{target}"), &link).unwrap();
        link
    }

    #[test]
    fn the_udev_link_is_used_and_paired_with_its_metadata_node() {
        let t = Tree::new("udev");
        d415(&t, "2-2", "840412060917", 0);
        d415(&t, "2-1", "836212060125", 4);
        let link = udev_link(&t, "836212060125", 4, 0..8);
        assert!(link.ends_with("dev/dexrig/836212060125-depth"), "{link:?}");
        let r = t.roots();
        let dev = std::fs::canonicalize(&r.dev).unwrap();
        let c = find_camera(&r, "836212060125").unwrap();
        assert_eq!(c.via.as_deref(), Some(link.as_path()));
        assert_eq!(c.pairs.len(), 1, "{c:?}");
        assert_eq!(c.pairs[0].video, dev.join("video4"), "resolved");
        assert_eq!(c.pairs[0].metadata, Some(dev.join("video5")));
        assert!(c.pairs[0].name.contains("RealSense"));
        // The other camera has no link: found by its sysfs serial as before.
        let b = find_camera(&r, "840412060917").unwrap();
        assert_eq!(b.via, None);
        assert_eq!(b.pairs[0].video, r.dev.join("video0"));
        // The same path given outright, and a relative spelling of it.
        let d = camera_at(&r, &link, "836212060125").unwrap();
        assert_eq!(d.pairs, c.pairs);
        let rel = link.parent().unwrap().join("../dexrig/836212060125-depth");
        assert_eq!(camera_at(&r, &rel, "836212060125").unwrap().pairs, c.pairs);
    }

    #[test]
    fn device_paths_that_lead_nowhere_or_to_another_camera_are_refused() {
        let t = Tree::new("udevbad");
        d415(&t, "2-1", "836212060125", 0);
        d415(&t, "2-2", "840412060917", 4);
        let r = t.roots();
        // A link to camera 840412060917's node under 836212060125's name.
        udev_link(&t, "836212060125", 4, 0..8);
        let e = find_camera(&r, "836212060125").unwrap_err();
        let s = e.to_string();
        assert!(matches!(e, DiscoverError::OtherCamera { .. }), "{s}");
        assert!(
            s.contains("camera 836212060125")
                && s.contains("dexrig/836212060125-depth")
                && s.contains("video4")
                && s.contains("840412060917"),
            "{s}"
        );
        // A dangling link (camera unplugged): the error names the link.
        let dangling = udev_depth_link(&r, "111");
        symlink("../video99", &dangling).unwrap();
        let e = find_camera(&r, "111").unwrap_err();
        let s = e.to_string();
        assert!(matches!(e, DiscoverError::Device { .. }), "{s}");
        assert!(
            s.contains("camera 111") && s.contains(&dangling.display().to_string()),
            "{s}"
        );
        // A path that is not there at all, and a folder.
        let e = camera_at(&r, Path::new("/nonexistent/dexrig/x-depth"), "111")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/dexrig/x-depth"), "{e}");
        let e = camera_at(&r, &r.dev, "111").unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
    }

    #[test]
    fn a_device_sysfs_does_not_know_has_no_metadata_node() {
        let t = Tree::new("udevnosys");
        let link = udev_link(&t, "836212060125", 3, 3..4);
        let c = find_camera(&t.roots(), "836212060125").unwrap();
        assert_eq!(c.via.as_deref(), Some(link.as_path()));
        assert_eq!(c.pairs.len(), 1);
        assert!(c.pairs[0].video.ends_with("dev/video3"));
        assert_eq!(c.pairs[0].metadata, None);
    }

    #[test]
    fn by_id_names_parse() {
        assert_eq!(
            split_by_id("usb-Intel_R__RealSense_TM__Depth_Camera_415_8362-video-index1"),
            Some(("usb-Intel_R__RealSense_TM__Depth_Camera_415_8362", 1))
        );
        assert_eq!(split_by_id("usb-Foo_Bar-event-if00"), None);
        assert_eq!(split_by_id("usb-x-video-indexZ"), None);
    }
}
