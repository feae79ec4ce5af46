//! Triangle meshes: the validated in-memory form, loaders (OBJ, PLY) and generated demo shapes.
//!
//! All vertex coordinates are in **metres** in the mesh's own (object) frame.
//! Faces are counter-clockwise seen from outside, so normals point outwards on closed meshes.

mod io;
pub mod shapes;

pub use io::{
    load_mesh, load_mesh_from_bytes, load_mesh_points, load_mesh_repaired, write_obj, MeshFormat,
    MeshUnits, MAX_MESH_FILE_BYTES,
};

use nalgebra::Vector3;

/// Smallest triangle area (m²) that is not considered degenerate: 1e-14 m² is a triangle of
/// about 0.1 µm on a side, far below any scanner's resolution.
pub const MIN_TRIANGLE_AREA_M2: f64 = 1e-14;

/// Errors from loading or validating a mesh. Every variant names the file (or the source label
/// given by the caller) and, where there is one, the element.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("{source_name}: cannot read mesh file: {error}")]
    Io {
        /// File path or source label.
        source_name: String,
        /// Underlying IO error.
        #[source]
        error: std::io::Error,
    },
    /// The file could not be parsed in its format.
    #[error("{source_name}: cannot parse mesh: {message}")]
    Parse {
        /// File path or source label.
        source_name: String,
        /// What the parser said.
        message: String,
    },
    /// The file extension or contents name no supported format.
    #[error("{source_name}: unsupported mesh format (expected .obj or .ply)")]
    UnsupportedFormat {
        /// File path or source label.
        source_name: String,
    },
    /// The mesh has no vertices or no faces.
    #[error("{source_name}: mesh is empty ({vertices} vertices, {faces} faces)")]
    Empty {
        /// File path or source label.
        source_name: String,
        /// Vertex count found.
        vertices: usize,
        /// Face count found.
        faces: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{source_name}: vertex {index} is not finite ({x}, {y}, {z})")]
    NonFiniteVertex {
        /// File path or source label.
        source_name: String,
        /// Zero-based vertex index.
        index: usize,
        /// Coordinates as read.
        x: f64,
        /// Coordinates as read.
        y: f64,
        /// Coordinates as read.
        z: f64,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{source_name}: face {face} refers to vertex {vertex}, but the mesh has {vertex_count} vertices")]
    FaceIndexOutOfRange {
        /// File path or source label.
        source_name: String,
        /// Zero-based face index.
        face: usize,
        /// The offending (zero-based) vertex index.
        vertex: u64,
        /// Number of vertices in the mesh.
        vertex_count: usize,
    },
    /// A face has (near) zero area or repeats a vertex.
    #[error("{source_name}: face {face} is degenerate (vertices {a}, {b}, {c}; area {area:e} m²)")]
    DegenerateFace {
        /// File path or source label.
        source_name: String,
        /// Zero-based face index.
        face: usize,
        /// Vertex indices of the face.
        a: u32,
        /// Vertex indices of the face.
        b: u32,
        /// Vertex indices of the face.
        c: u32,
        /// Area in m².
        area: f64,
    },
    /// A face is not a triangle and could not be triangulated.
    #[error("{source_name}: face {face} has {count} vertices; only polygons with ≥ 3 are allowed")]
    BadPolygon {
        /// File path or source label.
        source_name: String,
        /// Zero-based face index.
        face: usize,
        /// Number of vertex indices in the face.
        count: usize,
    },
}

/// What [`Mesh::new_repaired`] changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RepairReport {
    /// Vertices merged into an earlier vertex with bit-identical coordinates.
    pub welded_vertices: usize,
    /// Faces dropped because welding made them repeat a vertex (they had zero area).
    pub dropped_faces: usize,
}

/// A validated triangle mesh. Vertices in metres, object frame; faces index `vertices`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    vertices: Vec<Vector3<f64>>,
    faces: Vec<[u32; 3]>,
}

impl Mesh {
    /// Validates and builds a mesh. `source_name` (a path or a label such as `builtin:box`) is
    /// used in error messages.
    ///
    /// # Errors
    /// Empty meshes, non-finite vertices, out-of-range indices and degenerate faces.
    pub fn new(
        vertices: Vec<Vector3<f64>>,
        faces: Vec<[u32; 3]>,
        source_name: &str,
    ) -> Result<Self, MeshError> {
        if vertices.is_empty() || faces.is_empty() {
            return Err(MeshError::Empty {
                source_name: source_name.to_owned(),
                vertices: vertices.len(),
                faces: faces.len(),
            });
        }
        for (index, v) in vertices.iter().enumerate() {
            if !(v.x.is_finite() && v.y.is_finite() && v.z.is_finite()) {
                return Err(MeshError::NonFiniteVertex {
                    source_name: source_name.to_owned(),
                    index,
                    x: v.x,
                    y: v.y,
                    z: v.z,
                });
            }
        }
        for (face, f) in faces.iter().enumerate() {
            for &vi in f {
                if vi as usize >= vertices.len() {
                    return Err(MeshError::FaceIndexOutOfRange {
                        source_name: source_name.to_owned(),
                        face,
                        vertex: u64::from(vi),
                        vertex_count: vertices.len(),
                    });
                }
            }
            let [a, b, c] = *f;
            let area = triangle_area(
                &vertices[a as usize],
                &vertices[b as usize],
                &vertices[c as usize],
            );
            if a == b || b == c || a == c || area < MIN_TRIANGLE_AREA_M2 {
                return Err(MeshError::DegenerateFace {
                    source_name: source_name.to_owned(),
                    face,
                    a,
                    b,
                    c,
                    area,
                });
            }
        }
        Ok(Self { vertices, faces })
    }

    /// Like [`Mesh::new`], but first merges vertices with bit-identical coordinates and drops
    /// the faces that then repeat a vertex. Scanned meshes (7 of the 20 YCB scans) carry such
    /// duplicated vertices and the zero-area faces between them; removing them does not change
    /// the surface. Everything else (NaN, out-of-range indices, faces of tiny but non-zero
    /// area) is still an error.
    ///
    /// # Errors
    /// As [`Mesh::new`], after the repair.
    pub fn new_repaired(
        vertices: Vec<Vector3<f64>>,
        faces: Vec<[u32; 3]>,
        source_name: &str,
    ) -> Result<(Self, RepairReport), MeshError> {
        let mut first: std::collections::BTreeMap<[u64; 3], u32> =
            std::collections::BTreeMap::new();
        let mut remap = Vec::with_capacity(vertices.len());
        let mut kept: Vec<Vector3<f64>> = Vec::with_capacity(vertices.len());
        for v in &vertices {
            let key = [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
            let next = kept.len() as u32;
            let id = *first.entry(key).or_insert_with(|| {
                kept.push(*v);
                next
            });
            remap.push(id);
        }
        let mut report = RepairReport {
            welded_vertices: vertices.len() - kept.len(),
            dropped_faces: 0,
        };
        let mut out_faces = Vec::with_capacity(faces.len());
        for (face, f) in faces.iter().enumerate() {
            let mut g = [0u32; 3];
            for k in 0..3 {
                g[k] = *remap
                    .get(f[k] as usize)
                    .ok_or_else(|| MeshError::FaceIndexOutOfRange {
                        source_name: source_name.to_owned(),
                        face,
                        vertex: u64::from(f[k]),
                        vertex_count: vertices.len(),
                    })?;
            }
            if g[0] == g[1] || g[1] == g[2] || g[0] == g[2] {
                report.dropped_faces += 1;
            } else {
                out_faces.push(g);
            }
        }
        Ok((Self::new(kept, out_faces, source_name)?, report))
    }

    /// Vertices in metres, object frame.
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// Triangles as vertex index triples, counter-clockwise seen from outside.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The three corners of face `i` (metres, object frame), or `None` if out of range.
    pub fn triangle(&self, i: usize) -> Option<[Vector3<f64>; 3]> {
        let f = self.faces.get(i)?;
        Some([
            self.vertices[f[0] as usize],
            self.vertices[f[1] as usize],
            self.vertices[f[2] as usize],
        ])
    }

    /// Axis-aligned bounds (min, max) of the vertices, metres.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        (lo, hi)
    }

    /// Largest distance between two vertices (m), the "diameter" used by BOP metrics. O(n²) for
    /// n ≤ 4096 vertices, otherwise an upper bound from the bounding-box diagonal.
    pub fn diameter(&self) -> f64 {
        if self.vertices.len() <= 4096 {
            let mut best = 0.0_f64;
            for (i, a) in self.vertices.iter().enumerate() {
                for b in &self.vertices[i + 1..] {
                    best = best.max((a - b).norm_squared());
                }
            }
            best.sqrt()
        } else {
            let (lo, hi) = self.bounds();
            (hi - lo).norm()
        }
    }

    /// Total surface area (m²).
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                triangle_area(
                    &self.vertices[f[0] as usize],
                    &self.vertices[f[1] as usize],
                    &self.vertices[f[2] as usize],
                )
            })
            .sum()
    }

    /// Returns a copy with every vertex scaled by `s` (for unit conversion, e.g. mm → m).
    ///
    /// # Errors
    /// Scaling can make faces degenerate or vertices non-finite; that is re-validated.
    pub fn scaled(&self, s: f64, source_name: &str) -> Result<Self, MeshError> {
        Self::new(
            self.vertices.iter().map(|v| v * s).collect(),
            self.faces.clone(),
            source_name,
        )
    }
}

/// Area of triangle (a, b, c) in m².
pub fn triangle_area(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    0.5 * (b - a).cross(&(c - a)).norm()
}
