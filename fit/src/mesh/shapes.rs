//! Generated demo objects: closed, consistently oriented (outward CCW) meshes at the sizes of
//! YCB objects. The project generates its own defaults; no external data is needed.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::Mesh;

/// Names accepted by [`builtin`], with what each approximates.
pub const BUILTIN_OBJECTS: [(&str, &str); 3] = [
    ("box", "003_cracker_box: 0.16 x 0.21 x 0.07 m box"),
    (
        "cylinder",
        "002_master_chef_can: cylinder, 0.102 m diameter, 0.140 m tall",
    ),
    (
        "sphere",
        "sphere-ish ellipsoid, 0.072 x 0.072 x 0.066 m (an orange)",
    ),
];

/// A generated demo object by name (`box`, `cylinder`, `sphere`), ~1.5k triangles each, centred
/// on its own origin. `None` for an unknown name.
pub fn builtin(name: &str) -> Option<Mesh> {
    match name {
        "box" => Some(box_mesh(Vector3::new(0.16, 0.21, 0.07), 0.012)),
        "cylinder" => Some(cylinder_mesh(0.051, 0.140, 48, 10)),
        "sphere" => Some(ellipsoid_mesh(Vector3::new(0.036, 0.036, 0.033), 3)),
        _ => None,
    }
}

/// Welds vertices (quantised to 1e-9 m) and orients every triangle outwards from `center`.
/// Valid for star-shaped (here: convex) solids only.
struct Builder {
    index: BTreeMap<[i64; 3], u32>,
    vertices: Vec<Vector3<f64>>,
    faces: Vec<[u32; 3]>,
    center: Vector3<f64>,
}

impl Builder {
    fn new(center: Vector3<f64>) -> Self {
        Self {
            index: BTreeMap::new(),
            vertices: Vec::new(),
            faces: Vec::new(),
            center,
        }
    }

    fn vertex(&mut self, p: Vector3<f64>) -> u32 {
        let key = [
            (p.x * 1e9).round() as i64,
            (p.y * 1e9).round() as i64,
            (p.z * 1e9).round() as i64,
        ];
        let next = self.vertices.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.vertices.push(p);
            next
        })
    }

    fn tri(&mut self, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) {
        let (ia, ib, ic) = (self.vertex(a), self.vertex(b), self.vertex(c));
        if ia == ib || ib == ic || ia == ic {
            return;
        }
        let n = (b - a).cross(&(c - a));
        let out = (a + b + c) / 3.0 - self.center;
        if n.dot(&out) >= 0.0 {
            self.faces.push([ia, ib, ic]);
        } else {
            self.faces.push([ia, ic, ib]);
        }
    }

    fn quad(&mut self, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, d: Vector3<f64>) {
        self.tri(a, b, c);
        self.tri(a, c, d);
    }

    fn finish(self, name: &str) -> Mesh {
        // The generators only produce valid, non-degenerate geometry; fall back to a
        // tetrahedron rather than panic if that ever stops holding.
        Mesh::new(self.vertices, self.faces, name).unwrap_or_else(|_| tetrahedron())
    }
}

fn tetrahedron() -> Mesh {
    let v = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.1, 0.0, 0.0),
        Vector3::new(0.0, 0.1, 0.0),
        Vector3::new(0.0, 0.0, 0.1),
    ];
    let f = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    Mesh {
        vertices: v,
        faces: f,
    }
}

/// A box of the given full extents (m), each face gridded so no cell exceeds `cell` (m).
pub fn box_mesh(extents: Vector3<f64>, cell: f64) -> Mesh {
    let h = extents / 2.0;
    let mut b = Builder::new(Vector3::zeros());
    let n: [usize; 3] = [0, 1, 2].map(|k| ((extents[k] / cell).ceil() as usize).max(1));
    for axis in 0..3 {
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        for sign in [-1.0, 1.0] {
            for i in 0..n[ua] {
                for j in 0..n[va] {
                    let p = |ii: usize, jj: usize| {
                        let mut v = Vector3::zeros();
                        v[axis] = sign * h[axis];
                        v[ua] = -h[ua] + extents[ua] * ii as f64 / n[ua] as f64;
                        v[va] = -h[va] + extents[va] * jj as f64 / n[va] as f64;
                        v
                    };
                    b.quad(p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
                }
            }
        }
    }
    b.finish("builtin:box")
}

/// A closed cylinder along z, centred on the origin: radius and height in m, `segments`
/// around, `rings` along the height; the caps are fanned in concentric rings.
pub fn cylinder_mesh(radius: f64, height: f64, segments: usize, rings: usize) -> Mesh {
    let segments = segments.max(3);
    let rings = rings.max(1);
    let mut b = Builder::new(Vector3::zeros());
    let at = |k: usize, r: f64, z: f64| {
        let a = std::f64::consts::TAU * (k % segments) as f64 / segments as f64;
        Vector3::new(r * a.cos(), r * a.sin(), z)
    };
    for k in 0..segments {
        for j in 0..rings {
            let z0 = -height / 2.0 + height * j as f64 / rings as f64;
            let z1 = -height / 2.0 + height * (j + 1) as f64 / rings as f64;
            b.quad(
                at(k, radius, z0),
                at(k + 1, radius, z0),
                at(k + 1, radius, z1),
                at(k, radius, z1),
            );
        }
    }
    let cap_rings = 4;
    for z in [-height / 2.0, height / 2.0] {
        for k in 0..segments {
            for j in 0..cap_rings {
                let r0 = radius * j as f64 / cap_rings as f64;
                let r1 = radius * (j + 1) as f64 / cap_rings as f64;
                if j == 0 {
                    b.tri(Vector3::new(0.0, 0.0, z), at(k, r1, z), at(k + 1, r1, z));
                } else {
                    b.quad(
                        at(k, r0, z),
                        at(k, r1, z),
                        at(k + 1, r1, z),
                        at(k + 1, r0, z),
                    );
                }
            }
        }
    }
    b.finish("builtin:cylinder")
}

/// An ellipsoid with the given semi-axes (m): an icosphere subdivided `levels` times
/// (20·4^levels triangles) and scaled.
pub fn ellipsoid_mesh(semi_axes: Vector3<f64>, levels: u32) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let base = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .map(|p| Vector3::new(p[0], p[1], p[2]).normalize());
    let ico: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let mut tris: Vec<[Vector3<f64>; 3]> = ico
        .iter()
        .map(|f| [base[f[0]], base[f[1]], base[f[2]]])
        .collect();
    for _ in 0..levels {
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = ((a + b) / 2.0).normalize();
            let bc = ((b + c) / 2.0).normalize();
            let ca = ((c + a) / 2.0).normalize();
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        tris = next;
    }
    let mut b = Builder::new(Vector3::zeros());
    for [p, q, r] in tris {
        let s = |v: Vector3<f64>| v.component_mul(&semi_axes);
        b.tri(s(p), s(q), s(r));
    }
    b.finish("builtin:sphere")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sdf::MeshSdf;

    #[test]
    fn builtins_are_closed_oriented_and_sized() {
        for (name, _) in BUILTIN_OBJECTS {
            let m = builtin(name).unwrap();
            let sdf = MeshSdf::new(&m, name).unwrap();
            assert!(sdf.is_oriented(), "{name} not oriented");
            assert!(m.faces().len() > 1000, "{name}: {} tris", m.faces().len());
            // The centre is inside, a far point outside.
            assert!(
                sdf.signed_distance(&Vector3::zeros()).unwrap() < 0.0,
                "{name}"
            );
            assert!(sdf.signed_distance(&Vector3::new(0.5, 0.0, 0.0)).unwrap() > 0.0);
            // Euler characteristic of a closed genus-0 surface: V - E + F = 2, E = 3F/2.
            let (v, f) = (m.vertices().len() as i64, m.faces().len() as i64);
            assert_eq!(v - 3 * f / 2 + f, 2, "{name} not a closed surface");
        }
        let (lo, hi) = builtin("box").unwrap().bounds();
        assert!(((hi - lo) - Vector3::new(0.16, 0.21, 0.07)).norm() < 1e-12);
    }
}
