//! Where the sim's table objects rest (`--objects-pose`): the stable resting poses of a mesh,
//! from its convex hull, and the seeded placements built on them.
//!
//! - [`ObjectsPose::Upright`]: the scene's own poses ([`crate::scene::SIM_YCB_OBJECTS`]),
//!   unchanged.
//! - [`ObjectsPose::Resting`]: each table object in one of its mesh's [`stable_poses`] (a box
//!   on any face, a can lying or standing), turned by a random yaw about the table normal and
//!   shifted a little on the table, its lowest vertex exactly at the table (z = 0). Bounding
//!   circles of table objects never overlap (a placement that would is drawn again), and no
//!   object comes within [`CAN_MARGIN_M`] of the grasped can.
//! - [`ObjectsPose::Random`]: the resting placement, then one pair of table objects brought
//!   into contact: either touching (the mover placed with bounding circles just touching,
//!   then slid towards its neighbour until the meshes meet), or leaning (the mover tilted about
//!   its support edge until it rests against its neighbour). Contacts are measured with
//!   [`MeshSdf`] signed distances of one mesh's vertices against the other, both ways; no
//!   penetration deeper than [`MAX_PENETRATION_M`] is accepted.
//!
//! Everything is deterministic for a seed ([`dexrig_fit::rng::Rng`]). The grasped can (the
//! scene's first object) is never moved: the scripted grasp moves it.

use std::collections::{HashMap, HashSet};
use std::f64::consts::{PI, TAU};

use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use nalgebra::{Translation3, Unit, UnitQuaternion};

/// How the sim places its table objects (`--objects-pose`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObjectsPose {
    /// The scene's own poses, standing as they always did (the default).
    #[default]
    Upright,
    /// Each table object in one of its stable resting poses, random yaw and shift.
    Resting,
    /// Resting, plus one pair touching or one object leaning on another.
    Random,
}

impl ObjectsPose {
    /// `upright`, `resting` or `random`.
    pub fn name(self) -> &'static str {
        match self {
            ObjectsPose::Upright => "upright",
            ObjectsPose::Resting => "resting",
            ObjectsPose::Random => "random",
        }
    }

    /// From `upright`, `resting` or `random`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "upright" => Some(ObjectsPose::Upright),
            "resting" => Some(ObjectsPose::Resting),
            "random" => Some(ObjectsPose::Random),
            _ => None,
        }
    }
}

/// The placement of the table objects: mode and seed (the seed matters unless upright).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Placement {
    /// The mode.
    pub mode: ObjectsPose,
    /// The seed of the draws.
    pub seed: u64,
}

/// Support points within this height (m) of the lowest one count as touching the table.
pub const SUPPORT_TOLERANCE_M: f64 = 0.0005;
/// A pose is stable when the centre of mass projects at least this far (m) inside the support
/// polygon.
pub const STABLE_MARGIN_M: f64 = 0.001;
/// Hull faces whose normals lie within this angle (rad) are one support candidate.
const CLUSTER_ANGLE_RAD: f64 = 1.0 * PI / 180.0;
/// Stable poses whose normals lie within this angle (rad) are one: the most stable stays.
pub const MERGE_ANGLE_RAD: f64 = 15.0 * PI / 180.0;
/// Largest random shift (m) of a resting object from its nominal place, per axis.
pub const SHIFT_M: f64 = 0.02;
/// Clearance (m) every table object keeps from the grasped can's surface (room for the hand).
pub const CAN_MARGIN_M: f64 = 0.03;
/// Table objects stay at x ≥ this (m): the hand and its forearm come from −x.
pub const HAND_X_M: f64 = 0.0;
/// Table objects stay within ±this (m) in x and y (the daemon's default workspace is ±0.35).
pub const TABLE_HALF_M: f64 = 0.34;
/// Meshes closer than this (m) touch.
pub const CONTACT_M: f64 = 0.001;
/// The deepest penetration (m) a touching or leaning pair may have.
pub const MAX_PENETRATION_M: f64 = 0.002;
/// Smallest tilt (rad) that counts as leaning.
pub const MIN_LEAN_RAD: f64 = 3.0 * PI / 180.0;
/// Largest tilt (rad) tried when leaning.
const MAX_LEAN_RAD: f64 = 60.0 * PI / 180.0;
/// Draws per object before it keeps its upright pose.
const ATTEMPTS: usize = 64;

/// One stable resting pose of a mesh.
#[derive(Debug, Clone, Copy)]
pub struct StablePose {
    /// The outward normal (object frame) of the hull face it stands on.
    pub normal: Vec3,
    /// `R_world_object` that puts that face down (normal to world −z), before any yaw.
    pub rotation: UnitQuaternion<f64>,
    /// Area (m²) of the support polygon.
    pub support_area: f64,
    /// Distance (m) from the centre of mass's projection to the nearest support polygon edge.
    pub margin: f64,
}

/// The convex hull of `points`: outward-oriented triangles (indices into `points`); empty when
/// the points are fewer than 4, flat, or the hull does not close (numerically degenerate input).
/// Quickhull: each face keeps the points above it, and the farthest of them is added next;
/// points within 10⁻⁶ of the hull's size of a face plane count as on it. Deterministic.
pub fn convex_hull(points: &[Vec3]) -> Vec<[u32; 3]> {
    struct Face {
        v: [u32; 3],
        n: Vec3,
        d: f64,
        alive: bool,
        outside: Vec<u32>,
    }
    if points.len() < 4 {
        return Vec::new();
    }
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let eps = (hi - lo).norm().max(1e-6) * 1e-6;
    let far = |from: &dyn Fn(&Vec3) -> f64| -> usize {
        let mut best = (0, f64::MIN);
        for (i, p) in points.iter().enumerate() {
            let d = from(p);
            if d > best.1 {
                best = (i, d);
            }
        }
        best.0
    };
    let i0 = far(&|p: &Vec3| -p.x);
    let a = points[i0];
    let i1 = far(&|p: &Vec3| (p - a).norm());
    let b = points[i1];
    let ab = (b - a).normalize();
    let i2 = far(&|p: &Vec3| (p - a - ab * (p - a).dot(&ab)).norm());
    let c = points[i2];
    let nabc = (b - a).cross(&(c - a));
    if nabc.norm() < eps * eps {
        return Vec::new();
    }
    let nabc = nabc.normalize();
    let i3 = far(&|p: &Vec3| (p - a).dot(&nabc).abs());
    if (points[i3] - a).dot(&nabc).abs() < eps {
        return Vec::new();
    }
    let inner = (a + b + c + points[i3]) / 4.0;
    let make = |v: [u32; 3]| -> Face {
        let [p, q, r] = v.map(|i| points[i as usize]);
        let n = (q - p).cross(&(r - p));
        let n = if n.norm() > 0.0 { n.normalize() } else { n };
        let (v, n) = if n.dot(&(inner - p)) > 0.0 {
            ([v[0], v[2], v[1]], -n)
        } else {
            (v, n)
        };
        Face {
            v,
            n,
            d: n.dot(&p),
            alive: true,
            outside: Vec::new(),
        }
    };
    let [j0, j1, j2, j3] = [i0, i1, i2, i3].map(|i| i as u32);
    let mut faces = vec![
        make([j0, j1, j2]),
        make([j0, j1, j3]),
        make([j0, j2, j3]),
        make([j1, j2, j3]),
    ];
    // Directed edge → the face holding it.
    let mut owner: HashMap<(u32, u32), usize> = HashMap::new();
    for (k, f) in faces.iter().enumerate() {
        for e in 0..3 {
            owner.insert((f.v[e], f.v[(e + 1) % 3]), k);
        }
    }
    let assign = |faces: &mut Vec<Face>, from: &[usize], pts: &[u32]| {
        for &i in pts {
            let p = points[i as usize];
            if let Some(&k) = from
                .iter()
                .find(|&&k| faces[k].n.dot(&p) - faces[k].d > eps)
            {
                faces[k].outside.push(i);
            }
        }
    };
    let others: Vec<u32> = (0..points.len() as u32)
        .filter(|i| ![j0, j1, j2, j3].contains(i))
        .collect();
    assign(&mut faces, &[0, 1, 2, 3], &others);
    let limit = 8 * points.len() + 64;
    let mut queue: Vec<usize> = vec![0, 1, 2, 3];
    while let Some(start) = queue.pop() {
        if !faces[start].alive || faces[start].outside.is_empty() {
            continue;
        }
        let f = &faces[start];
        let &apex = f
            .outside
            .iter()
            .max_by(|x, y| {
                let (px, py) = (points[**x as usize], points[**y as usize]);
                (f.n.dot(&px)).total_cmp(&f.n.dot(&py)).then(y.cmp(x))
            })
            .unwrap_or(&0);
        let p = points[apex as usize];
        // The faces that see the apex, connected to `start`.
        let mut visible = vec![start];
        let mut seen = HashSet::from([start]);
        let mut k = 0;
        while k < visible.len() {
            let v = faces[visible[k]].v;
            for e in 0..3 {
                if let Some(&nb) = owner.get(&(v[(e + 1) % 3], v[e])) {
                    if seen.insert(nb) && faces[nb].n.dot(&p) - faces[nb].d > eps {
                        visible.push(nb);
                    }
                }
            }
            k += 1;
        }
        let vis: HashSet<usize> = visible.iter().copied().collect();
        let mut horizon = Vec::new();
        let mut orphans = Vec::new();
        for &k in &visible {
            let v = faces[k].v;
            for e in 0..3 {
                let (x, y) = (v[e], v[(e + 1) % 3]);
                if !owner.get(&(y, x)).is_some_and(|nb| vis.contains(nb)) {
                    horizon.push((x, y));
                }
            }
            faces[k].alive = false;
            orphans.append(&mut faces[k].outside);
        }
        for &k in &visible {
            let v = faces[k].v;
            for e in 0..3 {
                owner.remove(&(v[e], v[(e + 1) % 3]));
            }
        }
        let mut fresh = Vec::with_capacity(horizon.len());
        for (x, y) in horizon {
            let k = faces.len();
            faces.push(make([x, y, apex]));
            let v = faces[k].v;
            for e in 0..3 {
                owner.insert((v[e], v[(e + 1) % 3]), k);
            }
            fresh.push(k);
        }
        orphans.retain(|&i| i != apex);
        assign(&mut faces, &fresh, &orphans);
        queue.extend(fresh.iter().rev());
        if faces.len() > limit {
            return Vec::new();
        }
    }
    let out: Vec<[u32; 3]> = faces.iter().filter(|f| f.alive).map(|f| f.v).collect();
    // Closed: every directed edge has its reverse.
    if out
        .iter()
        .all(|v| (0..3).all(|e| owner.contains_key(&(v[(e + 1) % 3], v[e]))))
    {
        out
    } else {
        Vec::new()
    }
}

/// The centre of mass of `mesh` as a solid of uniform density (signed tetrahedra); the
/// area-weighted surface centroid when the mesh encloses no volume.
pub fn centre_of_mass(mesh: &Mesh) -> Vec3 {
    let v = mesh.vertices();
    let (mut vol, mut cv, mut area, mut ca) = (0.0, Vec3::zeros(), 0.0, Vec3::zeros());
    for f in mesh.faces() {
        let [a, b, c] = f.map(|i| v[i as usize]);
        let t = a.dot(&b.cross(&c)) / 6.0;
        vol += t;
        cv += (a + b + c) * (t / 4.0);
        let s = (b - a).cross(&(c - a)).norm() / 2.0;
        area += s;
        ca += (a + b + c) * (s / 3.0);
    }
    let (lo, hi) = mesh.bounds();
    let size = (hi - lo).norm();
    if vol.abs() > 1e-6 * size * size * size {
        cv / vol
    } else if area > 0.0 {
        ca / area
    } else {
        (lo + hi) / 2.0
    }
}

/// The rotation that takes `n` (unit) to world −z.
fn face_down(n: &Vec3) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(n, &-Vec3::z())
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vec3::x_axis(), PI))
}

/// 2D convex hull (Andrew's monotone chain), counter-clockwise, no collinear points.
fn hull_2d(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = out.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while out.len() >= start + 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0
            {
                out.pop();
            }
            out.push(p);
        }
        out.pop();
    }
    out
}

/// The stable resting poses of `mesh` on a horizontal table: for each face (cluster) of its
/// convex hull, the rotation putting that face down, kept when the centre of mass
/// ([`centre_of_mass`]) projects at least [`STABLE_MARGIN_M`] inside the support polygon (the
/// hull points within [`SUPPORT_TOLERANCE_M`] of the table); of poses within
/// [`MERGE_ANGLE_RAD`] of each other only the most stable. Larger support faces first.
pub fn stable_poses(mesh: &Mesh) -> Vec<StablePose> {
    let pts = mesh.vertices();
    let hull = convex_hull(pts);
    let mut hv: Vec<u32> = hull.iter().flatten().copied().collect();
    hv.sort_unstable();
    hv.dedup();
    let hp: Vec<Vec3> = hv.iter().map(|&i| pts[i as usize]).collect();
    let com = centre_of_mass(mesh);
    let mut cand: Vec<(Vec3, f64)> = hull
        .iter()
        .filter_map(|f| {
            let [a, b, c] = f.map(|i| pts[i as usize]);
            let n = (b - a).cross(&(c - a));
            let area = n.norm() / 2.0;
            (area > 0.0).then(|| (n / (2.0 * area), area))
        })
        .collect();
    cand.sort_by(|x, y| y.1.total_cmp(&x.1));
    let cos_cluster = CLUSTER_ANGLE_RAD.cos();
    let mut reps: Vec<Vec3> = Vec::new();
    for (n, _) in &cand {
        if !reps.iter().any(|r| r.dot(n) > cos_cluster) {
            reps.push(*n);
        }
    }
    let mut out = Vec::new();
    for n in reps {
        let h = hp.iter().map(|p| p.dot(&n)).fold(f64::MIN, f64::max);
        let e1 = if n.x.abs() < 0.9 {
            Vec3::x()
        } else {
            Vec3::y()
        };
        let e1 = (e1 - n * e1.dot(&n)).normalize();
        let e2 = n.cross(&e1);
        let support: Vec<[f64; 2]> = hp
            .iter()
            .filter(|p| p.dot(&n) >= h - SUPPORT_TOLERANCE_M)
            .map(|p| [p.dot(&e1), p.dot(&e2)])
            .collect();
        let poly = hull_2d(support);
        if poly.len() < 3 {
            continue;
        }
        let c = [com.dot(&e1), com.dot(&e2)];
        let mut margin = f64::MAX;
        let mut area = 0.0;
        for k in 0..poly.len() {
            let (p, q) = (poly[k], poly[(k + 1) % poly.len()]);
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let len = dx.hypot(dy);
            if len > 0.0 {
                // Inside (counter-clockwise) is to the left of each edge.
                margin = margin.min((dx * (c[1] - p[1]) - dy * (c[0] - p[0])) / len);
            }
            area += p[0] * q[1] - q[0] * p[1];
        }
        if margin >= STABLE_MARGIN_M {
            out.push(StablePose {
                normal: n,
                rotation: face_down(&n),
                support_area: area / 2.0,
                margin,
            });
        }
    }
    // One pose per direction: of stable poses within 15° of each other (a scan's uneven face,
    // a cylinder's many side strips) the most stable (largest margin) stays.
    out.sort_by(|a, b| b.margin.total_cmp(&a.margin));
    let cos_merge = MERGE_ANGLE_RAD.cos();
    let mut kept: Vec<StablePose> = Vec::new();
    for p in out {
        if !kept.iter().any(|k| k.normal.dot(&p.normal) > cos_merge) {
            kept.push(p);
        }
    }
    kept.sort_by(|a, b| b.support_area.total_cmp(&a.support_area));
    kept
}

/// `T_world_object` for `mesh` turned by `rotation`, then by `yaw` about world z, its centre
/// of mass `com` (object frame) above `(x, y)` and its lowest vertex at z = 0.
pub fn rest_pose(
    mesh: &Mesh,
    com: &Vec3,
    rotation: UnitQuaternion<f64>,
    yaw: f64,
    x: f64,
    y: f64,
) -> Pose {
    let r = UnitQuaternion::from_axis_angle(&Vec3::z_axis(), yaw) * rotation;
    let zmin = mesh
        .vertices()
        .iter()
        .map(|v| (r * v).z)
        .fold(f64::MAX, f64::min);
    let c = r * com;
    Pose::from_parts(Translation3::new(x - c.x, y - c.y, -zmin), r)
}

/// A table object to place.
pub struct TableObject<'a> {
    /// Its mesh (object frame).
    pub mesh: &'a Mesh,
    /// Its upright pose (the scene's own): kept when upright, or when no draw fits.
    pub upright: Pose,
}

/// How one object ended up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Placed {
    /// Its upright pose.
    Upright,
    /// Its stable pose number `index` ([`stable_poses`]).
    Resting {
        /// Index into [`stable_poses`].
        index: usize,
    },
    /// Resting, slid against table object `other` until they touch.
    Touching {
        /// Index into [`stable_poses`].
        index: usize,
        /// The table object it touches (index into the placed objects).
        other: usize,
    },
    /// Tilted by `tilt_rad` from its stable pose `index`, leaning on table object `on`.
    Leaning {
        /// Index into [`stable_poses`].
        index: usize,
        /// The table object it leans on.
        on: usize,
        /// Its tilt (rad).
        tilt_rad: f64,
    },
}

/// Room the scripted grasp needs, which table objects keep clear of by [`CAN_MARGIN_M`]: the
/// vertical capsule swept by the grasped can's axis from `from` to `to` (world x, y; m), of
/// `radius` (m), above `above_z` (m; the can at rest: everything, the lifted can: its height).
#[derive(Debug, Clone, Copy)]
pub struct Keepout {
    /// One end of the axis's path (m, world x, y).
    pub from: [f64; 2],
    /// The other end (m, world x, y).
    pub to: [f64; 2],
    /// The can's radius (m).
    pub radius: f64,
    /// Only points above this height (m) are kept out.
    pub above_z: f64,
}

impl Keepout {
    /// Whether `p` (world) keeps [`CAN_MARGIN_M`] clear of it.
    fn clear(&self, p: &nalgebra::Point3<f64>) -> bool {
        if p.z <= self.above_z {
            return true;
        }
        let (d, q) = (
            [self.to[0] - self.from[0], self.to[1] - self.from[1]],
            [p.x - self.from[0], p.y - self.from[1]],
        );
        let len2 = d[0] * d[0] + d[1] * d[1];
        let t = if len2 > 0.0 {
            ((q[0] * d[0] + q[1] * d[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (q[0] - t * d[0]).hypot(q[1] - t * d[1]) >= self.radius + CAN_MARGIN_M
    }
}

struct Body<'a> {
    mesh: &'a Mesh,
    com: Vec3,
    stable: Vec<StablePose>,
    sdf: Option<MeshSdf>,
}

/// The bounding circle of `mesh` at `pose` about its centre of mass: `(x, y, radius)`.
fn circle(b: &Body<'_>, pose: &Pose) -> (f64, f64, f64) {
    let c = pose * nalgebra::Point3::from(b.com);
    let r = b
        .mesh
        .vertices()
        .iter()
        .map(|v| {
            let p = pose * nalgebra::Point3::from(*v);
            (p.x - c.x).hypot(p.y - c.y)
        })
        .fold(0.0, f64::max);
    (c.x, c.y, r)
}

/// Whether `mesh` at `pose` lies on the table within ±[`TABLE_HALF_M`], at x ≥ [`HAND_X_M`],
/// clear of every keepout.
fn in_bounds(mesh: &Mesh, pose: &Pose, keep: &[Keepout]) -> bool {
    mesh.vertices().iter().all(|v| {
        let p = pose * nalgebra::Point3::from(*v);
        p.x.abs() <= TABLE_HALF_M
            && p.y.abs() <= TABLE_HALF_M
            && p.x >= HAND_X_M
            && keep.iter().all(|k| k.clear(&p))
    })
}

/// The smallest signed distance (m) between the meshes of `a` at `pa` and `b` at `pb`: each
/// mesh's vertices against the other's [`MeshSdf`], both ways, capped at `cap`.
pub fn mesh_gap(a: &MeshSdf, pa: &Pose, b: &MeshSdf, pb: &Pose, cap: f64) -> f64 {
    let one = |s: &MeshSdf, ps: &Pose, o: &MeshSdf, po: &Pose| {
        let to_s = ps.inverse() * po;
        o.vertices()
            .iter()
            .filter_map(|v| {
                let p = (to_s * nalgebra::Point3::from(*v)).coords;
                s.closest_within(&p, cap).map(|c| c.signed_distance())
            })
            .fold(cap, f64::min)
    };
    one(a, pa, b, pb).min(one(b, pb, a, pa))
}

/// Places the table objects for `placement`, keeping clear of the grasp (`keep`; the first
/// is the can at rest, which objects are pushed away from). Returns one pose per object, and
/// how it was placed (indices of other objects are into `objects`).
///
/// # Errors
/// A mesh whose BVH does not build (random mode only).
pub fn place(
    objects: &[TableObject<'_>],
    keep: &[Keepout],
    placement: Placement,
) -> Result<Vec<(Pose, Placed)>, dexrig_fit::sdf::SdfError> {
    let mut out: Vec<(Pose, Placed)> = objects
        .iter()
        .map(|o| (o.upright, Placed::Upright))
        .collect();
    if placement.mode == ObjectsPose::Upright {
        return Ok(out);
    }
    let mut bodies = Vec::with_capacity(objects.len());
    for o in objects {
        bodies.push(Body {
            mesh: o.mesh,
            com: centre_of_mass(o.mesh),
            stable: stable_poses(o.mesh),
            sdf: None,
        });
    }
    let mut rng = Rng::new(placement.seed ^ 0x000B_1EC7_5EED_u64.rotate_left(17));
    let mut circles: Vec<(f64, f64, f64)> = Vec::new();
    for (i, (o, b)) in objects.iter().zip(&bodies).enumerate() {
        // The nominal place: the upright pose's centre of mass.
        let nominal = o.upright * nalgebra::Point3::from(b.com);
        let mut done = None;
        for _ in 0..ATTEMPTS {
            if b.stable.is_empty() {
                break;
            }
            let k = (rng.next_u64() % b.stable.len() as u64) as usize;
            let yaw = rng.range(0.0, TAU);
            let (mut x, mut y) = (
                nominal.x + rng.range(-SHIFT_M, SHIFT_M),
                nominal.y + rng.range(-SHIFT_M, SHIFT_M),
            );
            let mut pose = rest_pose(b.mesh, &b.com, b.stable[k].rotation, yaw, x, y);
            // Pushed away from the can, along the line from its axis, until clear.
            if let Some(rest) = keep.first() {
                for _ in 0..40 {
                    if in_bounds(b.mesh, &pose, keep) {
                        break;
                    }
                    let (dx, dy) = (x - rest.from[0], y - rest.from[1]);
                    let d = dx.hypot(dy).max(1e-9);
                    x += 0.005 * dx / d;
                    y += 0.005 * dy / d;
                    pose = rest_pose(b.mesh, &b.com, b.stable[k].rotation, yaw, x, y);
                }
            }
            let c = circle(b, &pose);
            let free = circles
                .iter()
                .all(|o| (o.0 - c.0).hypot(o.1 - c.1) >= o.2 + c.2);
            if free && in_bounds(b.mesh, &pose, keep) {
                done = Some((pose, k, c));
                break;
            }
        }
        match done {
            Some((pose, k, c)) => {
                out[i] = (pose, Placed::Resting { index: k });
                circles.push(c);
            }
            None => circles.push(circle(b, &o.upright)),
        }
    }
    if placement.mode == ObjectsPose::Random && objects.len() >= 2 {
        for b in &mut bodies {
            b.sdf = Some(MeshSdf::new(b.mesh, "placed object")?);
        }
        contact(&bodies, &mut out, &mut circles, keep, &mut rng);
    }
    Ok(out)
}

/// Random mode: one pair of table objects brought into contact, touching or leaning.
fn contact(
    bodies: &[Body<'_>],
    out: &mut [(Pose, Placed)],
    circles: &mut [(f64, f64, f64)],
    keep: &[Keepout],
    rng: &mut Rng,
) {
    let n = bodies.len() as u64;
    let lean = rng.uniform() < 0.5;
    let anchor = (rng.next_u64() % n) as usize;
    let mover = (anchor + 1 + (rng.next_u64() % (n - 1)) as usize) % bodies.len();
    let index = match out[mover].1 {
        Placed::Resting { index } => index,
        _ => return,
    };
    let (a, b) = (&bodies[anchor], &bodies[mover]);
    let (Some(sa), Some(sb)) = (&a.sdf, &b.sdf) else {
        return;
    };
    let pa = out[anchor].0;
    let ca = circles[anchor];
    let cb = circles[mover];
    let base = out[mover].0;
    for _ in 0..ATTEMPTS {
        let phi = rng.range(0.0, TAU);
        let gap_back = rng.range(0.01, 0.03);
        let u = Vec3::new(phi.cos(), phi.sin(), 0.0);
        // Circles just touching.
        let com = base * nalgebra::Point3::from(b.com);
        let target = Vec3::new(ca.0, ca.1, 0.0) + u * (ca.2 + cb.2);
        let mut pose = Pose::from_parts(
            Translation3::from(base.translation.vector + target - Vec3::new(com.x, com.y, 0.0)),
            base.rotation,
        );
        // Slid towards the anchor until the meshes meet.
        let cap = 0.03;
        let mut g = mesh_gap(sa, &pa, sb, &pose, cap);
        let mut travelled = 0.0;
        let mut met = false;
        for _ in 0..200 {
            if g <= CONTACT_M {
                met = true;
                break;
            }
            let step = (0.7 * g).max(0.0003);
            travelled += step;
            if travelled > ca.2 + cb.2 + 0.01 {
                break;
            }
            pose = Pose::from_parts(
                Translation3::from(pose.translation.vector - u * step),
                pose.rotation,
            );
            g = mesh_gap(sa, &pa, sb, &pose, cap);
        }
        if !met || g < -MAX_PENETRATION_M {
            continue;
        }
        let kind = if lean {
            match lean_on(sa, &pa, b, sb, pose, u, gap_back, cap) {
                Some((p, tilt)) => {
                    pose = p;
                    Placed::Leaning {
                        index,
                        on: anchor,
                        tilt_rad: tilt,
                    }
                }
                None => continue,
            }
        } else {
            Placed::Touching {
                index,
                other: anchor,
            }
        };
        let c = circle(b, &pose);
        let free = circles
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != anchor && *k != mover)
            .all(|(_, o)| (o.0 - c.0).hypot(o.1 - c.1) >= o.2 + c.2);
        if !free || !in_bounds(b.mesh, &pose, keep) {
            continue;
        }
        out[mover] = (pose, kind);
        circles[mover] = c;
        return;
    }
}

/// Backs `pose` (touching the anchor along −`u`) off by `back`, then tilts it about its support
/// edge nearest the anchor until it touches: the pose and its tilt, or `None` when the tilt
/// stays under [`MIN_LEAN_RAD`] or passes 60° before contact.
#[allow(clippy::too_many_arguments)]
fn lean_on(
    sa: &MeshSdf,
    pa: &Pose,
    b: &Body<'_>,
    sb: &MeshSdf,
    pose: Pose,
    u: Vec3,
    back: f64,
    cap: f64,
) -> Option<(Pose, f64)> {
    let start = Pose::from_parts(
        Translation3::from(pose.translation.vector + u * back),
        pose.rotation,
    );
    let world: Vec<Vec3> = b
        .mesh
        .vertices()
        .iter()
        .map(|v| (start * nalgebra::Point3::from(*v)).coords)
        .collect();
    let pivot = world
        .iter()
        .filter(|p| p.z <= SUPPORT_TOLERANCE_M)
        .min_by(|p, q| p.dot(&u).total_cmp(&q.dot(&u)))
        .copied()?;
    let reach = world
        .iter()
        .map(|p| (p - pivot).norm())
        .fold(0.0, f64::max)
        .max(1e-3);
    let axis = Unit::new_normalize(u.cross(&Vec3::z()));
    let tilted = |theta: f64| -> Pose {
        let r = UnitQuaternion::from_axis_angle(&axis, theta);
        let about = Translation3::from(pivot) * r * Translation3::from(-pivot);
        let p = about * start;
        let zmin = b
            .mesh
            .vertices()
            .iter()
            .map(|v| (p * nalgebra::Point3::from(*v)).z)
            .fold(f64::MAX, f64::min);
        Pose::from_parts(
            Translation3::from(p.translation.vector - Vec3::z() * zmin),
            p.rotation,
        )
    };
    let mut theta = 0.0;
    let mut p = start;
    let mut g = mesh_gap(sa, pa, sb, &p, cap);
    for _ in 0..400 {
        if g <= CONTACT_M {
            break;
        }
        theta += (0.7 * g / reach).max(0.1f64.to_radians());
        if theta > MAX_LEAN_RAD {
            return None;
        }
        p = tilted(theta);
        g = mesh_gap(sa, pa, sb, &p, cap);
    }
    ((-MAX_PENETRATION_M..=CONTACT_M).contains(&g) && theta >= MIN_LEAN_RAD).then_some((p, theta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_a_box_is_its_six_faces_and_encloses_every_point() {
        let m = dexrig_fit::mesh::shapes::box_mesh(Vec3::new(0.1, 0.2, 0.3), 0.03);
        let hull = convex_hull(m.vertices());
        let mut normals: Vec<[i64; 3]> = Vec::new();
        let mut area = 0.0;
        for f in &hull {
            let [a, b, c] = f.map(|i| m.vertices()[i as usize]);
            let n = (b - a).cross(&(c - a));
            area += n.norm() / 2.0;
            let n = n.normalize();
            for p in m.vertices() {
                assert!(n.dot(&(p - a)) < 1e-9);
            }
            normals.push([n.x, n.y, n.z].map(|x| (x * 1e6).round() as i64));
        }
        normals.sort_unstable();
        normals.dedup();
        assert_eq!(normals.len(), 6, "{normals:?}");
        let want = 2.0 * (0.1 * 0.2 + 0.2 * 0.3 + 0.1 * 0.3);
        assert!((area - want).abs() < 1e-9, "{area} against {want}");
    }

    #[test]
    fn names_round_trip() {
        for m in [
            ObjectsPose::Upright,
            ObjectsPose::Resting,
            ObjectsPose::Random,
        ] {
            assert_eq!(ObjectsPose::parse(m.name()), Some(m));
        }
        assert_eq!(ObjectsPose::parse("lying"), None);
    }
}
