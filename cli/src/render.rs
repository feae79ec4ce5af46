//! `dexrig render RECORDING --at SECONDS --out view.png [--camera SERIAL | --orbit DEG]`: one
//! set of a fitted recording drawn as a PNG with the project's own z-buffer rasteriser
//! ([`dexrig_fit::render::render_hits`]), no renderer beside it.
//!
//! **What is drawn**, for the set nearest `--at` seconds after the recording's first set among
//! the sets whose depth was recorded (the daemon records depth every `[logging] depth_every`
//! sets):
//! - **the fused cloud** of that set: each recorded `/cam/<serial>/depth` frame back-projected
//!   with the recorded configuration's intrinsics and `T_world_camera`, in the camera's
//!   recorded depth unit (`dexrig.config`'s `depth_unit_m/<serial>`, 1 mm when absent), like
//!   the daemon's fusion (`[workspace]`: every `pixel_stride`-th pixel, depths within
//!   `min_depth_m`–`max_depth_m`, pixels on a depth step over `edge_step_m` dropped, cropped
//!   to the `min`–`max` box in the table frame), without its point budget: every point the
//!   crop keeps. Drawn as 2 × 2 px splats in [`CLOUD`], darker with distance;
//! - **the fitted meshes**: each object's mesh (the recorded configuration's, object frame)
//!   at its `/fit/poses` `T_world_object`, and the configuration's hand model with the set's
//!   51 hand parameters and hand shape, coloured by their **residual**: per vertex the mean
//!   distance (mm) of the cloud points whose closest point on the model lies on a triangle of
//!   that vertex (points within [`GATE_M`] of the model and nearer it than any other model),
//!   and for a vertex no such point counts for, its distance to the nearest cloud point within
//!   [`GATE_M`] ([`residuals`]); green at 0 mm, yellow at 5 mm, red at 10 mm and more
//!   ([`residual_colour`]); surface with neither is grey ([`UNOBSERVED`]). Lambert shading
//!   from a light above and left of the view, with crease-preserving smooth normals;
//! - **the truth** (`/truth/poses` of the set's frame slot, when the recording has it) as a
//!   wireframe in [`TRUTH`], drawn over everything: each object's mesh outline at its true
//!   pose (silhouette and depth steps over 1 cm) and the hand's 21 true keypoints with the 20
//!   bones between them.
//!
//! **The view**: `--camera SERIAL` is that rig camera (its intrinsics, image size and pose);
//! `--orbit DEG` (the default, at 0°) orbits the workspace centre: it looks at the
//! workspace's vertical axis (the table's z axis through the `[workspace]` box's centre), at
//! the mid-height of what is drawn ([`orbit_target`]), from DEG degrees of azimuth about that
//! axis, counted from the table's x axis towards its y axis, [`ORBIT_ELEVATION_DEG`] above the
//! table plane, from just far enough that everything drawn fits a 640 × 480 D415-like image,
//! its lens then shifted and zoomed so that what is drawn fills the image ([`orbit_camera`]).
//!
//! **The legend**, bottom left: the colour ramp from 0 to 12 mm with ticks at 0, 5 and 10 mm,
//! the grey of surface with no point near and, with truth, its cyan; with a TrueType font
//! (`$DEXRIG_FONT`, else DejaVu Sans or Liberation Sans where Debian installs them) their
//! labels, and the recording, set, time and view at the top left.
//!
//! **The file** follows `dexrig_files`' output rule, as `dexrig eval --plot`: an existing file
//! is replaced only with `--force`, the recording never, nor a device, FIFO or folder; it is
//! checked before the recording is read, and the PNG is encoded into a temporary file beside
//! it and renamed once complete.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rayon::prelude::*;

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::hand::{HandPose, NUM_KEYPOINTS, NUM_POSE_PARAMS};
use dexrig_fit::math::{look_at, Pose, Vec3};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::render::{render_hits, DepthImage, HitImage, RenderItem, NEAR_M};
use dexrig_fit::sdf::MeshSdf;
use dexrig_ipc_schema::recording::{Topic, TruthJson};
use dexrig_recording::ConfigMetadata;

use crate::fitted::{self, FitSet, Fitted, Item};

/// The command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// The fitted recording (the daemon's or `dexrig fit`'s), with depth recorded.
    pub recording: PathBuf,
    /// Seconds (s) after the recording's first set; the nearest set with recorded depth is
    /// drawn (the daemon records depth every `[logging] depth_every` sets).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub at: f64,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
    /// View from this rig camera (a serial of the recorded configuration): its intrinsics,
    /// image size and pose.
    #[arg(long, value_name = "SERIAL", conflicts_with = "orbit")]
    pub camera: Option<String>,
    /// Orbit the workspace centre: view from DEG degrees (°) of azimuth about the workspace's
    /// vertical axis (the table's z axis; from its x axis towards its y axis), 35° above the
    /// table, framing everything drawn in 640×480 px; the default view, at 0°, when neither
    /// --camera nor --orbit is given.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub orbit: Option<f64>,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Points farther than this (m) from every model colour none.
pub const GATE_M: f64 = 0.02;
/// The residual (mm) drawn red, and every residual above it.
pub const RED_MM: f64 = 10.0;
/// The orbit view's elevation above the table plane (°).
pub const ORBIT_ELEVATION_DEG: f64 = 35.0;
/// Background (8-bit RGB).
pub const BACKGROUND: [u8; 3] = [20, 22, 28];
/// The cloud's colour at its nearest (8-bit RGB); farther points are darker, to 55 %.
pub const CLOUD: [u8; 3] = [170, 180, 235];
/// Model surface that no cloud point is near, before shading (8-bit RGB).
pub const UNOBSERVED: [u8; 3] = [150, 150, 150];
/// The truth's wireframe (8-bit RGB), never shaded.
pub const TRUTH: [u8; 3] = [0, 255, 255];
/// A cloud point in front of a model surface by less than this (m) is hidden by it (the
/// surface's colour already says how far its points are; about 5 σ of a D415's depth noise
/// at 0.8 m).
const SURFACE_TIE_M: f64 = 0.008;
/// The legend's text colour (8-bit RGB).
const TEXT: [u8; 3] = [225, 225, 225];

/// The colour (8-bit RGB, unshaded) of a residual of `mm` millimetres: green (0 mm) through
/// yellow (half of [`RED_MM`]) to red ([`RED_MM`] and above).
pub fn residual_colour(mm: f64) -> [u8; 3] {
    const GREEN: [f64; 3] = [40.0, 200.0, 60.0];
    const YELLOW: [f64; 3] = [235.0, 210.0, 40.0];
    const RED: [f64; 3] = [225.0, 35.0, 35.0];
    let t = if mm.is_finite() {
        (mm / RED_MM).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let (a, b, s) = if t < 0.5 {
        (GREEN, YELLOW, t * 2.0)
    } else {
        (YELLOW, RED, t * 2.0 - 1.0)
    };
    [0, 1, 2].map(|i| (a[i] + (b[i] - a[i]) * s).round() as u8)
}

/// A triangle mesh to draw: vertices (m, world frame) and faces.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// The object's name (the configuration's), or `hand`.
    pub name: String,
    /// Vertices (m, world frame).
    pub vertices: Vec<Vec3>,
    /// Triangles, indices into `vertices`.
    pub faces: Vec<[u32; 3]>,
}

/// The truth of a set, ready to draw: the objects' meshes at their true poses (m, world) and
/// the hand's 21 keypoints (m, world, DexYCB order), when the truth has them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TruthScene {
    /// Objects at their true poses.
    pub models: Vec<Model>,
    /// The hand's true keypoints; `None` when the truth has no hand (all zeros).
    pub keypoints: Option<Vec<Vec3>>,
}

/// Everything one picture shows.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    /// The fused cloud (m, world frame).
    pub cloud: &'a [Vec3],
    /// The fitted models.
    pub models: &'a [Model],
    /// Per model, per vertex: the residual (mm) of [`residuals`]; `None`: no point near.
    pub residuals: &'a [Vec<Option<f64>>],
    /// The truth, when the recording has it.
    pub truth: Option<&'a TruthScene>,
}

/// An 8-bit RGB picture, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// `width × height × 3` bytes, row-major.
    pub rgb: Vec<u8>,
}

impl Picture {
    /// Reads an 8-bit RGB PNG (what [`run`] writes).
    ///
    /// # Errors
    /// The file cannot be read, is not a PNG, or is not 8-bit RGB.
    pub fn read_png(path: &Path) -> anyhow::Result<Self> {
        let name = path.display();
        let file = std::fs::File::open(path).with_context(|| format!("{name}: cannot open"))?;
        let mut r = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .with_context(|| format!("{name}: not a PNG"))?;
        let size = r
            .output_buffer_size()
            .with_context(|| format!("{name}: image too large"))?;
        let mut buf = vec![0u8; size];
        let info = r
            .next_frame(&mut buf)
            .with_context(|| format!("{name}: cannot decode"))?;
        if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
            bail!(
                "{name}: not an 8-bit RGB PNG ({:?}, {:?})",
                info.color_type,
                info.bit_depth
            );
        }
        buf.truncate(info.buffer_size());
        Ok(Self {
            width: info.width,
            height: info.height,
            rgb: buf,
        })
    }

    /// The colour at pixel (`u`, `v`) (column, row).
    pub fn at(&self, u: u32, v: u32) -> Option<[u8; 3]> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let i = (v as usize * self.width as usize + u as usize) * 3;
        self.rgb.get(i..i + 3).map(|p| [p[0], p[1], p[2]])
    }

    fn put(&mut self, u: i64, v: i64, c: [u8; 3]) {
        if u < 0 || v < 0 || u >= i64::from(self.width) || v >= i64::from(self.height) {
            return;
        }
        let i = (v as usize * self.width as usize + u as usize) * 3;
        if let Some(p) = self.rgb.get_mut(i..i + 3) {
            p.copy_from_slice(&c);
        }
    }
}

/// The fusion settings of the recorded `[workspace]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    /// `T_world_table`.
    pub table: Pose,
    /// The crop box's lower corner (m, table frame).
    pub min: Vec3,
    /// The crop box's upper corner (m, table frame).
    pub max: Vec3,
    /// Nearest valid depth (m, along the camera's optical axis).
    pub min_depth_m: f64,
    /// Farthest valid depth (m).
    pub max_depth_m: f64,
    /// Every n-th pixel in each direction.
    pub pixel_stride: usize,
    /// Pixels on a depth step larger than this (m) are dropped; 0 keeps them.
    pub edge_step_m: f64,
}

impl Crop {
    /// The crop box's centre (m, world frame).
    pub fn centre(&self) -> Vec3 {
        let c = (self.min + self.max) * 0.5;
        self.table.transform_point(&c.into()).coords
    }

    /// The crop box's eight corners (m, world frame).
    pub fn corners(&self) -> Vec<Vec3> {
        (0..8)
            .map(|i| {
                let p = Vec3::new(
                    if i & 1 == 0 { self.min.x } else { self.max.x },
                    if i & 2 == 0 { self.min.y } else { self.max.y },
                    if i & 4 == 0 { self.min.z } else { self.max.z },
                );
                self.table.transform_point(&p.into()).coords
            })
            .collect()
    }
}

/// The fused cloud (m, world frame) of depth `frames` (per frame: the camera, its counts,
/// row-major, and its depth unit in m per count), back-projected and cropped as the daemon's
/// fusion does (see [`Crop`]), without its point budget. A frame whose size is not the
/// camera's contributes nothing.
pub fn fuse(frames: &[(&Camera, &[u16], f32)], crop: &Crop) -> Vec<Vec3> {
    let t_table_world = crop.table.inverse();
    let mut out = Vec::new();
    let mut world = Vec::new();
    for (camera, counts, unit) in frames {
        if counts.len() != camera.intrinsics.pixel_count() || !(unit.is_finite() && *unit > 0.0) {
            continue;
        }
        let metres: Vec<f32> = counts.iter().map(|c| f32::from(*c) * unit).collect();
        world.clear();
        camera.depth_to_world_points(
            &metres,
            crop.pixel_stride,
            crop.min_depth_m,
            crop.max_depth_m,
            crop.edge_step_m,
            &mut world,
        );
        out.extend(world.iter().copied().filter(|p| {
            let q = t_table_world.transform_point(&(*p).into());
            (0..3).all(|i| q[i] >= crop.min[i] && q[i] <= crop.max[i])
        }));
    }
    out
}

/// Per model, per vertex: the residual (mm) the picture colours, from `cloud` (m, world).
/// - **Points to the model** (what the fit minimises): each point within [`GATE_M`] of a model
///   counts for the nearest model only; its distance to that model's closest point is shared
///   out to the three vertices of the triangle that point lies on, by their barycentric
///   weights, and a vertex's residual is the weighted mean.
/// - **The model to the points**, for a vertex no point was shared to (a surface fitted away
///   from its points, whose points all lie closer to another part of it; or one seen edge-on):
///   the distance to the nearest cloud point, when that is within [`GATE_M`].
/// - `None` otherwise: no data near that surface (unobserved, drawn grey). A model whose mesh
///   cannot be queried (degenerate triangles) gets `None` everywhere.
pub fn residuals(models: &[Model], cloud: &[Vec3]) -> Vec<Vec<Option<f64>>> {
    let sdfs: Vec<Option<MeshSdf>> = models
        .iter()
        .map(|m| {
            let mesh = Mesh::new(m.vertices.clone(), m.faces.clone(), &m.name).ok()?;
            MeshSdf::new(&mesh, &m.name).ok()
        })
        .collect();
    // Per point: (model, triangle, barycentrics, distance m) of its nearest model.
    type Claim = (usize, u32, [f64; 3], f64);
    let nearest: Vec<Option<Claim>> = cloud
        .par_iter()
        .map(|p| {
            let mut best: Option<Claim> = None;
            for (k, sdf) in sdfs.iter().enumerate() {
                let Some(sdf) = sdf else { continue };
                let gate = best.map_or(GATE_M, |b| b.3);
                if let Some(c) = sdf.closest_within(p, gate) {
                    if best.is_none_or(|b| c.distance < b.3) {
                        best = Some((k, c.triangle, c.bary, c.distance));
                    }
                }
            }
            best
        })
        .collect();
    let grid = PointGrid::new(cloud, GATE_M);
    let mut sums: Vec<Vec<(f64, f64)>> = models
        .iter()
        .map(|m| vec![(0.0, 0.0); m.vertices.len()])
        .collect();
    for (k, t, bary, d) in nearest.into_iter().flatten() {
        let Some(face) = models[k].faces.get(t as usize) else {
            continue;
        };
        for (v, b) in face.iter().zip(bary) {
            if let Some(s) = sums[k].get_mut(*v as usize) {
                s.0 += b * d * 1e3;
                s.1 += b;
            }
        }
    }
    models
        .iter()
        .zip(&sums)
        .zip(&sdfs)
        .map(|((m, s), sdf)| {
            if sdf.is_none() {
                return vec![None; m.vertices.len()];
            }
            s.iter()
                .zip(&m.vertices)
                .map(|((sum, w), v)| {
                    if *w > 1e-6 {
                        Some(sum / w)
                    } else {
                        grid.nearest_within(v, GATE_M).map(|d| d * 1e3)
                    }
                })
                .collect()
        })
        .collect()
}

/// The cloud binned into cubes of a gate's size, for the nearest point within that gate.
struct PointGrid<'a> {
    points: &'a [Vec3],
    cell_m: f64,
    cells: std::collections::HashMap<[i64; 3], Vec<u32>>,
}

impl<'a> PointGrid<'a> {
    fn key(&self, p: &Vec3) -> [i64; 3] {
        [0, 1, 2].map(|i| (p[i] / self.cell_m).floor() as i64)
    }

    fn new(points: &'a [Vec3], cell_m: f64) -> Self {
        let mut g = Self {
            points,
            cell_m,
            cells: std::collections::HashMap::new(),
        };
        for (i, p) in points.iter().enumerate() {
            let k = g.key(p);
            g.cells.entry(k).or_default().push(i as u32);
        }
        g
    }

    /// The distance (m) from `p` to its nearest point, if one lies within `gate` (≤ the cell).
    fn nearest_within(&self, p: &Vec3, gate: f64) -> Option<f64> {
        let k = self.key(p);
        let mut best = gate;
        let mut found = false;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else {
                        continue;
                    };
                    for i in list {
                        let d = (self.points[*i as usize] - p).norm();
                        if d <= best {
                            best = d;
                            found = true;
                        }
                    }
                }
            }
        }
        found.then_some(best)
    }
}

/// Per face corner: the normal (world frame, unit) for shading, the area-weighted mean of the
/// normals of the faces at that vertex within 40° of this face's, so creases (a box's edges)
/// stay sharp and curved scans look smooth.
fn corner_normals(m: &Model) -> Vec<[Vec3; 3]> {
    let face_n: Vec<Vec3> = m
        .faces
        .iter()
        .map(|f| {
            let p = |i: usize| {
                m.vertices
                    .get(f[i] as usize)
                    .copied()
                    .unwrap_or_else(Vec3::zeros)
            };
            (p(1) - p(0)).cross(&(p(2) - p(0)))
        })
        .collect();
    let mut at_vertex: Vec<Vec<usize>> = vec![Vec::new(); m.vertices.len()];
    for (t, f) in m.faces.iter().enumerate() {
        for v in f {
            if let Some(list) = at_vertex.get_mut(*v as usize) {
                list.push(t);
            }
        }
    }
    let cos_crease = 40f64.to_radians().cos();
    m.faces
        .iter()
        .zip(&face_n)
        .map(|(f, n)| {
            let own = n.try_normalize(1e-30).unwrap_or_else(Vec3::z);
            f.map(|v| {
                let mut sum = Vec3::zeros();
                for t in at_vertex.get(v as usize).into_iter().flatten() {
                    let other = face_n[*t];
                    if other
                        .try_normalize(1e-30)
                        .is_some_and(|o| o.dot(&own) >= cos_crease)
                    {
                        sum += other;
                    }
                }
                sum.try_normalize(1e-30).unwrap_or(own)
            })
        })
        .collect()
}

/// Where the orbit view looks (m, world): the point of the workspace's vertical axis (the
/// table's z axis through the crop box's centre) at the mid-height of `content` (m, world;
/// table frame z, within the box), or the box's centre without content.
pub fn orbit_target(crop: &Crop, content: &[Vec3]) -> Vec3 {
    let t_table_world = crop.table.inverse();
    let (lo, hi) = content
        .iter()
        .map(|p| t_table_world.transform_point(&(*p).into()).z)
        .filter(|z| z.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| {
            (a.min(z), b.max(z))
        });
    let mut c = (crop.min + crop.max) * 0.5;
    if lo <= hi {
        c.z = ((lo + hi) * 0.5).clamp(crop.min.z, crop.max.z);
    }
    crop.table.transform_point(&c.into()).coords
}

/// The orbit view: a 640 × 480 D415-like camera looking at `centre` (m, world) from `deg`
/// degrees of azimuth about the table's z axis (from its x axis towards its y axis, `table`
/// = `T_world_table`), [`ORBIT_ELEVATION_DEG`] above the table plane, placed just far enough
/// (at least 0.3 m) that every point of `content` (m, world) lies inside the image with a
/// margin of 6 % of its width left and right and 11 % of its height above and below (clear of
/// the legend and the caption). The image is then shifted and zoomed (principal point, and
/// both focal lengths by one factor of at most 3) so that what `content` covers of it is
/// centred and fills it to those margins: the view stays that of a camera at the orbit
/// position, with its lens shifted.
pub fn orbit_camera(centre: &Vec3, table: &Pose, deg: f64, content: &[Vec3]) -> Camera {
    let k = Intrinsics::d415_640x480();
    let (az, el) = (deg.to_radians(), ORBIT_ELEVATION_DEG.to_radians());
    let (tx, ty, tz) = (
        table.rotation * Vec3::x(),
        table.rotation * Vec3::y(),
        table.rotation * Vec3::z(),
    );
    let out_dir = (tx * az.cos() + ty * az.sin()) * el.cos() + tz * el.sin();
    let at_unit = look_at(&(centre + out_dir), centre, &tz);
    let (ax, ay, az_) = (
        at_unit.rotation * Vec3::x(),
        at_unit.rotation * Vec3::y(),
        at_unit.rotation * Vec3::z(),
    );
    // Pixel (u, v) is inside when |x/z| ≤ (cx − margin)/fx, and so on: the distance d along
    // −z from the centre each point needs is |x|/tan − (p − c)·z.
    let tan_x = (k.cx - 0.06 * f64::from(k.width)) / k.fx;
    let tan_y = (k.cy - 0.11 * f64::from(k.height)) / k.fy;
    let mut dist: f64 = 0.3;
    for p in content {
        let q = p - centre;
        let need = (q.dot(&ax).abs() / tan_x).max(q.dot(&ay).abs() / tan_y) - q.dot(&az_);
        if need.is_finite() {
            dist = dist.max(need);
        }
    }
    let pose = look_at(&(centre + out_dir * dist), centre, &tz);
    Camera {
        serial: format!("orbit {deg}°"),
        intrinsics: fill(&k, &pose, content),
        pose,
    }
}

/// `k` shifted and zoomed so that the projections of `content` (m, world; seen from `pose`,
/// `T_world_camera`) are centred in the image and span it to margins of 6 % of its width and
/// 11 % of its height; the zoom is at most 3. `k` itself when nothing projects.
fn fill(k: &Intrinsics, pose: &Pose, content: &[Vec3]) -> Intrinsics {
    let inv = pose.inverse();
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in content {
        let pc = inv.transform_point(&(*p).into()).coords;
        if pc.z < NEAR_M {
            continue;
        }
        if let Some((u, v)) = k.project(&pc) {
            lo = (lo.0.min(u), lo.1.min(v));
            hi = (hi.0.max(u), hi.1.max(v));
        }
    }
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    if !(lo.0 <= hi.0 && lo.1 <= hi.1) {
        return *k;
    }
    let span = ((hi.0 - lo.0).max(1.0), (hi.1 - lo.1).max(1.0));
    let s = ((w * 0.88) / span.0).min((h * 0.78) / span.1).min(3.0);
    let mid = ((lo.0 + hi.0) * 0.5, (lo.1 + hi.1) * 0.5);
    // u' = s (u − mid_u) + (w − 1)/2, with u = fx x/z + cx.
    Intrinsics {
        fx: k.fx * s,
        fy: k.fy * s,
        cx: s * (k.cx - mid.0) + (w - 1.0) * 0.5,
        cy: s * (k.cy - mid.1) + (h - 1.0) * 0.5,
        ..*k
    }
}

/// The 20 bones between the 21 keypoints in DexYCB order (wrist, then per finger from the
/// thumb: 4 joints from the base to the tip).
fn bones() -> Vec<(usize, usize)> {
    let mut b = Vec::with_capacity(20);
    for f in 0..5 {
        let base = 1 + 4 * f;
        b.push((0, base));
        for j in 0..3 {
            b.push((base + j, base + j + 1));
        }
    }
    b
}

/// Draws `scene` as `view` sees it (see the module's documentation): models coloured by
/// residual and shaded, the cloud where no model surface is in front of it, the truth's
/// wireframe over everything.
pub fn draw(view: &Camera, scene: &Scene<'_>) -> Picture {
    let k = view.intrinsics;
    let (w, h) = (k.width, k.height);
    let mut pic = Picture {
        width: w,
        height: h,
        rgb: BACKGROUND.repeat(w as usize * h as usize),
    };
    let items: Vec<RenderItem<'_>> = scene
        .models
        .iter()
        .map(|m| RenderItem {
            vertices: &m.vertices,
            faces: &m.faces,
            pose: Pose::identity(),
        })
        .collect();
    let (mut depth, mut hits) = (DepthImage::empty(w, h), HitImage::empty(w, h));
    render_hits(view, &items, &mut depth, &mut hits);
    draw_models(view, scene, &hits, &mut pic);
    draw_cloud(view, scene.cloud, &depth, &mut pic);
    if let Some(t) = scene.truth {
        draw_truth(view, t, &mut pic);
    }
    pic
}

/// The models' pixels: residual colour, Lambert-shaded by a light above and left of the view.
fn draw_models(view: &Camera, scene: &Scene<'_>, hits: &HitImage, pic: &mut Picture) {
    let normals: Vec<Vec<[Vec3; 3]>> = scene.models.iter().map(corner_normals).collect();
    let r_cw = view.pose.rotation.inverse();
    let light = Vec3::new(-0.35, -0.6, -1.0).normalize();
    let cam_inv = view.pose.inverse();
    for v in 0..hits.height {
        for u in 0..hits.width {
            let Some(hit) = hits.at(u, v) else { continue };
            let (mi, fi) = (hit.item as usize, hit.face as usize);
            let (Some(m), Some(face), Some(ns)) = (
                scene.models.get(mi),
                scene.models.get(mi).and_then(|m| m.faces.get(fi)),
                normals.get(mi).and_then(|n| n.get(fi)),
            ) else {
                continue;
            };
            let b = hit.bary.map(f64::from);
            let mut p = Vec3::zeros();
            let mut n = Vec3::zeros();
            let (mut r_sum, mut r_w) = (0.0, 0.0);
            for c in 0..3 {
                p += m
                    .vertices
                    .get(face[c] as usize)
                    .copied()
                    .unwrap_or_else(Vec3::zeros)
                    * b[c];
                n += ns[c] * b[c];
                let r = scene
                    .residuals
                    .get(mi)
                    .and_then(|r| r.get(face[c] as usize))
                    .copied()
                    .flatten();
                if let Some(r) = r {
                    r_sum += r * b[c];
                    r_w += b[c];
                }
            }
            let pc = cam_inv.transform_point(&p.into()).coords;
            let mut nc = r_cw * n.try_normalize(1e-30).unwrap_or_else(Vec3::z);
            if nc.dot(&pc) > 0.0 {
                nc = -nc;
            }
            let shade = 0.3 + 0.7 * nc.dot(&light).max(0.0);
            let base = if r_w > 1e-6 {
                residual_colour(r_sum / r_w)
            } else {
                UNOBSERVED
            };
            pic.put(
                i64::from(u),
                i64::from(v),
                base.map(|x| (f64::from(x) * shade).round() as u8),
            );
        }
    }
}

/// The cloud as 2 × 2 px splats, nearest first, where no model surface is in front of a point
/// (or behind it by less than [`SURFACE_TIE_M`]); darker with distance.
fn draw_cloud(view: &Camera, cloud: &[Vec3], model_depth: &DepthImage, pic: &mut Picture) {
    let k = view.intrinsics;
    let (w, h) = (i64::from(k.width), i64::from(k.height));
    let cam_inv = view.pose.inverse();
    let projected: Vec<(i64, i64, f64)> = cloud
        .iter()
        .filter_map(|p| {
            let pc = cam_inv.transform_point(&(*p).into()).coords;
            if pc.z < NEAR_M {
                return None;
            }
            let (u, v) = k.project(&pc)?;
            Some((u.round() as i64, v.round() as i64, pc.z))
        })
        .collect();
    let (z_near, z_far) = projected
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.2), b.max(p.2))
        });
    let span = (z_far - z_near).max(1e-6);
    let mut zbuf = vec![f64::INFINITY; (w * h).max(0) as usize];
    for (u0, v0, z) in projected {
        let fog = 1.0 - 0.45 * (z - z_near) / span;
        let colour = CLOUD.map(|x| (f64::from(x) * fog).round() as u8);
        for (u, v) in [(u0, v0), (u0 + 1, v0), (u0, v0 + 1), (u0 + 1, v0 + 1)] {
            if u < 0 || v < 0 || u >= w || v >= h {
                continue;
            }
            let i = (v * w + u) as usize;
            let surface = model_depth.data.get(i).copied().unwrap_or(0.0);
            if surface > 0.0 && z > f64::from(surface) - SURFACE_TIE_M {
                continue;
            }
            if z < zbuf[i] {
                zbuf[i] = z;
                pic.put(u, v, colour);
            }
        }
    }
}

/// The truth's wireframe over everything: object outlines and the hand's bones and keypoints.
fn draw_truth(view: &Camera, t: &TruthScene, pic: &mut Picture) {
    let k = view.intrinsics;
    let (w, h) = (k.width, k.height);
    let items: Vec<RenderItem<'_>> = t
        .models
        .iter()
        .map(|m| RenderItem {
            vertices: &m.vertices,
            faces: &m.faces,
            pose: Pose::identity(),
        })
        .collect();
    let (mut depth, mut hits) = (DepthImage::empty(w, h), HitImage::empty(w, h));
    render_hits(view, &items, &mut depth, &mut hits);
    let d = |u: u32, v: u32| depth.data[(v * w + u) as usize];
    for v in 0..h {
        for u in 0..w {
            let Some(here) = hits.at(u, v) else { continue };
            let neighbours = [
                (u.wrapping_sub(1), v),
                (u + 1, v),
                (u, v.wrapping_sub(1)),
                (u, v + 1),
            ];
            let edge = neighbours.iter().any(|&(x, y)| {
                if x >= w || y >= h {
                    return true;
                }
                match hits.at(x, y) {
                    None => true,
                    Some(o) => o.item != here.item || (d(x, y) - d(u, v)).abs() > 0.01,
                }
            });
            if edge {
                pic.put(i64::from(u), i64::from(v), TRUTH);
            }
        }
    }
    let Some(kp) = &t.keypoints else { return };
    let cam_inv = view.pose.inverse();
    let px: Vec<Option<(f64, f64)>> = kp
        .iter()
        .map(|p| {
            let pc = cam_inv.transform_point(&(*p).into()).coords;
            if pc.z < NEAR_M {
                None
            } else {
                k.project(&pc)
            }
        })
        .collect();
    for (a, b) in bones() {
        if let (Some(Some(pa)), Some(Some(pb))) = (px.get(a), px.get(b)) {
            line(pic, *pa, *pb, TRUTH);
        }
    }
    for p in px.iter().flatten() {
        let (u, v) = (p.0.round() as i64, p.1.round() as i64);
        for dv in -1..=1 {
            for du in -1..=1 {
                pic.put(u + du, v + dv, TRUTH);
            }
        }
    }
}

/// Registers a TrueType font as plotters' "sans-serif", once per process: `$DEXRIG_FONT`,
/// else DejaVu Sans or Liberation Sans where Debian installs them; whether one was found.
fn font() -> bool {
    static FOUND: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FOUND.get_or_init(|| {
        let mut paths: Vec<PathBuf> = std::env::var_os("DEXRIG_FONT").into_iter().map(PathBuf::from).collect();
        paths.extend(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
            ]
            .map(PathBuf::from),
        );
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                // The font must live as long as the process: leaked once.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    bytes,
                )
                .is_ok()
                {
                    return true;
                }
            }
        }
        eprintln!(
            "dexrig render: no TrueType font found (set DEXRIG_FONT=FILE.ttf): the legend has no text"
        );
        false
    })
}

/// The legend, bottom left: the residual colour ramp from 0 to 12 mm with ticks at 0, 5 and
/// 10 mm, a grey swatch (no point near) and, with `truth`, a cyan one; with a font, their
/// labels and `caption` at the top left.
fn draw_legend(pic: &mut Picture, caption: &str, truth: bool) {
    let (w, h) = (i64::from(pic.width), i64::from(pic.height));
    if w < 240 || h < 80 {
        return;
    }
    let (x0, y0, len) = (12i64, h - 34, 150i64);
    for x in 0..len {
        let c = residual_colour(12.0 * x as f64 / len as f64);
        for y in 0..8 {
            pic.put(x0 + x, y0 + y, c);
        }
    }
    let tick = |mm: f64| x0 + (mm / 12.0 * len as f64).round() as i64;
    for mm in [0.0, 5.0, 10.0] {
        for y in -3..0 {
            pic.put(tick(mm), y0 + y, TEXT);
        }
    }
    let swatch = |pic: &mut Picture, x: i64, c: [u8; 3]| {
        for dy in 0..8 {
            for dx in 0..8 {
                pic.put(x + dx, y0 + dy, c);
            }
        }
    };
    swatch(pic, x0 + len + 16, UNOBSERVED);
    if truth {
        swatch(pic, x0 + len + 110, TRUTH);
    }
    if !font() {
        return;
    }
    let mut labels = vec![
        (caption.to_owned(), (8, 6)),
        ("0".to_owned(), (tick(0.0) - 3, y0 + 11)),
        ("5".to_owned(), (tick(5.0) - 3, y0 + 11)),
        ("10 mm".to_owned(), (tick(10.0) - 6, y0 + 11)),
        ("no point".to_owned(), (x0 + len + 28, y0 - 3)),
    ];
    if truth {
        labels.push(("truth".to_owned(), (x0 + len + 122, y0 - 3)));
    }
    let draw_text = |rgb: &mut [u8]| -> Result<(), Box<dyn std::error::Error>> {
        use plotters::prelude::*;
        let root = BitMapBackend::with_buffer(rgb, (pic.width, pic.height)).into_drawing_area();
        let style = ("sans-serif", 13)
            .into_font()
            .color(&RGBColor(TEXT[0], TEXT[1], TEXT[2]));
        for (text, (x, y)) in &labels {
            root.draw(&Text::new(
                text.as_str(),
                (*x as i32, *y as i32),
                style.clone(),
            ))?;
        }
        root.present()?;
        Ok(())
    };
    let mut rgb = std::mem::take(&mut pic.rgb);
    if let Err(e) = draw_text(&mut rgb) {
        eprintln!("dexrig render: the legend's text was not drawn: {e}");
    }
    pic.rgb = rgb;
}

/// A 1 px line from `a` to `b` (px), clipped to the picture.
fn line(pic: &mut Picture, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil();
    // A bone far off the image (a keypoint just in front of the camera) is not walked.
    if !steps.is_finite() || steps > 4.0 * f64::from(pic.width + pic.height) {
        return;
    }
    let n = steps.max(1.0) as i64;
    for i in 0..=n {
        let s = i as f64 / n as f64;
        let (u, v) = (a.0 + (b.0 - a.0) * s, a.1 + (b.1 - a.1) * s);
        pic.put(u.round() as i64, v.round() as i64, c);
    }
}

/// `[qx, qy, qz, qw, tx, ty, tz]` (m) as a pose; `None` for another length, a non-finite value
/// or a zero quaternion.
fn pose_of(v: &[f64]) -> Option<Pose> {
    let a: [f64; 7] = v.try_into().ok()?;
    if a.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let q = nalgebra::Quaternion::new(a[3], a[0], a[1], a[2]);
    if q.norm() < 1e-9 {
        return None;
    }
    Some(Pose::from_parts(
        nalgebra::Translation3::new(a[4], a[5], a[6]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    ))
}

/// "No pose" in the truth: an object not annotated in that slot.
const NO_POSE: [f64; 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// `mesh` at `pose`: world vertices.
fn posed_model(name: &str, mesh: &Mesh, pose: &Pose) -> Model {
    Model {
        name: name.to_owned(),
        vertices: mesh
            .vertices()
            .iter()
            .map(|v| pose.transform_point(&(*v).into()).coords)
            .collect(),
        faces: mesh.faces().to_vec(),
    }
}

/// The fitted models of set `s`: each posed object of the configuration (matched by name,
/// else by position), then the hand when the set has one; with, for the hand, the largest
/// distance (m) between its posed keypoints and the set's recorded ones.
fn fitted_models(f: &Fitted, s: &FitSet) -> (Vec<Model>, Option<f64>) {
    let mut models = Vec::new();
    for (k, spec) in f.config.objects.iter().enumerate() {
        let o = s
            .objects
            .iter()
            .find(|o| o.name == spec.name)
            .or_else(|| s.objects.get(k));
        if let Some(p) = o.and_then(|o| o.pose_xyzw_t.as_deref()).and_then(pose_of) {
            models.push(posed_model(&spec.name, &spec.mesh, &p));
        }
    }
    let mut hand_gap = None;
    if let Some(hand) = &s.hand {
        if let Ok(params) = <[f64; NUM_POSE_PARAMS]>::try_from(hand.params.as_slice()) {
            let model = &f.config.hand.model;
            let shape = if s.hand_shape.shape.is_finite() && s.hand_shape.shape.scale > 0.0 {
                s.hand_shape.shape
            } else {
                f.config.hand.shape
            };
            let shaped = model.shaped_by(&shape);
            let posed = model.pose(&shaped, &HandPose::from_params(&params));
            if hand.keypoints.len() == NUM_KEYPOINTS {
                let kp = posed.keypoints(model);
                hand_gap = Some(
                    kp.iter()
                        .zip(&hand.keypoints)
                        .map(|(a, b)| (a - Vec3::from(*b)).norm())
                        .fold(0.0, f64::max),
                );
            }
            models.push(Model {
                name: "hand".into(),
                vertices: posed.vertices,
                faces: model.faces.clone(),
            });
        }
    }
    (models, hand_gap)
}

/// The truth of a set, ready to draw: object `k` of the truth is the configuration's object
/// `k` (as `dexrig eval` scores it), skipped at "no pose"; keypoints when not all zero.
fn truth_scene(f: &Fitted, t: &TruthJson) -> TruthScene {
    let models = f
        .config
        .objects
        .iter()
        .zip(&t.objects)
        .filter(|(_, p)| p.as_slice() != NO_POSE)
        .filter_map(|(spec, p)| Some(posed_model(&spec.name, &spec.mesh, &pose_of(p)?)))
        .collect();
    let keypoints = (t.keypoints.len() == NUM_KEYPOINTS
        && t.keypoints.iter().any(|k| k.iter().any(|x| *x != 0.0)))
    .then(|| t.keypoints.iter().map(|k| Vec3::from(*k)).collect());
    TruthScene { models, keypoints }
}

/// The set drawn and its depth.
struct Picked {
    /// Its index in `Fitted::sets`.
    set: usize,
    /// Seconds after the first set (s).
    t_s: f64,
    /// Per camera with depth: its index in the configuration, and the counts.
    depth: Vec<(usize, Vec<u16>)>,
    /// Per configured camera: its depth unit (m per count).
    units: Vec<f32>,
    /// Serials of the set whose depth is missing.
    missing: Vec<String>,
}

/// The depth frames kept while streaming: those of the set nearest the target so far.
#[derive(Default)]
struct Nearest {
    /// (distance to the target, capture time) of the set (ns).
    key: Option<(u64, u64)>,
    frames: Vec<(String, foxglove::schemas::RawImage)>,
}

/// The set nearest `at` seconds after the first among those with recorded depth, its depth,
/// and the cameras' depth units.
fn pick(f: &Fitted, at: f64) -> anyhow::Result<Picked> {
    let name = &f.path;
    let first = f.sets.iter().map(|s| s.capture_unix_ns).min().unwrap_or(0);
    let last = f.sets.iter().map(|s| s.capture_unix_ns).max().unwrap_or(0);
    let span_s = (last - first) as f64 * 1e-9;
    let tolerance_s = 0.5 / f.config.fps;
    if !at.is_finite() || at < -tolerance_s {
        bail!(
            "--at {at} s: not a time in {name}, whose sets span 0 to {span_s:.3} s after its first set"
        );
    }
    if at > span_s + tolerance_s {
        bail!(
            "--at {at} s is beyond the end of {name}: its sets span 0 to {span_s:.3} s after its first set"
        );
    }
    let target = first as f64 + at * 1e9;
    let captures: BTreeMap<u64, usize> = f
        .sets
        .iter()
        .enumerate()
        .rev()
        .map(|(i, s)| (s.capture_unix_ns, i))
        .collect();
    let mut nearest = Nearest::default();
    let mut units_meta = None;
    let path = PathBuf::from(name);
    let cut = fitted::stream(&path, &|t| matches!(t, Topic::Depth(_)), &mut |item| {
        match item {
            Item::Metadata(m) => {
                if units_meta.is_none() {
                    units_meta = ConfigMetadata::from_record(m);
                }
            }
            Item::Message {
                topic: Topic::Depth(serial),
                data,
                ..
            } => {
                let Ok(img) = dexrig_recording::depth::decode_header(data) else {
                    return Ok(());
                };
                let Some(ts) = img.timestamp.map(|t| t.total_nanos()) else {
                    return Ok(());
                };
                if !captures.contains_key(&ts) {
                    return Ok(());
                }
                let key = (((ts as f64) - target).abs() as u64, ts);
                if nearest.key.is_none_or(|k| key < k) {
                    nearest = Nearest {
                        key: Some(key),
                        frames: Vec::new(),
                    };
                }
                if nearest.key == Some(key) {
                    nearest.frames.push((serial.clone(), img));
                }
            }
            Item::Message { .. } => {}
        }
        Ok(())
    })?;
    if let Some(c) = cut {
        eprintln!("{name}: warning: {c}; the rest of the depth was read");
    }
    let Some((_, ts)) = nearest.key else {
        bail!(
            "{name}: no fitted set has recorded depth (/cam/<serial>/depth): nothing to draw the cloud from (record with the daemon's [logging] depth = true)"
        );
    };
    let set = captures.get(&ts).copied().unwrap_or(0);
    let units = depth_units(f, units_meta.as_ref());
    let mut depth = Vec::new();
    for (serial, img) in nearest.frames {
        let Some(i) = f.config.cameras.iter().position(|c| c.serial == serial) else {
            eprintln!(
                "{name}: warning: depth of camera {serial}, which the recorded configuration does not have: left out"
            );
            continue;
        };
        let k = f.config.cameras[i].intrinsics;
        dexrig_recording::depth::check(&img, Some((k.width, k.height))).with_context(|| {
            format!(
                "{name}: camera {serial}'s depth of set {}",
                f.sets[set].sequence
            )
        })?;
        let mut counts = vec![0u16; k.pixel_count()];
        dexrig_recording::depth::pixels_into(&img, &mut counts);
        if !depth.iter().any(|(j, _)| *j == i) {
            depth.push((i, counts));
        }
    }
    let missing = f.sets[set]
        .cameras_present
        .iter()
        .filter(|s| {
            !depth
                .iter()
                .any(|(i, _)| f.config.cameras.get(*i).is_some_and(|c| &c.serial == *s))
        })
        .cloned()
        .collect();
    Ok(Picked {
        set,
        t_s: (ts - first) as f64 * 1e-9,
        depth,
        units,
        missing,
    })
}

/// Each configured camera's depth unit (m per count) from the recorded configuration's
/// metadata (`depth_unit_m/<serial>`); 1 mm when not recorded, as `dexrig fit` reads it.
fn depth_units(f: &Fitted, meta: Option<&ConfigMetadata>) -> Vec<f32> {
    f.config
        .cameras
        .iter()
        .map(|c| {
            meta.and_then(|m| m.depth_unit_m(&c.serial))
                .unwrap_or(0.001)
        })
        .collect()
}

/// One model's residual in a [`Rendered`] summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelSummary {
    /// The object's name, or `hand`.
    pub name: String,
    /// The median of its observed vertices' residuals (mm); `None` when no point was near.
    pub residual_median_mm: Option<f64>,
    /// Its vertices with a residual, and all of them.
    pub observed_vertices: (usize, usize),
}

/// What a render drew.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Rendered {
    /// The recording.
    pub recording: String,
    /// The set drawn (its `/fit/poses` sequence) and frame slot.
    pub sequence: u64,
    /// Its frame slot.
    pub frame_slot: u64,
    /// Its capture time after the recording's first set (s).
    pub t_s: f64,
    /// The cameras whose depth made the cloud.
    pub cameras: Vec<String>,
    /// The set's cameras whose depth was not recorded.
    pub cameras_missing_depth: Vec<String>,
    /// Points in the cloud.
    pub points: usize,
    /// The fitted models drawn.
    pub models: Vec<ModelSummary>,
    /// Whether the truth was drawn.
    pub truth: bool,
    /// The view: `camera <serial>` or `orbit <deg>°`.
    pub view: String,
    /// The view camera (its intrinsics, image size and `T_world_camera`).
    #[serde(skip)]
    pub camera: Camera,
    /// The largest distance (mm) between the hand posed from the set's parameters and its
    /// recorded keypoints (a different hand model in the configuration shows here).
    pub hand_keypoint_gap_mm: Option<f64>,
}

/// Reads the recording and draws the set: the picture and what it shows.
///
/// # Errors
/// The recording cannot be read or is not a fitted dexrig recording with its configuration
/// ([`fitted::read`]), `--camera` names no camera of it, `--at` is not within its sets, no
/// set has depth, or a depth frame does not fit its camera.
pub fn render(a: &RenderArgs) -> anyhow::Result<(Picture, Rendered)> {
    let f = fitted::read(&a.recording, None)?;
    let view_camera = match &a.camera {
        Some(serial) => Some(
            f.config
                .cameras
                .iter()
                .find(|c| &c.serial == serial)
                .cloned()
                .ok_or_else(|| {
                    let known: Vec<&str> =
                        f.config.cameras.iter().map(|c| c.serial.as_str()).collect();
                    anyhow::anyhow!(
                        "--camera {serial}: {} has no camera {serial} (its cameras: {})",
                        f.path,
                        known.join(", ")
                    )
                })?,
        ),
        None => None,
    };
    let picked = pick(&f, a.at)?;
    let set = &f.sets[picked.set];
    let ws = &f.config.workspace;
    let crop = Crop {
        table: f.config.table,
        min: Vec3::from(ws.min),
        max: Vec3::from(ws.max),
        min_depth_m: ws.min_depth_m,
        max_depth_m: ws.max_depth_m,
        pixel_stride: ws.pixel_stride,
        edge_step_m: ws.edge_step_m,
    };
    let frames: Vec<(&Camera, &[u16], f32)> = picked
        .depth
        .iter()
        .filter_map(|(i, d)| Some((f.config.cameras.get(*i)?, d.as_slice(), picked.units[*i])))
        .collect();
    let cloud = fuse(&frames, &crop);
    let (models, hand_gap) = fitted_models(&f, set);
    let res = residuals(&models, &cloud);
    let truth = f.truth.get(&set.frame_slot).map(|t| truth_scene(&f, t));
    let (view, view_name) = match view_camera {
        Some(c) => {
            let n = format!("camera {}", c.serial);
            (c, n)
        }
        None => {
            let deg = a.orbit.unwrap_or(0.0);
            let mut content: Vec<Vec3> = cloud.clone();
            content.extend(models.iter().flat_map(|m| m.vertices.iter().copied()));
            if content.is_empty() {
                content = crop.corners();
            }
            (
                orbit_camera(&orbit_target(&crop, &content), &crop.table, deg, &content),
                format!("orbit {deg}°"),
            )
        }
    };
    let mut pic = draw(
        &view,
        &Scene {
            cloud: &cloud,
            models: &models,
            residuals: &res,
            truth: truth.as_ref(),
        },
    );
    let file = a
        .recording
        .file_name()
        .map_or_else(|| f.path.clone(), |n| n.to_string_lossy().into_owned());
    draw_legend(
        &mut pic,
        &format!(
            "{file}  set {}  {:.2} s  {view_name}",
            set.sequence, picked.t_s
        ),
        truth.is_some(),
    );
    let summary = Rendered {
        recording: f.path.clone(),
        sequence: set.sequence,
        frame_slot: set.frame_slot,
        t_s: picked.t_s,
        cameras: frames.iter().map(|(c, _, _)| c.serial.clone()).collect(),
        cameras_missing_depth: picked.missing,
        points: cloud.len(),
        models: models
            .iter()
            .zip(&res)
            .map(|(m, r)| model_summary(&m.name, r))
            .collect(),
        truth: truth.is_some(),
        view: view_name,
        camera: view,
        hand_keypoint_gap_mm: hand_gap.map(|g| g * 1e3),
    };
    Ok((pic, summary))
}

fn model_summary(name: &str, r: &[Option<f64>]) -> ModelSummary {
    let mut seen: Vec<f64> = r.iter().flatten().copied().collect();
    seen.sort_by(f64::total_cmp);
    ModelSummary {
        name: name.to_owned(),
        residual_median_mm: seen.get(seen.len() / 2).copied(),
        observed_vertices: (seen.len(), r.len()),
    }
}

/// `dexrig render`'s entry: the temporary PNG removed if the command is stopped, then [`run`].
///
/// # Errors
/// See [`run`].
pub fn command(a: RenderArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("render")?;
    run(&a)?;
    Ok(std::process::ExitCode::SUCCESS)
}

/// `dexrig render`: checks `--out` by the output rule, draws the set ([`render`]), writes the
/// PNG and prints what it shows.
///
/// # Errors
/// `--out` may not be written (it exists without `--force`, it is the recording, a device,
/// FIFO or folder, its folder is missing), see [`render`], or the PNG cannot be written.
pub fn run(a: &RenderArgs) -> anyhow::Result<()> {
    let inputs = [a.recording.as_path()];
    let rule = dexrig_files::OutputRule {
        force: a.force,
        inputs: &inputs,
        what: "--out",
    };
    // Refused before the recording is read, not after.
    dexrig_files::check_output(&a.out, &rule)?;
    let (pic, r) = render(a)?;
    write_png(&pic, &a.out, &rule)?;
    print(&r, &a.out);
    Ok(())
}

/// Encodes `pic` into `out` by `rule`, through a temporary file renamed once complete.
fn write_png(pic: &Picture, out: &Path, rule: &dexrig_files::OutputRule<'_>) -> anyhow::Result<()> {
    let mut file = dexrig_files::OutputFile::create(out, rule)?;
    let name = out.display().to_string();
    let png_err = |e: png::EncodingError| anyhow::anyhow!("{name}: cannot write the PNG: {e}");
    {
        let mut buffered = std::io::BufWriter::new(file.file());
        let mut enc = png::Encoder::new(&mut buffered, pic.width, pic.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut w = enc.write_header().map_err(png_err)?;
        w.write_image_data(&pic.rgb).map_err(png_err)?;
        w.finish().map_err(png_err)?;
        buffered
            .flush()
            .with_context(|| format!("{name}: cannot write the PNG"))?;
    }
    file.commit()?;
    Ok(())
}

/// What was drawn, for a person.
pub fn print(r: &Rendered, out: &Path) {
    println!(
        "dexrig render: {} set {} (frame slot {}, {:.3} s after the first set), {} view, {}×{} px → {}",
        r.recording,
        r.sequence,
        r.frame_slot,
        r.t_s,
        r.view,
        r.camera.intrinsics.width,
        r.camera.intrinsics.height,
        out.display()
    );
    println!(
        "  cloud: {} points from {} camera(s) ({}){}",
        r.points,
        r.cameras.len(),
        r.cameras.join(", "),
        if r.cameras_missing_depth.is_empty() {
            String::new()
        } else {
            format!(
                "; no depth recorded from {}",
                r.cameras_missing_depth.join(", ")
            )
        }
    );
    for m in &r.models {
        match m.residual_median_mm {
            Some(x) => println!(
                "  {}: residual median {x:.1} mm over {} of {} vertices",
                m.name, m.observed_vertices.0, m.observed_vertices.1
            ),
            None => println!("  {}: no cloud point within {:.0} mm", m.name, GATE_M * 1e3),
        }
    }
    if let Some(g) = r.hand_keypoint_gap_mm.filter(|g| *g > 2.0) {
        eprintln!(
            "dexrig render: warning: the hand posed from the set's parameters lies up to {g:.1} mm from its recorded keypoints: the recorded configuration's hand model may not be the one that was fitted"
        );
    }
    println!(
        "  truth: {}",
        if r.truth {
            "drawn as a cyan wireframe"
        } else {
            "none recorded for this set"
        }
    );
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use dexrig_fit::hand::HandShape;
    use dexrig_ipc_schema::recording as rec;
    use dexrig_recording::{FitHand, FitObject, FitQuality, HandShapeReport};
    use foxglove::Encode;

    /// Two sim cameras, the built-in box as the one object, the default hand.
    const CONFIG: &str = "[cameras]\nsim = 2\n[[object]]\nname = \"box\"\nbuiltin = \"box\"\n";
    const T0: u64 = 1_700_000_000_000_000_000;
    const PERIOD: u64 = 33_333_333;

    /// The test scene's true poses: the box on the table, the default hand above and
    /// beside it, and a sphere that no model explains (cloud only).
    struct Truth {
        box_pose: Pose,
        hand: [f64; NUM_POSE_PARAMS],
        sphere_at: Vec3,
    }

    fn truth() -> Truth {
        let model = dexrig_fit::hand::default_hand(dexrig_fit::hand::Side::Right);
        let shaped = model.shaped_by(&HandShape::default());
        let rest = model.pose(&shaped, &HandPose::default());
        let n = rest.vertices.len() as f64;
        let centre: Vec3 = rest.vertices.iter().sum::<Vec3>() / n;
        let mut hand = [0.0; NUM_POSE_PARAMS];
        let t = Vec3::new(-0.06, 0.15, 0.16) - centre;
        hand[48..].copy_from_slice(t.as_slice());
        Truth {
            box_pose: Pose::from_parts(
                nalgebra::Translation3::new(0.0, -0.05, 0.036),
                nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
            ),
            hand,
            sphere_at: Vec3::new(0.17, -0.2, 0.06),
        }
    }

    fn hand_vertices(params: &[f64; NUM_POSE_PARAMS]) -> (Vec<Vec3>, Vec<[u32; 3]>, Vec<[f64; 3]>) {
        let model = dexrig_fit::hand::default_hand(dexrig_fit::hand::Side::Right);
        let shaped = model.shaped_by(&HandShape::default());
        let posed = model.pose(&shaped, &HandPose::from_params(params));
        let kp = posed.keypoints(&model).map(|k| [k.x, k.y, k.z]).to_vec();
        (posed.vertices, model.faces.clone(), kp)
    }

    fn xyzw_t(p: &Pose) -> Vec<f64> {
        let q = p.rotation.coords;
        let t = p.translation.vector;
        vec![q.x, q.y, q.z, q.w, t.x, t.y, t.z]
    }

    /// How a test recording is made.
    struct Spec {
        /// Record `/truth/poses`.
        truth: bool,
        /// Record depth (on sets 0 and 3 of 0–5).
        depth: bool,
        /// Added to the fitted hand's translation (m, world).
        hand_offset: Vec3,
    }

    /// A fitted recording of 6 sets at 30 Hz: the configuration, each set's `/fit/poses`
    /// (the box at its true pose, the hand at its true pose moved by `hand_offset`), depth
    /// of sets 0 and 3 from both cameras rendered from the true scene (1 mm units), and the
    /// truth when asked.
    fn recording(path: &Path, spec: &Spec) {
        let cfg = fitted::recorded_config(
            "test",
            &mcap::records::Metadata {
                name: rec::CONFIG_METADATA.into(),
                metadata: [(rec::CONFIG_KEY_TOML.to_owned(), CONFIG.to_owned())].into(),
            },
        )
        .unwrap();
        let tr = truth();
        let boxed = dexrig_fit::mesh::shapes::builtin("box").unwrap();
        let sphere = dexrig_fit::mesh::shapes::builtin("sphere").unwrap();
        let (hv, hf, true_kp) = hand_vertices(&tr.hand);
        let mut fit_hand = tr.hand;
        for i in 0..3 {
            fit_hand[48 + i] += spec.hand_offset[i];
        }
        let (_, _, fit_kp) = hand_vertices(&fit_hand);
        let items = [
            RenderItem {
                vertices: boxed.vertices(),
                faces: boxed.faces(),
                pose: tr.box_pose,
            },
            RenderItem {
                vertices: &hv,
                faces: &hf,
                pose: Pose::identity(),
            },
            RenderItem {
                vertices: sphere.vertices(),
                faces: sphere.faces(),
                pose: Pose::from_parts(tr.sphere_at.into(), nalgebra::UnitQuaternion::identity()),
            },
        ];
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .create(std::io::BufWriter::new(
                std::fs::File::create(path).unwrap(),
            ))
            .unwrap();
        let mut md = BTreeMap::new();
        md.insert(rec::CONFIG_KEY_TOML.to_owned(), CONFIG.to_owned());
        md.insert(
            format!("{}sim00", rec::CONFIG_KEY_DEPTH_UNIT),
            "0.001".into(),
        );
        w.write_metadata(&mcap::records::Metadata {
            name: rec::CONFIG_METADATA.to_owned(),
            metadata: md,
        })
        .unwrap();
        let none = BTreeMap::new();
        let poses = w.add_channel(0, rec::FIT_POSES, "json", &none).unwrap();
        let truth_ch = w.add_channel(0, rec::TRUTH_POSES, "json", &none).unwrap();
        let depth_ch: Vec<u16> = cfg
            .cameras
            .iter()
            .map(|c| {
                w.add_channel(0, &rec::depth_topic(&c.serial), "protobuf", &none)
                    .unwrap()
            })
            .collect();
        let put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, data: &[u8]| {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: 0,
                    log_time: t,
                    publish_time: t,
                },
                data,
            )
            .unwrap();
        };
        let serials: Vec<String> = cfg.cameras.iter().map(|c| c.serial.clone()).collect();
        for k in 0..6u64 {
            let t = T0 + k * PERIOD;
            if spec.depth && k % 3 == 0 {
                for (c, ch) in cfg.cameras.iter().zip(&depth_ch) {
                    let mut img = DepthImage::empty(1, 1);
                    dexrig_fit::render::render_depth(c, &items, &mut img);
                    let counts: Vec<u16> = img
                        .data
                        .iter()
                        .map(|d| (d * 1000.0).round() as u16)
                        .collect();
                    let raw = dexrig_recording::depth::encode(
                        &c.serial, img.width, img.height, &counts, t,
                    );
                    let mut bytes = Vec::new();
                    raw.encode(&mut bytes).unwrap();
                    put(&mut w, *ch, t, &bytes);
                }
            }
            let set = FitSet {
                cameras_present: serials.clone(),
                objects: vec![FitObject {
                    name: "box".into(),
                    pose_xyzw_t: Some(xyzw_t(&tr.box_pose)),
                    fit: FitQuality::default(),
                }],
                hand: Some(FitHand {
                    params: fit_hand.to_vec(),
                    keypoints: fit_kp.clone(),
                    fit: FitQuality::default(),
                }),
                hand_state: "tracking".into(),
                hand_shape: HandShapeReport::default(),
                ..FitSet::from_raw_set(dexrig_recording::RawSet {
                    sequence: k,
                    frame_slot: 100 + k,
                    capture_unix_ns: t,
                    cameras_present: Vec::new(),
                    cameras_missing: Vec::new(),
                })
            };
            put(&mut w, poses, t + 1, &serde_json::to_vec(&set).unwrap());
            if spec.truth {
                let tj = TruthJson {
                    frame_slot: 100 + k,
                    hand_params: tr.hand.to_vec(),
                    keypoints: true_kp.clone(),
                    objects: vec![xyzw_t(&tr.box_pose)],
                };
                put(&mut w, truth_ch, t, &serde_json::to_vec(&tj).unwrap());
            }
        }
        w.finish().unwrap();
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dexrig-render-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn args(rec: &Path, out: &Path) -> RenderArgs {
        RenderArgs {
            recording: rec.to_path_buf(),
            at: 0.0,
            out: out.to_path_buf(),
            camera: None,
            orbit: None,
            force: false,
        }
    }

    fn read_png(p: &Path) -> Picture {
        Picture::read_png(p).unwrap()
    }

    fn project(cam: &Camera, p: &Vec3) -> (u32, u32) {
        let pc = cam.pose.inverse().transform_point(&(*p).into()).coords;
        let (u, v) = cam.intrinsics.project(&pc).unwrap();
        (u.round() as u32, v.round() as u32)
    }

    fn is_green(c: [u8; 3]) -> bool {
        i32::from(c[1]) > i32::from(c[0]) + 40 && i32::from(c[1]) > i32::from(c[2]) + 40
    }
    fn is_reddish(c: [u8; 3]) -> bool {
        i32::from(c[0]) > i32::from(c[1]) + 30 && i32::from(c[0]) > i32::from(c[2]) + 40
    }
    fn is_cloud(c: [u8; 3]) -> bool {
        c[0] > 60 && i32::from(c[2]) > i32::from(c[0]) + 25 && c[2] > c[1] && c != TRUTH
    }

    /// The colours in the 5 × 5 px around (u, v) satisfy `ok`: 80 % of those that are not the
    /// truth's wireframe, and at least 12 are not.
    fn around(p: &Picture, (u, v): (u32, u32), ok: fn([u8; 3]) -> bool) -> bool {
        // The truth's wireframe is drawn over everything: its pixels are left out.
        let (mut n, mut of) = (0, 0);
        for dv in 0..5 {
            for du in 0..5 {
                let Some(c) = p.at(u + du - 2, v + dv - 2) else {
                    continue;
                };
                if c != TRUTH {
                    of += 1;
                    n += usize::from(ok(c));
                }
            }
        }
        of >= 12 && n * 5 >= of * 4
    }

    /// The orbit view of a recording with truth: a 640 × 480 PNG equal to the picture drawn;
    /// the box (fitted exactly) green where its pose projects, the hand (fitted 15 mm above
    /// its depth) red where its palm projects, the sphere no model explains drawn as cloud
    /// where it projects, the background elsewhere, and the truth's cyan wireframe (the
    /// wrist keypoint on it). The same recording with the hand fitted exactly: its palm is
    /// green. Without truth: not one cyan pixel.
    #[test]
    fn the_picture_puts_cloud_meshes_and_truth_where_the_poses_project() {
        let dir = temp_dir("scene");
        let tr = truth();
        let off = dir.join("off.mcap");
        recording(
            &off,
            &Spec {
                truth: true,
                depth: true,
                hand_offset: Vec3::new(0.0, 0.0, 0.015),
            },
        );
        let out = dir.join("off.png");
        let a = RenderArgs {
            orbit: Some(20.0),
            ..args(&off, &out)
        };
        run(&a).unwrap();
        let png = read_png(&out);
        let (pic, r) = render(&a).unwrap();
        assert_eq!((png.width, png.height), (640, 480));
        assert_eq!(png, pic, "the PNG holds the picture drawn");
        assert_eq!((r.sequence, r.frame_slot, r.t_s), (0, 100, 0.0));
        assert_eq!(r.cameras, ["sim00", "sim01"]);
        assert!(r.truth && r.points > 1000, "{r:?}");
        assert!(r.hand_keypoint_gap_mm.unwrap() < 1e-6, "{r:?}");
        let cam = &r.camera;
        let box_centre = tr.box_pose.translation.vector;
        assert!(
            around(&png, project(cam, &box_centre), is_green),
            "box not green"
        );
        let (_, _, kp_true) = hand_vertices(&tr.hand);
        let palm = |kp: &[[f64; 3]], dz: f64| {
            Vec3::from(kp[0]) * 0.4 + Vec3::from(kp[9]) * 0.6 + Vec3::new(0.0, 0.0, dz)
        };
        let palm_fit = palm(&kp_true, 0.015);
        assert!(
            around(&png, project(cam, &palm_fit), is_reddish),
            "hand not red"
        );
        assert!(
            around(&png, project(cam, &tr.sphere_at), is_cloud),
            "no cloud"
        );
        assert_eq!(png.at(636, 3), Some(BACKGROUND));
        let cyan = png.rgb.chunks_exact(3).filter(|c| *c == TRUTH).count();
        assert!(cyan > 300, "{cyan} truth pixels");
        let wrist = project(cam, &Vec3::from(kp_true[0]));
        assert_eq!(png.at(wrist.0, wrist.1), Some(TRUTH));

        let exact = dir.join("exact.mcap");
        recording(
            &exact,
            &Spec {
                truth: false,
                depth: true,
                hand_offset: Vec3::zeros(),
            },
        );
        let (pic, r) = render(&RenderArgs {
            orbit: Some(20.0),
            ..args(&exact, &out)
        })
        .unwrap();
        assert!(!r.truth);
        let palm_exact = palm(&kp_true, 0.0);
        assert!(
            around(&pic, project(&r.camera, &palm_exact), is_green),
            "hand not green"
        );
        assert!(around(&pic, project(&r.camera, &box_centre), is_green));
        assert_eq!(pic.rgb.chunks_exact(3).filter(|c| *c == TRUTH).count(), 0);
        for m in &r.models {
            assert!(m.residual_median_mm.unwrap() < 1.0, "{m:?}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// `--camera sim01` draws from that camera: its image size, and the box where the camera
    /// sees it; `--at` picks the nearest set with depth (sets 0 and 3 have it).
    #[test]
    fn a_rig_camera_view_and_the_nearest_set_with_depth() {
        let dir = temp_dir("camera");
        let p = dir.join("rec.mcap");
        recording(
            &p,
            &Spec {
                truth: false,
                depth: true,
                hand_offset: Vec3::zeros(),
            },
        );
        let out = dir.join("cam.png");
        let a = RenderArgs {
            camera: Some("sim01".into()),
            at: 0.09,
            ..args(&p, &out)
        };
        let (pic, r) = render(&a).unwrap();
        assert_eq!((r.sequence, r.view.as_str()), (3, "camera sim01"));
        assert!((r.t_s - 3.0 * PERIOD as f64 * 1e-9).abs() < 1e-9);
        assert_eq!((pic.width, pic.height), (640, 480));
        let box_centre = truth().box_pose.translation.vector;
        assert!(around(&pic, project(&r.camera, &box_centre), is_green));
        for (at, seq) in [(0.04, 0), (0.06, 3), (0.17, 3)] {
            let (_, r) = render(&RenderArgs {
                at,
                ..args(&p, &out)
            })
            .unwrap();
            assert_eq!(r.sequence, seq, "--at {at}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A camera the recording lacks, a time outside it, an existing --out (and the recording
    /// as --out) and a recording without depth: each a clear error naming the camera, the
    /// time or the file, with nothing written.
    #[test]
    fn bad_camera_time_out_and_depth_are_clear_errors() {
        let dir = temp_dir("errors");
        let p = dir.join("rec.mcap");
        recording(
            &p,
            &Spec {
                truth: true,
                depth: true,
                hand_offset: Vec3::zeros(),
            },
        );
        let out = dir.join("view.png");
        let err = |a: RenderArgs| format!("{:#}", run(&a).unwrap_err());
        let e = err(RenderArgs {
            camera: Some("sim07".into()),
            ..args(&p, &out)
        });
        assert!(
            e.contains("--camera sim07") && e.contains("sim00, sim01"),
            "{e}"
        );
        let e = err(RenderArgs {
            at: 5.0,
            ..args(&p, &out)
        });
        assert!(
            e.contains("--at 5 s") && e.contains("beyond") && e.contains("0.167 s"),
            "{e}"
        );
        let e = err(RenderArgs {
            at: -1.0,
            ..args(&p, &out)
        });
        assert!(e.contains("--at -1 s"), "{e}");
        let e = err(RenderArgs {
            at: f64::NAN,
            ..args(&p, &out)
        });
        assert!(e.contains("--at NaN s"), "{e}");
        assert!(!out.exists());
        std::fs::write(&out, b"keep").unwrap();
        let e = err(args(&p, &out));
        assert!(
            e.contains(&out.display().to_string()) && e.contains("already exists"),
            "{e}"
        );
        assert_eq!(std::fs::read(&out).unwrap(), b"keep");
        run(&RenderArgs {
            force: true,
            ..args(&p, &out)
        })
        .unwrap();
        assert_eq!(read_png(&out).width, 640);
        let e = err(RenderArgs {
            force: true,
            ..args(&p, &p)
        });
        assert!(e.contains("is the input"), "{e}");
        let nodepth = dir.join("nodepth.mcap");
        recording(
            &nodepth,
            &Spec {
                truth: true,
                depth: false,
                hand_offset: Vec3::zeros(),
            },
        );
        let e = err(args(&nodepth, &dir.join("n.png")));
        assert!(
            e.contains("nodepth.mcap") && e.contains("no fitted set has recorded depth"),
            "{e}"
        );
        assert!(!dir.join("n.png").exists());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The flags: --at and --out required, --camera and --orbit exclusive, units in the help.
    #[test]
    fn flags_parse_as_documented() {
        #[derive(clap::Parser, Debug)]
        struct Cli {
            #[command(flatten)]
            a: RenderArgs,
        }
        use clap::{CommandFactory, Parser};
        let a = Cli::try_parse_from(["r", "x.mcap", "--at", "1.5", "--out", "v.png"])
            .unwrap()
            .a;
        assert_eq!((a.at, a.camera, a.orbit, a.force), (1.5, None, None, false));
        let a = Cli::try_parse_from([
            "r", "x.mcap", "--at", "0", "--out", "v.png", "--orbit", "-30",
        ])
        .unwrap()
        .a;
        assert_eq!(a.orbit, Some(-30.0));
        assert!(Cli::try_parse_from(["r", "x.mcap", "--out", "v.png"]).is_err());
        assert!(Cli::try_parse_from(["r", "x.mcap", "--at", "1"]).is_err());
        let both = [
            "r", "x.mcap", "--at", "1", "--out", "v", "--camera", "s", "--orbit", "3",
        ];
        assert!(Cli::try_parse_from(both).is_err());
        let help = Cli::command().render_long_help().to_string();
        for needle in ["SECONDS", "SERIAL", "DEG", "(s)", "(°)"] {
            assert!(help.contains(needle), "{needle}: {help}");
        }
    }

    /// The orbit view frames what it is given: every point inside the margins, the points'
    /// extent centred, filling the image to the margins in one direction; the camera sits at
    /// the azimuth and elevation asked, looking at the target.
    #[test]
    fn the_orbit_view_frames_its_content() {
        let target = Vec3::new(0.0, 0.0, 0.1);
        let content = [
            Vec3::new(-0.3, 0.05, 0.0),
            Vec3::new(0.1, 0.2, 0.3),
            Vec3::new(0.2, -0.25, 0.05),
        ];
        for deg in [0.0, 90.0, 300.0] {
            let cam = orbit_camera(&target, &Pose::identity(), deg, &content);
            let k = cam.intrinsics;
            assert_eq!((k.width, k.height), (640, 480));
            let eye = cam.pose.translation.vector - target;
            let az = eye.y.atan2(eye.x).to_degrees().rem_euclid(360.0);
            assert!((az - deg).abs() < 1e-6, "{az} vs {deg}");
            let el = (eye.z / eye.norm()).asin().to_degrees();
            assert!((el - ORBIT_ELEVATION_DEG).abs() < 1e-6, "{el}");
            let forward = cam.pose.rotation * Vec3::z();
            assert!(
                (forward + eye.normalize()).norm() < 1e-9,
                "not looking at the target"
            );
            let px: Vec<(f64, f64)> = content
                .iter()
                .map(|p| {
                    let pc = cam.pose.inverse().transform_point(&(*p).into()).coords;
                    k.project(&pc).unwrap()
                })
                .collect();
            let (u0, u1) = px
                .iter()
                .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
            let (v0, v1) = px
                .iter()
                .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
            assert!(
                u0 >= 0.06 * 640.0 - 1.0 && u1 <= 0.94 * 640.0 + 1.0,
                "{u0} {u1}"
            );
            assert!(
                v0 >= 0.11 * 480.0 - 1.0 && v1 <= 0.89 * 480.0 + 1.0,
                "{v0} {v1}"
            );
            assert!(
                ((u0 + u1) / 2.0 - 319.5).abs() < 1e-6 && ((v0 + v1) / 2.0 - 239.5).abs() < 1e-6
            );
            let fills =
                (u1 - u0 - 0.88 * 640.0).abs() < 1e-6 || (v1 - v0 - 0.78 * 480.0).abs() < 1e-6;
            assert!(fills, "{u0}..{u1} × {v0}..{v1}");
        }
    }

    /// The colour map: green at 0 mm, yellow at 5 mm, red from 10 mm on (and for NaN).
    #[test]
    fn residual_colours_run_from_green_to_red() {
        assert_eq!(residual_colour(0.0), [40, 200, 60]);
        assert_eq!(residual_colour(5.0), [235, 210, 40]);
        assert_eq!(residual_colour(10.0), [225, 35, 35]);
        assert_eq!(residual_colour(50.0), residual_colour(10.0));
        assert_eq!(residual_colour(f64::NAN), residual_colour(10.0));
        assert_eq!(residual_colour(-1.0), residual_colour(0.0));
    }

    /// Residuals: a point 4 mm off a triangle gives its vertices 4 mm; a point beyond the
    /// gate, none; two models share nothing (each point counts for the nearer), but a vertex
    /// no point was shared to takes its distance to the nearest point within the gate.
    #[test]
    fn residuals_share_each_point_to_its_nearest_model() {
        let tri = |z: f64| Model {
            name: format!("z{z}"),
            vertices: vec![
                Vec3::new(0.0, 0.0, z),
                Vec3::new(0.1, 0.0, z),
                Vec3::new(0.0, 0.1, z),
            ],
            faces: vec![[0, 1, 2]],
        };
        let models = [tri(0.0), tri(0.03)];
        let r = residuals(&models, &[Vec3::new(0.02, 0.02, 0.004)]);
        for v in &r[0] {
            assert!((v.unwrap() - 4.0).abs() < 1e-9, "{v:?}");
        }
        assert!(r[1].iter().all(Option::is_none));
        let r = residuals(&models, &[Vec3::new(0.0, 0.0, 0.012)]);
        assert!(r[0][0].is_some_and(|d| (d - 12.0).abs() < 1e-9), "{r:?}");
        assert!(r[1][0].is_some_and(|d| (d - 18.0).abs() < 1e-9), "{r:?}");
        assert!(r[1][1].is_none(), "{r:?}");
        let r = residuals(&models, &[Vec3::new(0.02, 0.02, -0.05)]);
        assert!(r.iter().flatten().all(Option::is_none));
    }
}
