#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Deployment as a distribution would ship it (`systemd/`):
//! - the units, installed by `systemd/install.sh` into a temporary prefix with the real
//!   binaries of target/release, pass `systemd-analyze verify`;
//! - `systemd-analyze security --offline=true` rates `dexrig-fitd.service` at an overall
//!   exposure ≤ 2.0 and `dexrig-capture@.service` ≤ 3.0 (both printed; `--nocapture`);
//! - install.sh is idempotent (a second run changes no file), never overwrites an edited
//!   `/etc/dexrig/fitd.toml`, writes nothing with `--dry-run`, touches no user under a prefix;
//! - the udev rule is well formed (`udevadm verify` too, where udevadm has it);
//! - the shipped iceoryx2 config is what a real process loads, without iceoryx2's "No config
//!   file was loaded" warning, and a broken one is refused naming file and key;
//! - the iceoryx2 folder is the same in the iceoryx2 config, the tmpfiles entry and both
//!   units' `ReadWritePaths=`.
//!
//! Without systemd-analyze the systemd checks skip with a message, except under CI=true,
//! where its absence is a failure (CI is a Debian machine with systemd 252).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The checkout's root.
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn systemd_dir() -> PathBuf {
    repo().join("systemd")
}

/// An executable named `name` on PATH.
fn which(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// systemd-analyze, or `None` (after a message) where it is absent and CI is not "true".
fn systemd_analyze(test: &str) -> Option<PathBuf> {
    let found = which("systemd-analyze");
    if found.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "{test}: systemd-analyze is not installed, and CI=true: install systemd"
        );
        eprintln!("{test}: skipped: systemd-analyze is not installed (it is part of systemd)");
    }
    found
}

/// A scratch folder, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("dexrig-deploy-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Runs `systemd/install.sh ARGS` with the binaries of target/release; panics with its
/// output when it fails.
fn install(args: &[&str]) -> String {
    let bin = dexrig::launch::find_bin_dir().unwrap();
    assert!(
        bin.join("dexrig").is_file(),
        "{}: no dexrig binary; cargo build --release --workspace --bins",
        bin.display()
    );
    let o = Command::new("bash")
        .arg(systemd_dir().join("install.sh"))
        .args(args)
        .arg("--bindir-from")
        .arg(&bin)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "install.sh {args:?} failed:\n{t}");
    t
}

/// One entry of a [`snapshot`]: mode, size (bytes), mtime (ns), and the content of files
/// under 1 MB (the binaries are compared by size and mtime).
type Entry = (u32, u64, i128, Option<Vec<u8>>);

/// Every entry under `root`, by relative path.
fn snapshot(root: &Path) -> BTreeMap<PathBuf, Entry> {
    use std::os::unix::fs::MetadataExt;
    let mut out = BTreeMap::new();
    let mut todo = vec![root.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let md = std::fs::symlink_metadata(&p).unwrap();
            if md.is_dir() {
                todo.push(p.clone());
            }
            let content = (md.is_file() && md.len() < 1 << 20).then(|| std::fs::read(&p).unwrap());
            let mtime = i128::from(md.mtime()) * 1_000_000_000 + i128::from(md.mtime_nsec());
            out.insert(
                p.strip_prefix(root).unwrap().to_path_buf(),
                (md.mode(), md.len(), mtime, content),
            );
        }
    }
    out
}

/// `systemd-analyze security --offline=true <unit>`: the overall exposure level.
fn exposure(analyze: &Path, unit: &Path) -> f64 {
    let o = Command::new(analyze)
        .args(["security", "--offline=true", "--no-pager"])
        .arg(unit)
        .output()
        .unwrap();
    let t = text(&o);
    let line = t
        .lines()
        .find(|l| l.contains("Overall exposure level for"))
        .unwrap_or_else(|| panic!("{}: no overall exposure level in:\n{t}", unit.display()));
    // "→ Overall exposure level for dexrig-fitd.service: 0.4 SAFE 😀"
    let after = line.rsplit_once(": ").unwrap().1;
    after
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{}: unreadable exposure in '{line}'", unit.display()))
}

#[test]
fn the_installed_units_verify_clean_and_the_exposure_meets_the_goals() {
    let test = "deploy units";
    let Some(analyze) = systemd_analyze(test) else {
        return;
    };
    let p = Scratch::new("units");
    let prefix = p.0.join("root");
    install(&["--prefix", prefix.to_str().unwrap()]);
    let units = prefix.join("etc/systemd/system");
    // They point at the prefix's binaries and configs, which exist.
    for (u, bin) in [
        ("dexrig-fitd.service", "dexrig-fitd"),
        ("dexrig-capture@.service", "dexrig-capture"),
    ] {
        let t = std::fs::read_to_string(units.join(u)).unwrap();
        let exec = t
            .lines()
            .find_map(|l| l.strip_prefix("ExecStart="))
            .unwrap_or_else(|| panic!("{u}: no ExecStart="));
        let want = prefix.join("usr/local/bin").join(bin);
        assert!(
            exec.starts_with(want.to_str().unwrap()) && want.is_file(),
            "{u}: ExecStart={exec}"
        );
        assert!(
            exec.contains(prefix.join("etc/dexrig/").to_str().unwrap()),
            "{u}: ExecStart={exec}"
        );
    }
    // verify: the target, the daemon and an instance of the template (a copy under its
    // instance name, beside the others so the target and the ordering units resolve).
    let vdir = p.0.join("verify");
    std::fs::create_dir_all(&vdir).unwrap();
    for u in [
        "dexrig.target",
        "dexrig-fitd.service",
        "dexrig-capture@.service",
    ] {
        std::fs::copy(units.join(u), vdir.join(u)).unwrap();
    }
    std::fs::copy(
        units.join("dexrig-capture@.service"),
        vdir.join("dexrig-capture@836212060125.service"),
    )
    .unwrap();
    let o = Command::new(&analyze)
        .arg("verify")
        .arg(vdir.join("dexrig.target"))
        .arg(vdir.join("dexrig-fitd.service"))
        .arg(vdir.join("dexrig-capture@836212060125.service"))
        .output()
        .unwrap();
    let t = text(&o);
    let findings: Vec<&str> = t.lines().filter(|l| l.contains("dexrig")).collect();
    eprintln!(
        "{test}: systemd-analyze verify: exit {:?}, {} finding(s) on the dexrig units",
        o.status.code(),
        findings.len()
    );
    assert!(
        o.status.success() && findings.is_empty(),
        "systemd-analyze verify is not clean:\n{t}"
    );
    // The exposure of the units as shipped (and as installed: only paths differ).
    let mut worst = Vec::new();
    for (u, goal) in [
        ("dexrig-fitd.service", 2.0),
        ("dexrig-capture@.service", 3.0),
    ] {
        let shipped = exposure(&analyze, &systemd_dir().join(u));
        let installed = exposure(&analyze, &units.join(u));
        eprintln!(
            "{test}: systemd-analyze security --offline=true {u}: overall exposure {shipped:.1} \
             (goal <= {goal:.1}; as installed {installed:.1})"
        );
        worst.push((u, shipped.max(installed), goal));
    }
    for (u, e, goal) in worst {
        assert!(e <= goal, "{u}: overall exposure {e} > {goal}");
    }
}

#[test]
fn install_is_idempotent_keeps_edited_configs_and_dry_run_writes_nothing() {
    let s = Scratch::new("install");
    // --dry-run into a prefix that does not exist, and into an empty one: nothing written.
    let absent = s.0.join("absent");
    let out = install(&["--prefix", absent.to_str().unwrap(), "--dry-run"]);
    assert!(
        !absent.exists(),
        "--dry-run created {}:\n{out}",
        absent.display()
    );
    assert!(
        out.contains("would install") && out.contains("dexrig-fitd.service"),
        "{out}"
    );
    let empty = s.0.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    install(&["--prefix", empty.to_str().unwrap(), "--dry-run"]);
    assert!(
        snapshot(&empty).is_empty(),
        "--dry-run wrote into {}",
        empty.display()
    );

    let passwd = std::fs::read("/etc/passwd").ok();
    let group = std::fs::read("/etc/group").ok();
    let prefix = s.0.join("root");
    let p = prefix.to_str().unwrap();
    let first = install(&["--prefix", p]);
    let a = snapshot(&prefix);
    for f in [
        "usr/local/bin/dexrig",
        "usr/local/bin/dexrig-fitd",
        "usr/local/bin/dexrig-capture",
        "etc/systemd/system/dexrig.target",
        "etc/systemd/system/dexrig-fitd.service",
        "etc/systemd/system/dexrig-capture@.service",
        "etc/dexrig/rig.toml",
        "etc/dexrig/fitd.toml",
        "etc/dexrig/iceoryx2.toml",
        "etc/udev/rules.d/99-dexrig-realsense.rules",
        "etc/tmpfiles.d/dexrig.conf",
    ] {
        assert!(a.contains_key(Path::new(f)), "{f} not installed:\n{first}");
    }
    assert_eq!(
        a[Path::new("usr/local/bin/dexrig-fitd")].0 & 0o777,
        0o755,
        "binary mode"
    );
    assert_eq!(
        std::fs::read(prefix.join("etc/dexrig/fitd.toml")).unwrap(),
        std::fs::read(systemd_dir().join("fitd.example.toml")).unwrap()
    );
    // Second run: nothing changes (not even a file's mtime).
    let second = install(&["--prefix", p]);
    assert_eq!(
        snapshot(&prefix),
        a,
        "the second run changed files:\n{second}"
    );
    assert!(second.contains("nothing to do"), "{second}");
    // An edited config is kept; a deleted one comes back.
    let fitd = prefix.join("etc/dexrig/fitd.toml");
    let edited = "# edited on this rig\n[cameras]\nrig_file = \"rig.toml\"\n";
    std::fs::write(&fitd, edited).unwrap();
    std::fs::remove_file(prefix.join("etc/dexrig/rig.toml")).unwrap();
    let third = install(&["--prefix", p]);
    assert_eq!(std::fs::read_to_string(&fitd).unwrap(), edited, "{third}");
    assert!(
        third.contains("kept") && third.contains("fitd.toml"),
        "{third}"
    );
    assert!(prefix.join("etc/dexrig/rig.toml").is_file(), "{third}");
    // No user or group was made on this system.
    assert_eq!(
        std::fs::read("/etc/passwd").ok(),
        passwd,
        "/etc/passwd changed"
    );
    assert_eq!(
        std::fs::read("/etc/group").ok(),
        group,
        "/etc/group changed"
    );
    assert!(first.contains("user: not touched"), "{first}");
    // Bad arguments are refused with a message.
    let o = Command::new("bash")
        .arg(systemd_dir().join("install.sh"))
        .args(["--prefix", p, "--bindir-from"])
        .arg(s.0.join("no-such-dir"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("no-such-dir/dexrig"), "{}", text(&o));
}

/// One key of a udev rule line: `KEY`, `KEY{attr}` then an operator and a quoted value.
fn udev_key(token: &str) -> Result<(String, &'static str), String> {
    const OPS: [&str; 6] = ["==", "!=", "+=", "-=", ":=", "="];
    let (at, op) = OPS
        .iter()
        .filter_map(|op| token.find(op).map(|i| (i, *op)))
        .min_by_key(|(i, op)| (*i, std::cmp::Reverse(op.len())))
        .ok_or_else(|| format!("'{token}': no operator"))?;
    let (key, value) = (&token[..at], &token[at + op.len()..]);
    if !(value.len() >= 2 && value.starts_with('"') && value.ends_with('"')) {
        return Err(format!("'{token}': the value is not quoted"));
    }
    let name = key.split('{').next().unwrap_or(key);
    const KEYS: [&str; 14] = [
        "ACTION",
        "SUBSYSTEM",
        "SUBSYSTEMS",
        "KERNEL",
        "KERNELS",
        "ATTR",
        "ATTRS",
        "ENV",
        "GROUP",
        "MODE",
        "SYMLINK",
        "GOTO",
        "LABEL",
        "TAG",
    ];
    if !KEYS.contains(&name) || (key.contains('{') && !key.ends_with('}')) {
        return Err(format!("'{token}': unknown key '{key}'"));
    }
    let matching = matches!(op, "==" | "!=");
    let is_match_key = !matches!(
        name,
        "GROUP" | "MODE" | "SYMLINK" | "GOTO" | "LABEL" | "TAG"
    );
    if matching != is_match_key && name != "ENV" {
        return Err(format!("'{token}': {key} does not take {op}"));
    }
    Ok((format!("{key}{op}{value}"), op))
}

#[test]
fn the_udev_rule_is_well_formed() {
    let path = systemd_dir().join("99-dexrig-realsense.rules");
    let rule = std::fs::read_to_string(&path).unwrap();
    let mut labels = Vec::new();
    let mut gotos = Vec::new();
    let mut keys = Vec::new();
    for (n, line) in rule.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        for token in line.split(", ") {
            let (k, _) = udev_key(token.trim())
                .unwrap_or_else(|e| panic!("{}:{}: {e}", path.display(), n + 1));
            if let Some(l) = k.strip_prefix("LABEL=") {
                labels.push(l.to_owned());
            }
            if let Some(g) = k.strip_prefix("GOTO=") {
                gotos.push(g.to_owned());
            }
            keys.push(k);
        }
    }
    for g in &gotos {
        assert!(labels.contains(g), "GOTO={g} has no LABEL");
    }
    for want in [
        "ATTRS{idVendor}==\"8086\"",
        "ATTR{index}==\"0\"",
        "MODE=\"0660\"",
        "GROUP=\"video\"",
        "SYMLINK+=\"dexrig/$attr{serial}-depth\"",
    ] {
        assert!(keys.iter().any(|k| k == want), "no {want} in the rule");
    }
    // The link name the rule makes is the one the capture process looks for.
    let roots = dexrig_capture::discover::DiscoveryRoots::default();
    assert_eq!(
        dexrig_capture::discover::udev_depth_link(&roots, "836212060125"),
        Path::new("/dev/dexrig/836212060125-depth")
    );
    // udevadm's own check, where there is one (systemd >= 253 has `udevadm verify`).
    match which("udevadm") {
        None => eprintln!("udev rule: udevadm is not installed; checked by the parser above only"),
        Some(udevadm) => {
            let help = Command::new(&udevadm).args(["verify", "--help"]).output();
            if help.is_ok_and(|o| o.status.success()) {
                let o = Command::new(&udevadm)
                    .arg("verify")
                    .arg(&path)
                    .output()
                    .unwrap();
                eprintln!("udev rule: udevadm verify: {}", text(&o).trim());
                assert!(o.status.success(), "udevadm verify:\n{}", text(&o));
            } else {
                eprintln!("udev rule: this udevadm has no `verify` (systemd < 253); checked by the parser above only");
            }
        }
    }
}

#[test]
fn the_parser_above_refuses_broken_udev_lines() {
    assert!(udev_key("ATTRS{idVendor}==\"8086\"").is_ok());
    assert!(udev_key("ATTRS{idVendor}==8086").is_err(), "unquoted");
    assert!(
        udev_key("SYMLINK==\"x\"").is_err(),
        "assignment key matched"
    );
    assert!(udev_key("KERNEL=\"video*\"").is_err(), "match key assigned");
    assert!(udev_key("ATTRS{idVendor\"8086\"").is_err(), "no operator");
    assert!(udev_key("SYMLNK+=\"x\"").is_err(), "unknown key");
}

/// A sim capture process (3 frames) with `config` as `$DEXRIG_ICEORYX2_CONFIG` (`None`:
/// the variable removed).
fn capture_with(bin: &Path, config: Option<&Path>) -> Output {
    let mut c = Command::new(bin.join("dexrig-capture"));
    c.args(["--source", "sim", "--camera", "0", "--frames", "3"])
        .args(["--rig", &format!("deploy{}", std::process::id())]);
    match config {
        Some(p) => c.env("DEXRIG_ICEORYX2_CONFIG", p),
        None => c.env_remove("DEXRIG_ICEORYX2_CONFIG"),
    };
    c.output().unwrap()
}

#[test]
fn processes_load_the_shipped_iceoryx2_config_without_iceoryx2s_warning() {
    let s = Scratch::new("iox");
    let prefix = s.0.join("root");
    install(&["--prefix", prefix.to_str().unwrap()]);
    let bin = prefix.join("usr/local/bin");
    let cfg = prefix.join("etc/dexrig/iceoryx2.toml");
    let warning = "No config file was loaded";
    for (what, config) in [
        ("the installed file", Some(cfg.as_path())),
        ("no variable", None),
    ] {
        let o = capture_with(&bin, config);
        let t = text(&o);
        assert!(o.status.success(), "{what}: capture failed:\n{t}");
        assert!(t.contains("published=3"), "{what}:\n{t}");
        assert!(
            !t.contains(warning),
            "{what}: iceoryx2's warning is back:\n{t}"
        );
    }
    // A config with a misspelt key is refused, naming the file and the key.
    let bad = s.0.join("bad.toml");
    std::fs::write(&bad, "[global]\nroot-pth = \"/tmp/elsewhere/\"\n").unwrap();
    let o = capture_with(&bin, Some(&bad));
    let t = text(&o);
    assert!(!o.status.success(), "a bad config was accepted:\n{t}");
    assert!(
        t.contains(&bad.display().to_string()) && t.contains("global.root-pth"),
        "{t}"
    );
}

#[test]
fn the_iceoryx2_folder_is_the_same_everywhere() {
    let cfg = dexrig_ipc_schema::parse_iceoryx2_config(
        &std::fs::read_to_string(systemd_dir().join("iceoryx2.toml")).unwrap(),
    )
    .unwrap();
    let root = cfg.global.root_path().to_string();
    let root = root.trim_end_matches('/');
    let tmpfiles = std::fs::read_to_string(systemd_dir().join("dexrig-tmpfiles.conf")).unwrap();
    let entry = tmpfiles
        .lines()
        .find(|l| l.starts_with("d "))
        .expect("a d line");
    let f: Vec<&str> = entry.split_whitespace().collect();
    assert_eq!(f.get(1).copied(), Some(root), "{entry}");
    assert_eq!(
        f.get(3..5),
        Some(&["dexrig", "dexrig"][..]),
        "owner: {entry}"
    );
    for u in ["dexrig-fitd.service", "dexrig-capture@.service"] {
        let t = std::fs::read_to_string(systemd_dir().join(u)).unwrap();
        let rw: Vec<&str> = t
            .lines()
            .filter_map(|l| l.strip_prefix("ReadWritePaths="))
            .flat_map(|v| v.split_whitespace())
            .collect();
        assert!(
            rw.contains(&root) && rw.contains(&"/dev/shm"),
            "{u}: ReadWritePaths={rw:?}"
        );
        for keep in ["PrivateTmp=no", "PrivateIPC=no", "RemoveIPC=no"] {
            assert!(t.lines().any(|l| l == keep), "{u}: no {keep}");
        }
    }
}
