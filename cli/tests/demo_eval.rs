#![allow(clippy::unwrap_used, clippy::expect_used)]
//! A `dexrig demo` recording is self-contained: the daemon records the sim's truth
//! (`dexrig-fitd --record-truth`, never fitted from with init none), and `dexrig eval` scores
//! the file on its own. The hand's figures equal the demo's own "accuracy" block for the same
//! sets, matched by frame slot (the daemon records a few sets after the demo stopped watching,
//! and a demo starved of CPU may miss some; those are left out of the comparison).
//!
//! Real processes: two sim cameras and `dexrig-fitd`, which need `dexrig-fitd` and
//! `dexrig-capture` beside `dexrig` in target/release (`cargo build --release --locked --bins`).
//! The demo's hand is the project's own default hand, so no data folder is needed for it.
//! Once started from truth (the hand tracked from the first sets on any machine), once from
//! depth alone (the demo's default), where the hand is compared over the sets it was found in.
//!
//! Every JSON message of the recording validates against the JSON Schema its channel carries
//! (generated from `dexrig-recording`'s structs), checked by the Python `jsonschema` package
//! (`tests/py/validate_schemas.py`, in the venv of `scripts/setup-pyreader.sh`).

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

const DEXRIG: &str = env!("CARGO_BIN_EXE_dexrig");

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexrig-demo-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `dexrig ARGS`; returns its stdout parsed as JSON (failing with its stderr otherwise).
fn json_of(args: &[&str]) -> Value {
    let out = Command::new(DEXRIG).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "dexrig {}: {err}", args.join(" "));
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("dexrig {}: stdout is not JSON ({e}): {err}", args.join(" ")))
}

/// The Python of the reader venv: `$DEXRIG_PYTHON`, else `target/py-mcap/bin/python`.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("DEXRIG_PYTHON") {
        return p.into();
    }
    let local = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/py-mcap/bin/python");
    assert!(
        local.is_file(),
        "the Python reader venv is missing: run scripts/setup-pyreader.sh (scripts/test.sh does), or set DEXRIG_PYTHON"
    );
    local
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// Twice, one after the other (two demos side by side would share the CPU with each other as
/// well): started from the sim's truth, where the hand is tracked from the first sets on any
/// machine and its figures are compared over at least 10 sets; then found from depth alone
/// (the demo's default, the daemon recording truth it never fits from), where how soon the
/// hand is found depends on the machine, so its figures are compared over the sets it was
/// tracked in, however many.
#[test]
fn eval_scores_a_fresh_demo_recording_as_the_demo_did() {
    demo_then_eval("truth", true);
    demo_then_eval("none", false);
}

/// A 4 s, 2-camera demo with `--init INIT`, then `dexrig eval` of its recording, compared.
fn demo_then_eval(init: &str, hand_from_start: bool) {
    let d = temp_dir(init);
    let mcap = d.join("demo.mcap");
    let demo = json_of(&[
        "demo",
        "--cameras",
        "2",
        "--seconds",
        "4",
        "--hand-model",
        "default",
        "--init",
        init,
        "--out",
        mcap.to_str().unwrap(),
        "--json",
    ]);
    let acc = &demo["accuracy"];
    assert_eq!(acc["init"], init, "{acc}");
    let demo_sets = acc["sets"].as_u64().unwrap();
    let demo_mpjpe = &acc["hand_mpjpe_mm"];
    let n = usize::try_from(demo_mpjpe["n"].as_u64().unwrap()).unwrap();
    assert!(
        n >= 10 || !hand_from_start,
        "started from truth, the demo tracked the hand in only {n} of {demo_sets} sets"
    );

    let eval = json_of(&["eval", mcap.to_str().unwrap(), "--json", "--no-vsd"]);
    assert_eq!(
        eval["truth"], eval["recording"],
        "scored against the file's own /truth/poses"
    );
    let eval_sets = eval["sets"].as_u64().unwrap();
    // The daemon records until it stops, a moment after the demo stopped watching (how many
    // sets later depends on the machine's load; which sets, the comparison below checks).
    assert!(
        eval_sets >= demo_sets,
        "the demo scored {demo_sets} sets, the recording holds only {eval_sets}"
    );

    // The hand, set by set, matched by frame slot: every set the demo scored is in the
    // recording with the same MPJPE. The demo's watcher may miss sets when it is starved of
    // CPU (its `sets_unseen`); those are in the recording only, and left out here.
    let series: Vec<(u64, f64)> = eval["series"]["hand"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), f(&p[1])))
        .collect();
    let demo_series: Vec<(u64, f64)> = acc["series"]["hand"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), f(&p[1])))
        .collect();
    assert_eq!(demo_series.len(), n, "the demo's hand series against its n");
    assert!(
        series.len() >= n,
        "eval scored the hand in {} sets, the demo in {n}",
        series.len()
    );
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
    for (slot, mm) in &demo_series {
        let e = series.iter().find(|p| p.0 == *slot).unwrap_or_else(|| {
            panic!("the demo scored slot {slot}, the recording has no hand there")
        });
        assert!(
            close(e.1, *mm),
            "slot {slot}: eval {} mm, the demo {mm} mm",
            e.1
        );
    }
    if n > 0 {
        let mean = demo_series.iter().map(|p| p.1).sum::<f64>() / n as f64;
        let max = demo_series.iter().map(|p| p.1).fold(0.0, f64::max);
        assert!(
            close(mean, f(&demo_mpjpe["mean"])),
            "MPJPE over the demo's {n} sets: {mean} mm from its series, {} mm in its block",
            demo_mpjpe["mean"]
        );
        assert!(
            close(max, f(&demo_mpjpe["max"])),
            "largest MPJPE over the demo's {n} sets: {max} mm from its series, {} mm in its block",
            demo_mpjpe["max"]
        );
    }
    // Every scored slot is a set of the recording, in order.
    assert!(series.windows(2).all(|w| w[0].0 < w[1].0), "{series:?}");

    // Every object of the demo is scored or counted missed in every set.
    let objects = eval["objects"].as_object().unwrap();
    let names = acc["object_add_s_mm"].as_object().unwrap();
    assert_eq!(
        objects.keys().collect::<Vec<_>>(),
        names.keys().collect::<Vec<_>>()
    );
    for (name, o) in objects {
        let frames = o["frames"].as_u64().unwrap();
        let missed = o["missed"].as_u64().unwrap();
        assert_eq!(frames + missed, eval_sets, "{name}: {o}");
        let demo_n = names[name]["n"].as_u64().unwrap();
        assert!(
            frames >= demo_n,
            "{name}: eval scored {frames} sets, the demo {demo_n}"
        );
    }

    // Every JSON message against its channel's schema, by an independent validator.
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/py/validate_schemas.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&mcap)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "messages that do not validate against their schema: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&text).unwrap();
    for topic in ["/fit/poses", "/truth/poses", "/fit/state", "/diag/stats"] {
        let n = v["topics"][topic]["messages"].as_u64().unwrap_or(0);
        assert!(n > 0, "no {topic} message was validated: {text}");
    }
    assert_eq!(
        v["topics"]["/fit/poses"]["messages"].as_u64(),
        Some(eval_sets),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
