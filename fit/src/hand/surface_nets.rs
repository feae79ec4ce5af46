//! Surface nets: a closed, consistently oriented triangle mesh of the zero level set of a
//! signed distance function (negative inside), on a regular grid.

use std::collections::BTreeMap;

use crate::math::Vec3;

/// Meshes `{x : f(x) = 0}` over the box `[lo, hi]` (m) with cells of `cell` (m). Faces are
/// counter-clockwise seen from outside (where `f > 0`). The box must enclose the surface with
/// at least one cell of margin, so the result is closed.
pub fn surface_nets(
    f: &dyn Fn(&Vec3) -> f64,
    lo: &Vec3,
    hi: &Vec3,
    cell: f64,
) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let n = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / cell).ceil() as usize + 1);
    let at = |i: usize, j: usize, k: usize| lo + Vec3::new(i as f64, j as f64, k as f64) * cell;
    let idx = |i: usize, j: usize, k: usize| (k * n[1] + j) * n[0] + i;
    let mut values = vec![0.0; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let v = f(&at(i, j, k));
                // Never exactly zero, so every edge has a definite sign change or none.
                values[idx(i, j, k)] = if v == 0.0 { 1e-12 } else { v };
            }
        }
    }
    // One vertex per cell that straddles the surface: the mean of its edge crossings.
    let mut cell_vertex: BTreeMap<(usize, usize, usize), u32> = BTreeMap::new();
    let mut vertices = Vec::new();
    const EDGES: [([usize; 3], [usize; 3]); 12] = [
        ([0, 0, 0], [1, 0, 0]),
        ([0, 1, 0], [1, 1, 0]),
        ([0, 0, 1], [1, 0, 1]),
        ([0, 1, 1], [1, 1, 1]),
        ([0, 0, 0], [0, 1, 0]),
        ([1, 0, 0], [1, 1, 0]),
        ([0, 0, 1], [0, 1, 1]),
        ([1, 0, 1], [1, 1, 1]),
        ([0, 0, 0], [0, 0, 1]),
        ([1, 0, 0], [1, 0, 1]),
        ([0, 1, 0], [0, 1, 1]),
        ([1, 1, 0], [1, 1, 1]),
    ];
    for k in 0..n[2] - 1 {
        for j in 0..n[1] - 1 {
            for i in 0..n[0] - 1 {
                let mut sum = Vec3::zeros();
                let mut count = 0.0;
                for (a, b) in EDGES {
                    let (ia, ib) = (
                        idx(i + a[0], j + a[1], k + a[2]),
                        idx(i + b[0], j + b[1], k + b[2]),
                    );
                    let (va, vb) = (values[ia], values[ib]);
                    if (va < 0.0) != (vb < 0.0) {
                        let t = va / (va - vb);
                        let pa = at(i + a[0], j + a[1], k + a[2]);
                        let pb = at(i + b[0], j + b[1], k + b[2]);
                        sum += pa + (pb - pa) * t;
                        count += 1.0;
                    }
                }
                if count > 0.0 {
                    cell_vertex.insert((i, j, k), vertices.len() as u32);
                    vertices.push(sum / count);
                }
            }
        }
    }
    // One quad per grid edge with a sign change, joining the four cells around it.
    let mut faces = Vec::new();
    for k in 1..n[2] - 1 {
        for j in 1..n[1] - 1 {
            for i in 1..n[0] - 1 {
                let v0 = values[idx(i, j, k)];
                for axis in 0..3 {
                    let (di, dj, dk) = [(1, 0, 0), (0, 1, 0), (0, 0, 1)][axis];
                    let v1 = values[idx(i + di, j + dj, k + dk)];
                    if (v0 < 0.0) == (v1 < 0.0) {
                        continue;
                    }
                    // The four cells sharing edge (i,j,k)-(i+d): offsets in the two other axes.
                    let cells: [(usize, usize, usize); 4] = match axis {
                        0 => [(i, j - 1, k - 1), (i, j, k - 1), (i, j, k), (i, j - 1, k)],
                        1 => [(i - 1, j, k - 1), (i - 1, j, k), (i, j, k), (i, j, k - 1)],
                        _ => [(i - 1, j - 1, k), (i, j - 1, k), (i, j, k), (i - 1, j, k)],
                    };
                    let q: Vec<u32> = cells
                        .iter()
                        .filter_map(|c| cell_vertex.get(c).copied())
                        .collect();
                    if q.len() != 4 {
                        continue;
                    }
                    // Orientation: the quad's normal must point from inside (negative) to outside.
                    let flip = v0 >= 0.0;
                    let (a, b, c, d) = if flip {
                        (q[3], q[2], q[1], q[0])
                    } else {
                        (q[0], q[1], q[2], q[3])
                    };
                    faces.push([a, b, c]);
                    faces.push([a, c, d]);
                }
            }
        }
    }
    (vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;
    use crate::sdf::MeshSdf;

    #[test]
    fn sphere_is_closed_oriented_and_accurate() {
        let f = |p: &Vec3| p.norm() - 0.05;
        let (v, faces) = surface_nets(&f, &Vec3::repeat(-0.06), &Vec3::repeat(0.06), 0.004);
        let m = Mesh::new(v, faces, "nets").unwrap();
        let sdf = MeshSdf::new(&m, "nets").unwrap();
        assert!(sdf.is_oriented());
        let (nv, nf) = (m.vertices().len() as i64, m.faces().len() as i64);
        assert_eq!(nv - 3 * nf / 2 + nf, 2, "not a closed genus-0 surface");
        assert!(sdf.signed_distance(&Vec3::zeros()).unwrap() < -0.04);
        for p in m.vertices() {
            assert!((p.norm() - 0.05).abs() < 0.001);
        }
    }
}
