//! `dexrig export FIT.mcap --format dexycb|bop|hpe --out PATH`: a fitted recording's poses in
//! the files the community's tools read.
//!
//! | format | file | layout |
//! |---|---|---|
//! | `dexycb` | a `pose.npz`-like npz | `pose_y` `[F, O, 7]` float64 (`qx qy qz qw tx ty tz`, `T_world_object`, m; world = the recording's world, the master camera's frame for an imported DexYCB sequence; `0 0 0 1 0 0 0` where the object was not yet found), `pose_m` `[F, 1, 51]` float64 (the tracker's 51 hand parameters; zeros where the hand is not tracked), `frame_slot` `[F]` int64 (F = the sets, in file order) |
//! | `bop` | a BOP results CSV (`bop_toolkit_lib/inout.py` `save_bop_results`) | `scene_id,im_id,obj_id,score,R,t,time`: one row per camera, set and found object; `scene_id` = the camera's index in the configuration + 1, `im_id` = the frame slot, `obj_id` = the object's `ycb_id` (else its index + 1), `score` = the tracker's confidence, `R` 9 numbers row-major and `t` (mm) of `T_camera_object` in the recording's mesh frame, `time` = the set's fit time (s) |
//! | `hpe` | dex-ycb-toolkit's HPE result file (`hpe_eval.py` `_load_results`) | one line per camera and set with a tracked hand: 64 comma-separated numbers, the image index then 21 × (x, y, z) keypoints in mm in that camera's frame; index = camera index × F + frame slot, F = the largest frame slot + 1 (the order of dex-ycb-toolkit's dataset for one sequence) |

//!
//! **The file** follows `dexrig_files`' output rule: an existing `--out` is replaced only with
//! `--force`, the recording never (also through a link), a device, FIFO or folder never; it
//! is written to a temporary file beside it and renamed once complete, so a failed export (a
//! full disk: the error names the file) leaves no partial file and an old one intact.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use npyz::WriterBuilder;

use dexrig_fit::math::{Pose, Vec3};

use crate::fitted::{self, FitSet, Fitted};

/// The output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// `pose.npz`-like: `pose_y`, `pose_m`, `frame_slot`.
    Dexycb,
    /// BOP results CSV, per camera.
    Bop,
    /// dex-ycb-toolkit HPE result file, per camera.
    Hpe,
}

/// The command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// The fitted recording (`dexrig fit` or `dexrig-fitd` output).
    pub recording: PathBuf,
    /// The format.
    #[arg(long, value_enum)]
    pub format: Format,
    /// The file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ExportSummary {
    /// The file.
    pub out: String,
    /// Sets read.
    pub sets: usize,
    /// Rows (dexycb: frames; bop: estimates; hpe: images) written.
    pub rows: usize,
}

/// `[qx, qy, qz, qw, tx, ty, tz]` as a pose; `None` unless 7 finite numbers.
pub fn pose_of(v: &[f64]) -> Option<Pose> {
    if v.len() != 7 || v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let q = nalgebra::Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() < 1e-9 {
        return None;
    }
    Some(Pose::from_parts(
        nalgebra::Translation3::new(v[4], v[5], v[6]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    ))
}

const NO_POSE: [f64; 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

fn write_dexycb(f: &Fitted, file: &mut File, out: &Path) -> anyhow::Result<usize> {
    let n = f.sets.len();
    let o = f.config.objects.len();
    let mut pose_y = Vec::with_capacity(n * o * 7);
    let mut pose_m = Vec::with_capacity(n * 51);
    let mut slots = Vec::with_capacity(n);
    for s in &f.sets {
        for k in 0..o {
            let p = s
                .objects
                .get(k)
                .and_then(|x| x.pose_xyzw_t.as_deref())
                .filter(|v| v.len() == 7)
                .map_or(NO_POSE.to_vec(), <[f64]>::to_vec);
            pose_y.extend(p);
        }
        match s.hand.as_ref().filter(|h| h.params.len() == 51) {
            Some(h) => pose_m.extend(&h.params),
            None => pose_m.extend([0.0; 51]),
        }
        slots.push(i64::try_from(s.frame_slot).unwrap_or(i64::MAX));
    }
    let mut npz = npyz::npz::NpzWriter::new(BufWriter::new(file));
    let io = |e: std::io::Error| anyhow::anyhow!("{}: cannot write: {e}", out.display());
    {
        let mut w = npz
            .array::<f64>("pose_y", Default::default())
            .map_err(io)?
            .default_dtype()
            .shape(&[n as u64, o as u64, 7])
            .begin_nd()
            .map_err(io)?;
        w.extend(pose_y).map_err(io)?;
        w.finish().map_err(io)?;
    }
    {
        let mut w = npz
            .array::<f64>("pose_m", Default::default())
            .map_err(io)?
            .default_dtype()
            .shape(&[n as u64, 1, 51])
            .begin_nd()
            .map_err(io)?;
        w.extend(pose_m).map_err(io)?;
        w.finish().map_err(io)?;
    }
    {
        let mut w = npz
            .array::<i64>("frame_slot", Default::default())
            .map_err(io)?
            .default_dtype()
            .shape(&[n as u64])
            .begin_nd()
            .map_err(io)?;
        w.extend(slots).map_err(io)?;
        w.finish().map_err(io)?;
    }
    // Finished here, not on drop (which would swallow a full disk's error).
    let mut buffered = npz
        .zip_writer()
        .finish()
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", out.display()))?;
    buffered.flush().map_err(io)?;
    Ok(n)
}

/// Names `out` in a write error (a full disk, say).
fn named(out: &Path) -> impl Fn(std::io::Error) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{}: cannot write: {e}", out.display())
}

fn write_bop(f: &Fitted, file: &mut File, out: &Path) -> anyhow::Result<usize> {
    let io = named(out);
    let mut w = BufWriter::new(file);
    writeln!(w, "scene_id,im_id,obj_id,score,R,t,time").map_err(&io)?;
    let mut rows = 0;
    for s in &f.sets {
        for (ci, cam) in f.config.cameras.iter().enumerate() {
            let cam_inv = cam.pose.inverse();
            for (k, (spec, o)) in f.config.objects.iter().zip(&s.objects).enumerate() {
                let Some(p) = o.pose_xyzw_t.as_deref().and_then(pose_of) else {
                    continue;
                };
                let t_co = cam_inv * p;
                let r = t_co.rotation.to_rotation_matrix();
                let m = r.matrix();
                let rs: Vec<String> = (0..3)
                    .flat_map(|i| (0..3).map(move |j| (i, j)))
                    .map(|(i, j)| format!("{:?}", m[(i, j)]))
                    .collect();
                let t = t_co.translation.vector * 1000.0;
                writeln!(
                    w,
                    "{},{},{},{:?},{},{:?} {:?} {:?},{:?}",
                    ci + 1,
                    s.frame_slot,
                    spec.ycb_id.map_or(k as u64 + 1, u64::from),
                    o.fit.confidence,
                    rs.join(" "),
                    t.x,
                    t.y,
                    t.z,
                    s.fit_ms / 1000.0
                )
                .map_err(&io)?;
                rows += 1;
            }
        }
    }
    w.flush().map_err(&io)?;
    Ok(rows)
}

fn hand_keypoints(s: &FitSet) -> Option<Vec<Vec3>> {
    let h = s.hand.as_ref()?;
    (h.keypoints.len() == 21).then(|| {
        h.keypoints
            .iter()
            .map(|k| Vec3::new(k[0], k[1], k[2]))
            .collect()
    })
}

fn write_hpe(f: &Fitted, file: &mut File, out: &Path) -> anyhow::Result<usize> {
    let io = named(out);
    let frames = f
        .sets
        .iter()
        .map(|s| s.frame_slot)
        .max()
        .map_or(0, |m| m + 1);
    let mut w = BufWriter::new(file);
    let mut rows = 0;
    for (ci, cam) in f.config.cameras.iter().enumerate() {
        let cam_inv = cam.pose.inverse();
        for s in &f.sets {
            let Some(kp) = hand_keypoints(s) else {
                continue;
            };
            let index = ci as u64 * frames + s.frame_slot;
            let mut line = index.to_string();
            for k in kp {
                let c = cam_inv * nalgebra::Point3::from(k) * 1000.0;
                line.push_str(&format!(",{:?},{:?},{:?}", c.x, c.y, c.z));
            }
            writeln!(w, "{line}").map_err(&io)?;
            rows += 1;
        }
    }
    w.flush().map_err(&io)?;
    Ok(rows)
}

/// Exports.
///
/// # Errors
/// `--out` may not be written (see the module docs), the recording is not a fitted dexrig
/// recording (see [`fitted::FittedError`]), or the file cannot be written (named).
pub fn run(a: &ExportArgs) -> anyhow::Result<ExportSummary> {
    let mut out = dexrig_files::OutputFile::create(
        &a.out,
        &dexrig_files::OutputRule {
            force: a.force,
            inputs: &[&a.recording],
            what: "--out",
        },
    )?;
    let f = fitted::read(&a.recording, None)?;
    let rows = match a.format {
        Format::Dexycb => write_dexycb(&f, out.file(), &a.out)?,
        Format::Bop => write_bop(&f, out.file(), &a.out)?,
        Format::Hpe => write_hpe(&f, out.file(), &a.out)?,
    };
    out.commit()?;
    Ok(ExportSummary {
        out: a.out.display().to_string(),
        sets: f.sets.len(),
        rows,
    })
}

/// Runs `dexrig export`: SIGINT, SIGTERM and SIGHUP remove the unfinished outputs; one line
/// naming what was written.
///
/// # Errors
/// As [`run`].
pub fn command(a: ExportArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("export")?;
    let s = run(&a)?;
    println!(
        "dexrig export: {} sets into {} ({} rows)",
        s.sets, s.out, s.rows
    );
    Ok(std::process::ExitCode::SUCCESS)
}
