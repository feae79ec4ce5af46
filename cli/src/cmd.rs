//! What the subcommands' entries share: the output rule, the stop handler of the one-shot
//! writers, the JSON printer, the mesh argument (`builtin:NAME` or a file) and the sim scene's
//! flags of `dexrig demo` and `dexrig bench accuracy`.

use std::path::Path;

use anyhow::Context;

use dexrig_fit::mesh::shapes::{builtin, BUILTIN_OBJECTS};
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};

use crate::flag;

/// The sim scene and start of `dexrig demo` and `dexrig bench accuracy`.
#[derive(clap::Args, Debug)]
pub struct SceneArgs {
    /// The hand the sim renders: `webxr` (the WebXR generic hand from the data folder, not
    /// the model the tracker fits; the demo falls back to the default hand when the file is
    /// absent), `dart` (DART's hand model from the data folder, a third shape) or `default`
    /// (the tracker's own model).
    #[arg(long, default_value = "webxr", value_parser = ["default", "webxr", "dart"])]
    pub hand_model: String,
    /// The rendered hand's size (0.8–1.2).
    #[arg(long, default_value_t = 1.0, value_parser = flag::hand_scale)]
    pub hand_scale: f64,
    /// `right` or `left`.
    #[arg(long, default_value = "right", value_parser = ["right", "left"])]
    pub side: String,
    /// `none`: the daemon finds hand and objects from depth alone; `truth`: it starts (and
    /// restarts) them from the sim's truth service.
    #[arg(long, default_value = "none", value_parser = ["truth", "none"])]
    pub init: String,
    /// How the sim places its table objects (not the grasped can): `upright` (standing, as
    /// always), `resting` (each in one of its stable resting poses: a box on its side, the
    /// drill on its back; turned and shifted by --seed) or `random` (resting, plus one pair
    /// touching or one object leaning on another).
    #[arg(long, default_value = "upright", value_parser = ["upright", "resting", "random"])]
    pub objects_pose: String,
}

impl SceneArgs {
    /// `--objects-pose` as the sim's placement mode.
    pub fn objects_pose(&self) -> dexrig_capture::sim::ObjectsPose {
        dexrig_capture::sim::ObjectsPose::parse(&self.objects_pose).unwrap_or_default()
    }

    /// `--hand-model` as the sim's hand.
    ///
    /// # Errors
    /// A name the sim does not know (clap has refused it before).
    pub fn hand(&self) -> anyhow::Result<dexrig_capture::sim::SimHand> {
        dexrig_capture::sim::SimHand::parse(&self.hand_model)
            .ok_or_else(|| anyhow::anyhow!("--hand-model {}", self.hand_model))
    }

    /// `--side` as the hand's side.
    pub fn side(&self) -> dexrig_fit::hand::Side {
        if self.side == "left" {
            dexrig_fit::hand::Side::Left
        } else {
            dexrig_fit::hand::Side::Right
        }
    }
}

/// A mesh argument: `builtin:NAME` (one of the built-in objects) or a mesh file in metres
/// (repaired, with a note when it was); its name and the mesh.
///
/// # Errors
/// An unknown built-in name (the known ones listed), or a file that cannot be loaded.
pub fn load_any_mesh(spec: &str) -> anyhow::Result<(String, Mesh)> {
    if let Some(name) = spec.strip_prefix("builtin:") {
        let mesh = builtin(name).with_context(|| {
            format!(
                "unknown built-in mesh '{name}': choose one of {}",
                BUILTIN_OBJECTS.map(|o| o.0).join(", ")
            )
        })?;
        return Ok((name.to_owned(), mesh));
    }
    let path = Path::new(spec);
    let (mesh, repair) = load_mesh_repaired(path, MeshUnits::Metres)?;
    if repair.dropped_faces > 0 {
        eprintln!(
            "note: {spec}: merged {} duplicated vertices and dropped {} zero-area faces",
            repair.welded_vertices, repair.dropped_faces
        );
    }
    let name = path
        .file_stem()
        .map_or_else(|| spec.to_owned(), |s| s.to_string_lossy().into_owned());
    Ok((name, mesh))
}

/// The temporary file of `out` by the output rule (`dexrig_files`): an existing file only with
/// `force`, never one of `inputs`, a device, FIFO or folder; [`dexrig_files::OutputFile::commit`]
/// renames it into place.
///
/// # Errors
/// The output may not be written there.
pub fn output(
    out: &Path,
    force: bool,
    inputs: &[&Path],
) -> anyhow::Result<dexrig_files::OutputFile> {
    Ok(dexrig_files::OutputFile::create(
        out,
        &dexrig_files::OutputRule {
            force,
            inputs,
            what: "--out",
        },
    )?)
}

/// SIGINT, SIGTERM and SIGHUP to a one-shot command that writes a file: its temporary output
/// files are removed (an old output stays as it was; nothing partial is left) and it exits
/// with 128 + the signal: 130, 143, 129. SIGXFSZ is caught too, so a file-size limit gives a
/// write error naming the file. One handler per process: `dexrig demo` has its own
/// (ctrlc) and `dexrig replay` iceoryx2's, so neither calls this.
///
/// # Errors
/// A handler or its thread cannot be installed.
pub fn remove_outputs_on_stop(what: &'static str) -> anyhow::Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM, SIGXFSZ};
    // A file-size limit (RLIMIT_FSIZE) makes a write fail with EFBIG, reported with the
    // file's name, instead of killing the process with SIGXFSZ.
    signal_hook::flag::register(SIGXFSZ, std::sync::Arc::default())
        .context("cannot handle SIGXFSZ")?;
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])
        .context("cannot install the SIGINT/SIGTERM/SIGHUP handler")?;
    std::thread::Builder::new()
        .name("dexrig-stop".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                dexrig_files::cleanup_pending();
                let name = match sig {
                    SIGINT => "SIGINT",
                    SIGTERM => "SIGTERM",
                    _ => "SIGHUP",
                };
                eprintln!(
                    "dexrig {what}: interrupted by {name}: its unfinished output was removed"
                );
                std::process::exit(128 + sig);
            }
        })
        .context("cannot start the signal thread")?;
    Ok(())
}

/// Prints `v` as one line of JSON (the `--json` output of every command).
///
/// # Errors
/// `v` cannot be serialised.
pub fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(v)?);
    Ok(())
}

/// A `--json` command's report: one line of JSON with `json`, else `print` for a person.
///
/// # Errors
/// As [`print_json`].
pub fn report<T: serde::Serialize>(
    v: &T,
    json: bool,
    print: impl FnOnce(&T),
) -> anyhow::Result<()> {
    if json {
        print_json(v)
    } else {
        print(v);
        Ok(())
    }
}
