//! Closest-point and signed-distance queries against a triangle mesh through a BVH.
//!
//! The BVH is parry3d's [`TriMesh`] (f32, built once). parry finds the closest triangle; the
//! closest point and its barycentric coordinates are then recomputed on that triangle in f64,
//! so distances and gradients are exact to f64 on the chosen triangle.
//!
//! Queries are *local*: points must be in the mesh's (object) frame. Rigid objects never
//! rebuild the tree — callers move the points into the object frame with the inverse pose
//! ([`MeshSdf::closest_world`] does that for one point).

use parry3d::math::Vector as PVec;
use parry3d::query::PointQueryWithLocation;
use parry3d::shape::{TriMesh, TriMeshFlags};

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
    bvh: TriMesh,
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    normals: Vec<Vec3>,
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

impl MeshSdf {
    /// Builds the BVH over `mesh`. Inside/outside is computed when the mesh's topology allows
    /// it (closed, consistently oriented, manifold); check [`MeshSdf::is_oriented`].
    ///
    /// # Errors
    /// When parry cannot build the tree.
    pub fn new(mesh: &Mesh, name: &str) -> Result<Self, SdfError> {
        let pverts: Vec<PVec> = mesh.vertices().iter().map(to_parry).collect();
        let faces = mesh.faces().to_vec();
        let mut bvh = TriMesh::with_flags(pverts.clone(), faces.clone(), TriMeshFlags::ORIENTED)
            .map_err(|e| SdfError::Build {
                name: name.to_owned(),
                message: e.to_string(),
            })?;
        let mut oriented = bvh.pseudo_normals_if_oriented().is_some();
        if !oriented {
            // parry skips orientation silently on bad topology; fall back to a plain tree.
            bvh = TriMesh::new(pverts, faces.clone()).map_err(|e| SdfError::Build {
                name: name.to_owned(),
                message: e.to_string(),
            })?;
            oriented = false;
        }
        let vertices = mesh.vertices().to_vec();
        let normals = faces
            .iter()
            .map(|f| {
                triangle_normal(
                    &vertices[f[0] as usize],
                    &vertices[f[1] as usize],
                    &vertices[f[2] as usize],
                )
            })
            .collect();
        Ok(Self {
            bvh,
            vertices,
            faces,
            normals,
            oriented,
        })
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
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return None;
        }
        // The f32 search may misjudge by ~1e-7 m; widen its gate slightly and re-check in f64.
        let gate = if max_dist >= f64::from(f32::MAX) {
            f32::MAX
        } else {
            (max_dist + 1e-6) as f32
        };
        let (proj, (tri, _loc)) = self
            .bvh
            .project_local_point_and_get_location_with_max_dist(to_parry(p), false, gate)?;
        let f = self.faces.get(tri as usize)?;
        let a = &self.vertices[f[0] as usize];
        let b = &self.vertices[f[1] as usize];
        let c = &self.vertices[f[2] as usize];
        let (q, bary) = closest_point_on_triangle(p, a, b, c);
        let distance = (p - q).norm();
        if distance > max_dist {
            return None;
        }
        Some(ClosestPoint {
            point: q,
            triangle: tri,
            bary,
            distance,
            inside: self.oriented && proj.is_inside,
        })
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
