#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The daemon configuration's numeric keys are checked against their ranges when the file is
//! parsed: every out-of-range value is an error naming the file and the key (`solver.threads =
//! 100000` once started 100,000 solver threads and ignored SIGTERM for 15 min; `rotate_mb = 0`
//! wrote a file per message). And `systemd/fitd.example.toml` documents every key the
//! deserializer knows, with a comment, and its values pass the checks.

use std::path::Path;

use dexrig_track::config::{parse, ConfigFile};

const FILE: &str = "ranges-fitd.toml";
const OK: &str = "[cameras]\nsim = 2\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n";

/// `section` with `line` added to the minimal sim config.
fn with(section: &str, line: &str) -> String {
    if section == "object" {
        format!("{OK}{line}\n")
    } else if section == "cameras" {
        OK.replacen("[cameras]\n", &format!("[cameras]\n{line}\n"), 1)
    } else {
        format!("{OK}[{section}]\n{line}\n")
    }
}

fn error_of(text: &str) -> String {
    match parse(text, FILE, Path::new(".")) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_minimal_config_is_accepted() {
    parse(OK, FILE, Path::new(".")).unwrap();
}

#[test]
fn every_out_of_range_numeric_key_is_refused_naming_it() {
    let cases: &[(&str, &str, &str)] = &[
        ("cameras", "fps = 0.0", "cameras.fps"),
        ("cameras", "fps = 1e9", "cameras.fps"),
        ("cameras", "fps = nan", "cameras.fps"),
        ("cameras", "fps = 1e-5", "cameras.fps"),
        ("workspace", "min = [-1e9, 0.0, 0.0]", "workspace.min"),
        ("workspace", "max = [1e9, 1.0, 1.0]", "workspace.max"),
        ("workspace", "min_depth_m = -1.0", "workspace.min_depth_m"),
        ("workspace", "max_depth_m = inf", "workspace.max_depth_m"),
        ("workspace", "max_depth_m = 1e6", "workspace.max_depth_m"),
        ("workspace", "pixel_stride = 0", "workspace.pixel_stride"),
        ("workspace", "pixel_stride = 100000", "workspace.pixel_stride"),
        ("workspace", "edge_step_m = -0.1", "workspace.edge_step_m"),
        ("workspace", "edge_step_m = 5.0", "workspace.edge_step_m"),
        (
            "object",
            "[[object]]\nname = \"b\"\nbuiltin = \"box\"\nycb_id = 0",
            "object[1].ycb_id",
        ),
        (
            "object",
            "[[object]]\nname = \"b\"\nbuiltin = \"box\"\ninitial = { translation = [1e9, 0.0, 0.0] }",
            "object[1].initial.translation",
        ),
        ("hand", "betas = [1e9, 0, 0, 0, 0, 0, 0, 0, 0, 0]", "hand.betas"),
        ("hand", "scale = 0.0", "hand.scale"),
        ("solver", "threads = 100000", "solver.threads"),
        ("solver", "threads = 257", "solver.threads"),
        ("solver", "max_points = 10", "solver.max_points"),
        ("solver", "max_points = 100000000", "solver.max_points"),
        ("solver", "points = 10", "solver.points"),
        ("solver", "min_points = 1", "solver.min_points"),
        ("solver", "max_passes = 1000", "solver.max_passes"),
        ("solver", "min_passes = 0", "solver.min_passes"),
        ("solver", "target_load = 0.0", "solver.target_load"),
        ("solver", "voxel_m = 0.0", "solver.voxel_m"),
        ("solver", "voxel_m = 1e-9", "solver.voxel_m"),
        ("solver", "voxel_m = 10.0", "solver.voxel_m"),
        ("solver", "prior = -1.0", "solver.prior"),
        ("solver", "prior = 1e300", "solver.prior"),
        ("solver", "min_inliers = 1000000", "solver.min_inliers"),
        ("solver", "max_rms_mm = 0.0", "solver.max_rms_mm"),
        ("solver", "max_rms_mm = 1e9", "solver.max_rms_mm"),
        ("solver", "loss_rise = 0.5", "solver.loss_rise"),
        ("solver", "loss_rise = 1e9", "solver.loss_rise"),
        ("solver", "loss_collapse = 1.0", "solver.loss_collapse"),
        ("solver", "loss_sustain = 0", "solver.loss_sustain"),
        ("solver", "loss_sustain = 4000000000", "solver.loss_sustain"),
        ("solver", "reinit_after = 0", "solver.reinit_after"),
        ("solver", "reinit_after = 4000000000", "solver.reinit_after"),
        ("ingest", "deadline_ms = 0.0", "ingest.deadline_ms"),
        ("ingest", "deadline_ms = 1e12", "ingest.deadline_ms"),
        ("ingest", "absent_after_ms = -1.0", "ingest.absent_after_ms"),
        ("ingest", "absent_after_ms = 1e12", "ingest.absent_after_ms"),
        ("logging", "depth_every = 0", "logging.depth_every"),
        ("logging", "depth_every = 4000000000", "logging.depth_every"),
        ("logging", "snapshot_s = 0.0", "logging.snapshot_s"),
        ("logging", "snapshot_s = 1e12", "logging.snapshot_s"),
        ("logging", "queue = 0", "logging.queue"),
        ("logging", "queue = 100000000", "logging.queue"),
        ("logging", "rotate_mb = 0", "logging.rotate_mb"),
        ("logging", "rotate_mb = 1", "logging.rotate_mb"),
        ("logging", "rotate_s = 0", "logging.rotate_s"),
        ("logging", "rotate_s = 1", "logging.rotate_s"),
    ];
    for (section, line, key) in cases {
        let text = with(section, line);
        let e = error_of(&text);
        assert!(
            e.contains(&format!("key '{key}'")) && e.contains(FILE),
            "[{section}] {line}: {e}"
        );
    }
    // Negative integers and values past the integer type are type errors naming the key.
    for (section, line, key) in [
        ("solver", "threads = -1", "threads"),
        ("logging", "rotate_mb = -5", "rotate_mb"),
        ("logging", "queue = 1e3", "queue"),
    ] {
        let e = error_of(&with(section, line));
        assert!(
            e.contains(key) && e.contains(FILE),
            "[{section}] {line}: {e}"
        );
    }
}

#[test]
fn values_at_the_ends_of_the_ranges_are_accepted() {
    for (section, line) in [
        ("cameras", "fps = 0.1"),
        ("cameras", "fps = 10000.0"),
        ("solver", "threads = 0"),
        ("solver", "threads = 256"),
        ("solver", "voxel_m = 0.1"),
        ("solver", "min_inliers = 0"),
        ("solver", "reinit_after = 1"),
        ("logging", "rotate_mb = 16"),
        ("logging", "rotate_mb = 1099511627776"),
        ("logging", "rotate_s = 10"),
        ("logging", "rotate_s = 3153600000"),
        ("logging", "queue = 4096"),
        ("logging", "snapshot_s = 0.001"),
        ("workspace", "pixel_stride = 64"),
        ("ingest", "deadline_ms = 10000.0"),
    ] {
        let text = with(section, line);
        if let Err(e) = parse(&text, FILE, Path::new(".")) {
            panic!("[{section}] {line}: {e}");
        }
    }
}

/// The keys the deserializer of one section knows, from its own "unknown field" error (serde
/// lists the expected fields), so the list cannot fall behind the structs.
fn known_keys(section: &str) -> Vec<String> {
    let text = match section {
        "" => format!("zz_unknown_key = 1\n{OK}"),
        "object.initial" => format!(
            "{OK}[[object]]\nname = \"b\"\nbuiltin = \"box\"\ninitial = {{ translation = [0.0, 0.0, 0.0], zz_unknown_key = 1 }}\n"
        ),
        s => with(s, "zz_unknown_key = 1"),
    };
    let e = toml::from_str::<ConfigFile>(&text).unwrap_err().to_string();
    let tail = e
        .split("expected")
        .nth(1)
        .unwrap_or_else(|| panic!("{section}: no field list in: {e}"));
    let keys: Vec<String> = tail
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect();
    assert!(!keys.is_empty(), "{section}: {e}");
    keys
}

/// The example's text of `[section]` (or `[[object]]`), up to the next section header.
fn section_text<'a>(example: &'a str, header: &str) -> &'a str {
    let start = example
        .find(&format!("\n{header}"))
        .unwrap_or_else(|| panic!("the example has no {header}"));
    let rest = &example[start + 1..];
    let end = rest[1..].find("\n[").map_or(rest.len(), |i| i + 1);
    &rest[..end]
}

/// The line of `text` that sets `key` (commented out or not): `key =` after a line start, `#`,
/// `{`, `,` or a space.
fn key_line<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find(|l| {
        l.match_indices(key).any(|(i, _)| {
            let before = l[..i].chars().next_back();
            let after = l[i + key.len()..].trim_start();
            before.is_none_or(|c| matches!(c, ' ' | '#' | '{' | ',')) && after.starts_with('=')
        })
    })
}

#[test]
fn the_example_config_lists_and_comments_every_key() {
    let example = include_str!("../../systemd/fitd.example.toml");
    // Every section the deserializer knows is in the example.
    let sections = known_keys("");
    for s in &sections {
        let header = if s == "object" {
            "[[object]]".to_owned()
        } else {
            format!("[{s}]")
        };
        assert!(example.contains(&header), "the example lacks {header}");
    }
    let mut checked = 0;
    for s in &sections {
        let (header, keys) = if s == "object" {
            ("[[object]]".to_owned(), known_keys("object"))
        } else {
            (format!("[{s}]"), known_keys(s))
        };
        let text = section_text(example, &header);
        for k in &keys {
            let line = key_line(text, k)
                .unwrap_or_else(|| panic!("the example's {header} does not list `{k}`"));
            // A comment after the value (for a commented-out key: a second `#`).
            let body = line.trim_start().trim_start_matches('#');
            assert!(
                body.contains('#'),
                "{header} {k}: no comment (unit, range, default) on `{line}`"
            );
            checked += 1;
        }
    }
    // `initial`'s own keys.
    let objects = section_text(example, "[[object]]");
    for k in known_keys("object.initial") {
        assert!(
            key_line(objects, &k).is_some(),
            "object.initial.{k} missing"
        );
        checked += 1;
    }
    assert!(checked >= 50, "only {checked} keys checked");
}

#[test]
fn the_example_configs_values_pass_the_checks() {
    let example = include_str!("../../systemd/fitd.example.toml");
    // The rig file and mesh are the rig's own: swap them for the built-in sim rig and shape.
    let text = example
        .replace("rig_file = \"rig.toml\"", "sim = 2")
        .lines()
        .map(|l| {
            if l.starts_with("mesh = ") {
                "builtin = \"cylinder\""
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(text, example);
    let r = parse(&text, FILE, Path::new(".")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.logging.rotate_mb, 4096);
    assert_eq!(r.solver.threads, 0);
}

/// `dexrig-fitd` with `args`: (exit code, stderr).
fn fitd(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-fitd"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_huge_or_bad_seconds_flag_is_an_error_naming_it_not_a_panic() {
    let dir = std::env::temp_dir().join(format!("dexrig-seconds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("fitd.toml");
    std::fs::write(&cfg, OK).unwrap();
    let cfg = cfg.display().to_string();
    for s in ["1e30", "1e300", "inf", "nan", "-1", "0"] {
        let (code, err) = fitd(&["--config", &cfg, "--no-log", &format!("--seconds={s}")]);
        assert_eq!(code, Some(2), "--seconds {s}: {err}");
        assert!(
            err.contains("--seconds") && !err.contains("panicked"),
            "--seconds {s}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_config_is_reported_once_without_repeated_text() {
    let path = "/nonexistent/dexrig/fitd.toml";
    let (code, err) = fitd(&["--config", path]);
    assert_eq!(code, Some(2), "{err}");
    let os = std::io::Error::from(std::io::ErrorKind::NotFound).to_string();
    let os = std::fs::read("/nonexistent/dexrig/fitd.toml")
        .err()
        .map_or(os, |e| e.to_string());
    assert_eq!(err.matches(path).count(), 1, "{err}");
    assert_eq!(err.matches(&os).count(), 1, "{os}: {err}");
}
