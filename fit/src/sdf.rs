//! Closest-point and signed-distance queries against a triangle mesh through a BVH.
//!
//! The BVH is dexrig's own 4-wide SAH tree ([`crate::wbvh::WideBvh`], f32, SoA nodes and
//! packed triangles). It finds the closest triangle; the closest point and its barycentric
//! coordinates are then recomputed on that triangle in f64, so distances and gradients are
//! exact to f64 on the chosen triangle. parry3d's [`TriMesh`] is kept only to decide, once at
//! build, whether the mesh is closed and consistently oriented (and as the tests' reference).
//!
//! Queries are *local*: points must be in the mesh's (object) frame. Rigid objects never
//! rebuild the tree — callers move the points into the object frame with the inverse pose
//! ([`MeshSdf::closest_world`] does that for one point).

use parry3d::math::Vector as PVec;
use parry3d::shape::{TriMesh, TriMeshFlags};

use crate::wbvh::WideBvh;

use crate::geometry::{closest_point_on_triangle, triangle_normal};
use crate::math::{Pose, Vec3};
use crate::mesh::Mesh;

/// Errors building the query structure.
#[derive(Debug, thiserror::Error)]
pub enum SdfError {
    /// parry refused the mesh.
    #[error("{name}: cannot build BVH: {message}")]
    Build {
        /// Mesh label.
        name: String,
        /// What parry said.
        message: String,
    },
}

/// The answer to a closest-point query, in the frame the query point was given in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// Closest point on the surface (m).
    pub point: Vec3,
    /// Index of the triangle it lies on.
    pub triangle: u32,
    /// Barycentric coordinates (u, v, w) on that triangle's vertices (a, b, c).
    pub bary: [f64; 3],
    /// Unsigned distance from the query point (m).
    pub distance: f64,
    /// `true` when the query point is inside the closed mesh. Only meaningful when the mesh is
    /// oriented ([`MeshSdf::is_oriented`]); always `false` otherwise.
    pub inside: bool,
}

impl ClosestPoint {
    /// Signed distance (m): negative inside a closed oriented mesh.
    pub fn signed_distance(&self) -> f64 {
        if self.inside {
            -self.distance
        } else {
            self.distance
        }
    }
}

/// A mesh prepared for closest-point queries (object frame, metres).
pub struct MeshSdf {
    tree: WideBvh,
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    /// Each triangle's corners (a, b, c) in f64, contiguous: the refine after the f32 search
    /// reads one record instead of a face and three scattered vertices.
    tri64: Vec<[Vec3; 3]>,
    normals: Vec<Vec3>,
    /// Angle-weighted vertex pseudo-normals (oriented meshes only).
    vertex_normals: Vec<Vec3>,
    /// Per triangle, pseudo-normals of edges (ab, bc, ca): sum of the two adjacent face normals.
    edge_normals: Vec<[Vec3; 3]>,
    oriented: bool,
}

impl std::fmt::Debug for MeshSdf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshSdf")
            .field("vertices", &self.vertices.len())
            .field("triangles", &self.faces.len())
            .field("oriented", &self.oriented)
            .finish()
    }
}

fn to_parry(v: &Vec3) -> PVec {
    PVec::new(v.x as f32, v.y as f32, v.z as f32)
}

/// Barycentric coordinates below this count as zero when classifying the closest feature.
const FEATURE_EPS: f64 = 1e-9;

impl MeshSdf {
    /// Builds the BVH over `mesh`. Inside/outside is computed when the mesh's topology allows
    /// it (closed, consistently oriented, manifold); check [`MeshSdf::is_oriented`].
    ///
    /// # Errors
    /// When parry cannot build the tree.
    pub fn new(mesh: &Mesh, name: &str) -> Result<Self, SdfError> {
        let pverts: Vec<PVec> = mesh.vertices().iter().map(to_parry).collect();
        let faces = mesh.faces().to_vec();
        let parry =
            TriMesh::with_flags(pverts, faces.clone(), TriMeshFlags::ORIENTED).map_err(|e| {
                SdfError::Build {
                    name: name.to_owned(),
                    message: e.to_string(),
                }
            })?;
        // parry skips orientation silently on bad topology; that is how we learn it.
        let oriented = parry.pseudo_normals_if_oriented().is_some();
        drop(parry);
        let mut s = Self {
            tree: WideBvh::build(mesh.vertices(), &faces),
            vertices: mesh.vertices().to_vec(),
            faces,
            tri64: Vec::new(),
            normals: Vec::new(),
            vertex_normals: Vec::new(),
            edge_normals: Vec::new(),
            oriented,
        };
        s.refresh_triangles();
        if oriented {
            (s.vertex_normals, s.edge_normals) = pseudo_normals(&s.vertices, &s.faces, &s.normals);
        }
        Ok(s)
    }

    /// Builds a BVH that can be refitted when the vertices move ([`MeshSdf::set_vertices`]),
    /// for the deforming hand. No inside/outside (the hand's own sign is never needed).
    ///
    /// # Errors
    /// When parry cannot build the tree.
    pub fn new_deformable(mesh: &Mesh, name: &str) -> Result<Self, SdfError> {
        let faces = mesh.faces().to_vec();
        let nv = mesh.vertices().len();
        if let Some((t, f)) = faces
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|&i| i as usize >= nv))
        {
            return Err(SdfError::Build {
                name: name.to_owned(),
                message: format!("triangle {t} has vertex {f:?} of {nv}"),
            });
        }
        let mut s = Self {
            tree: WideBvh::build(mesh.vertices(), &faces),
            vertices: mesh.vertices().to_vec(),
            faces,
            tri64: Vec::new(),
            normals: Vec::new(),
            vertex_normals: Vec::new(),
            edge_normals: Vec::new(),
            oriented: false,
        };
        s.refresh_triangles();
        Ok(s)
    }

    /// Moves the vertices (same count, same faces) and refits the BVH in place; the tree is
    /// never rebuilt. Signs become unavailable.
    ///
    /// # Errors
    /// When the vertex count differs from the mesh's.
    pub fn set_vertices(&mut self, vertices: &[Vec3]) -> Result<(), SdfError> {
        if vertices.len() != self.vertices.len() {
            return Err(SdfError::Build {
                name: "deformable mesh".into(),
                message: format!(
                    "{} vertices given, the mesh has {}",
                    vertices.len(),
                    self.vertices.len()
                ),
            });
        }
        self.vertices.copy_from_slice(vertices);
        self.tree.refit(&self.vertices, &self.faces);
        self.oriented = false;
        self.refresh_triangles();
        Ok(())
    }

    fn refresh_triangles(&mut self) {
        let v = &self.vertices;
        self.normals.clear();
        self.tri64.clear();
        for f in &self.faces {
            let (a, b, c) = (v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]);
            self.normals.push(triangle_normal(&a, &b, &c));
            self.tri64.push([a, b, c]);
        }
    }

    /// Whether signed queries are available (closed, consistently oriented mesh).
    pub fn is_oriented(&self) -> bool {
        self.oriented
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.faces.len()
    }

    /// Vertices (m, object frame).
    pub fn vertices(&self) -> &[Vec3] {
        &self.vertices
    }

    /// Faces (vertex index triples).
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Outward unit normal of triangle `t` (object frame), zero if out of range.
    pub fn face_normal(&self, t: u32) -> Vec3 {
        self.normals
            .get(t as usize)
            .copied()
            .unwrap_or_else(Vec3::zeros)
    }

    /// Closest point on the mesh to `p` (object frame). `None` only for a non-finite `p`.
    pub fn closest(&self, p: &Vec3) -> Option<ClosestPoint> {
        self.closest_within(p, f64::MAX)
    }

    /// Gated query: the closest point if it lies within `max_dist` (m) of `p`, else `None`.
    /// Much cheaper than [`MeshSdf::closest`] when most points are far from the surface.
    pub fn closest_within(&self, p: &Vec3, max_dist: f64) -> Option<ClosestPoint> {
        self.closest_with_hint(p, max_dist, None)
    }

    /// Gated query warm-started from a triangle that was closest for this point before (for
    /// example at the previous solver iteration): its distance bounds the search, so the BVH
    /// prunes most of the tree. The answer is the same as without the hint.
    pub fn closest_with_hint(
        &self,
        p: &Vec3,
        max_dist: f64,
        hint: Option<u32>,
    ) -> Option<ClosestPoint> {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return None;
        }
        let mut bound = max_dist;
        let mut best: Option<(u32, Vec3, [f64; 3], f64)> = None;
        if let Some(h) = hint {
            if let Some((q, bary, d)) = self.on_triangle(p, h) {
                if d <= bound {
                    bound = d;
                    best = Some((h, q, bary, d));
                }
            }
        }
        // The f32 search may misjudge by ~1e-7 m: widen its bound slightly, re-check in f64.
        let max_cost = if bound >= 1e18 {
            f32::MAX
        } else {
            let b = (bound * (1.0 + 1e-5) + 1e-7) as f32;
            b * b
        };
        let p32 = [p.x as f32, p.y as f32, p.z as f32];
        let found = self.tree.nearest(p32, max_cost);
        if let Some((tri, _)) = found {
            if best.is_none_or(|b| b.0 != tri) {
                if let Some((q, bary, d)) = self.on_triangle(p, tri) {
                    if best.is_none_or(|b| d < b.3) {
                        best = Some((tri, q, bary, d));
                    }
                }
            }
        }
        let (triangle, point, bary, distance) = best?;
        if distance > max_dist {
            return None;
        }
        let inside = self.oriented && (p - point).dot(&self.pseudo_normal(triangle, &bary)) < 0.0;
        Some(ClosestPoint {
            point,
            triangle,
            bary,
            distance,
            inside,
        })
    }

    /// Exact (f64) closest point, barycentrics and distance of `p` on triangle `t`.
    fn on_triangle(&self, p: &Vec3, t: u32) -> Option<(Vec3, [f64; 3], f64)> {
        let [a, b, c] = self.tri64.get(t as usize)?;
        let (q, bary) = closest_point_on_triangle(p, a, b, c);
        Some((q, bary, (p - q).norm()))
    }

    /// The pseudo-normal at a point of triangle `t` with barycentrics `bary`: the face normal
    /// inside the face, the edge pseudo-normal on an edge, the angle-weighted vertex normal at a
    /// corner (Bærentzen & Aanæs). Its sign against `p − q` decides inside/outside.
    fn pseudo_normal(&self, t: u32, bary: &[f64; 3]) -> Vec3 {
        let t = t as usize;
        let zero = [
            bary[0] <= FEATURE_EPS,
            bary[1] <= FEATURE_EPS,
            bary[2] <= FEATURE_EPS,
        ];
        // Only the feature the point lies on is read (most lie inside a face).
        let vertex = |k: usize| {
            self.faces
                .get(t)
                .and_then(|f| self.vertex_normals.get(f[k] as usize))
                .copied()
        };
        let edge = |k: usize| self.edge_normals.get(t).map(|e| e[k]);
        let n = match zero {
            // Two coordinates zero: a corner.
            [false, true, true] => vertex(0),
            [true, false, true] => vertex(1),
            [true, true, false] => vertex(2),
            // One zero: the opposite edge. w = 0 → ab, u = 0 → bc, v = 0 → ca.
            [false, false, true] => edge(0),
            [true, false, false] => edge(1),
            [false, true, false] => edge(2),
            _ => self.normals.get(t).copied(),
        };
        n.unwrap_or_else(Vec3::zeros)
    }

    /// Signed distance (m, negative inside) of `p` (object frame), or `None` when the mesh is
    /// not oriented or `p` is not finite.
    pub fn signed_distance(&self, p: &Vec3) -> Option<f64> {
        if !self.oriented {
            return None;
        }
        self.closest(p).map(|c| c.signed_distance())
    }

    /// Closest point for a query point in the world frame, with the mesh at `pose`
    /// (`T_world_object`). The point is moved into the object frame — the tree is never
    /// rebuilt — and the answer is returned in the world frame.
    pub fn closest_world(&self, pose: &Pose, p_world: &Vec3) -> Option<ClosestPoint> {
        let local = pose.inverse_transform_point(&(*p_world).into()).coords;
        let mut c = self.closest(&local)?;
        c.point = pose.transform_point(&c.point.into()).coords;
        Some(c)
    }

    /// Brute-force closest point over every triangle (object frame). For tests and checks only:
    /// O(triangles) per query.
    pub fn closest_brute_force(&self, p: &Vec3) -> Option<ClosestPoint> {
        let mut best: Option<ClosestPoint> = None;
        for (t, f) in self.faces.iter().enumerate() {
            let (q, bary) = closest_point_on_triangle(
                p,
                &self.vertices[f[0] as usize],
                &self.vertices[f[1] as usize],
                &self.vertices[f[2] as usize],
            );
            let d = (p - q).norm();
            if best.as_ref().is_none_or(|b| d < b.distance) {
                best = Some(ClosestPoint {
                    point: q,
                    triangle: t as u32,
                    bary,
                    distance: d,
                    inside: false,
                });
            }
        }
        best
    }
}

/// Angle-weighted vertex pseudo-normals and per-triangle edge pseudo-normals (ab, bc, ca) of a
/// closed, consistently oriented mesh.
fn pseudo_normals(
    vertices: &[Vec3],
    faces: &[[u32; 3]],
    normals: &[Vec3],
) -> (Vec<Vec3>, Vec<[Vec3; 3]>) {
    let mut vn = vec![Vec3::zeros(); vertices.len()];
    let mut edge_sum: std::collections::BTreeMap<(u32, u32), Vec3> =
        std::collections::BTreeMap::new();
    for (f, n) in faces.iter().zip(normals) {
        for k in 0..3 {
            let (i, j, l) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
            let (vi, vj, vl) = (
                vertices[i as usize],
                vertices[j as usize],
                vertices[l as usize],
            );
            let angle = (vj - vi).angle(&(vl - vi));
            vn[i as usize] += n * angle;
            *edge_sum
                .entry((i.min(j), i.max(j)))
                .or_insert_with(Vec3::zeros) += n;
        }
    }
    let en = faces
        .iter()
        .map(|f| {
            let e = |a: u32, b: u32| {
                edge_sum
                    .get(&(a.min(b), a.max(b)))
                    .copied()
                    .unwrap_or_else(Vec3::zeros)
            };
            [e(f[0], f[1]), e(f[1], f[2]), e(f[2], f[0])]
        })
        .collect();
    (vn, en)
}
