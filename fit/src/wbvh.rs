//! A 4-wide bounding-volume hierarchy for exact closest-triangle queries (object frame, m).
//!
//! - **Build:** a binned surface-area-heuristic (SAH) binary tree over the triangles' centroids
//!   (16 bins on each axis, leaves of at most 4 triangles), collapsed into 4-wide nodes by
//!   repeatedly opening the child of largest surface area. Nodes are stored parents first.
//! - **Layout:** each node holds its 4 children's boxes as structure-of-arrays f32 lanes
//!   (`lo[x|y|z][lane]`, `hi[..][lane]`); each leaf is one *pack* of 4 triangles, also SoA:
//!   vertex `a`, edges `b − a` and `c − a`, and the reciprocals the point–triangle test needs.
//!   A leaf with fewer than 4 triangles repeats its first one in the spare lanes, so every lane
//!   is a real triangle and the test needs no mask.
//! - **Query:** depth first with an explicit stack. A node's 4 boxes are tested together, the
//!   children that can still beat the best squared distance so far are pushed farthest first,
//!   so the nearest is opened next and the bound shrinks as early as it can. A leaf tests its 4
//!   triangles together, branch-free: the projection onto the plane when it falls inside the
//!   triangle, else the nearest of the three clamped edge projections. The lane loops are
//!   plain fixed-size array loops that LLVM turns into SSE on x86-64's baseline (no
//!   `target-cpu` needed, no `unsafe`).
//! - **Refit:** when the vertices move (the skinned hand), the packs are rewritten from the new
//!   vertices and every box is recomputed bottom-up (children are stored after their parent,
//!   so one reverse pass does it). The topology is kept; the answers stay exact, only the
//!   pruning gets weaker as the mesh deforms away from the pose it was built in.
//!
//! The tree answers in f32; [`crate::sdf::MeshSdf`] re-derives the winning triangle's closest
//! point in f64 and widens the f32 bound slightly so the f32 search never misses the triangle
//! the f64 distance prefers.

use wide::f32x4;

use crate::math::Vec3;

const W: usize = 4;
type F4 = f32x4;
const INF4: F4 = f32x4::splat(f32::INFINITY);
const NEG_INF4: F4 = f32x4::splat(f32::NEG_INFINITY);
const ZERO4: F4 = f32x4::ZERO;

/// Child reference: node index, or `LEAF | pack index`, or [`EMPTY`].
const LEAF: u32 = 1 << 31;
const EMPTY: u32 = u32::MAX;
/// Binary depth after which the build falls back to median splits (bounds the query stack).
const SAH_DEPTH: usize = 40;
/// Query stack entries: 3 per wide level plus slack; the build bounds the depth well below.
const STACK: usize = 256;

thread_local! {
    /// Each thread's traversal stack, reused by every query (an array on the call stack
    /// would be zeroed on every query).
    static STACK_BUF: std::cell::RefCell<Vec<(u32, f32)>> =
        std::cell::RefCell::new(vec![(0, 0.0); STACK]);
}
const BINS: usize = 16;

#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
struct Node {
    lo: [F4; 3],
    hi: [F4; 3],
    child: [u32; W],
}

impl Node {
    const fn empty() -> Self {
        Self {
            lo: [INF4; 3],
            hi: [NEG_INF4; 3],
            child: [EMPTY; W],
        }
    }
}

#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
struct Pack {
    a: [F4; 3],
    ab: [F4; 3],
    ac: [F4; 3],
    /// 1 / (|ab|²|ac|² − (ab·ac)²); NaN for a degenerate triangle (never "inside").
    inv_denom: F4,
    /// 1 / |ab|², 1 / |ac|², 1 / |bc|² (0 for a zero-length edge: its vertex is tested).
    inv_ab: F4,
    inv_ac: F4,
    inv_bc: F4,
    tri: [u32; W],
}

impl Pack {
    /// The pack of triangles `tri` (lane by lane) of (`faces`, `vertices`); every lane is
    /// computed at once. A face or vertex index out of range gives a NaN lane (never nearest).
    fn of(tri: [u32; W], faces: &[[u32; 3]], vertices: &[Vec3]) -> Self {
        let mut c = [[[0f32; W]; 3]; 3]; // corner, axis, lane
        for (lane, &t) in tri.iter().enumerate() {
            for k in 0..3 {
                let v = faces
                    .get(t as usize)
                    .and_then(|f| vertices.get(f[k] as usize))
                    .map_or([f32::NAN; 3], f32v);
                for ax in 0..3 {
                    c[k][ax][lane] = v[ax];
                }
            }
        }
        let a = c[0].map(F4::from);
        let b = c[1].map(F4::from);
        let cc = c[2].map(F4::from);
        let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let ac = [cc[0] - a[0], cc[1] - a[1], cc[2] - a[2]];
        let bc = [ac[0] - ab[0], ac[1] - ab[1], ac[2] - ab[2]];
        let dot = |u: &[F4; 3], v: &[F4; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let (d00, d01, d11, dbc) = (dot(&ab, &ab), dot(&ab, &ac), dot(&ac, &ac), dot(&bc, &bc));
        let denom = d00 * d11 - d01 * d01;
        let one = f32x4::ONE;
        // 1/x where x > 0, else 0 (a zero-length edge: its vertex is tested).
        let inv = |x: F4| x.simd_gt(ZERO4).bitselect(one / x, ZERO4);
        // A triangle this thin is tested on its edges only (NaN: never "inside").
        let proper = denom.simd_gt(F4::splat(1e-12) * d00 * d11) & denom.simd_gt(ZERO4);
        Self {
            a,
            ab,
            ac,
            inv_denom: proper.bitselect(one / denom, F4::splat(f32::NAN)),
            inv_ab: inv(d00),
            inv_ac: inv(d11),
            inv_bc: inv(dbc),
            tri,
        }
    }

    /// Squared distances from `p` to the pack's 4 triangles.
    #[inline(always)]
    fn dist2(&self, p: [f32; 3]) -> F4 {
        let dot = |u: &[F4; 3], v: &[F4; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let one = f32x4::ONE;
        let (ab, ac) = (&self.ab, &self.ac);
        let ap = [
            F4::splat(p[0]) - self.a[0],
            F4::splat(p[1]) - self.a[1],
            F4::splat(p[2]) - self.a[2],
        ];
        let d20 = dot(&ap, ab);
        let d21 = dot(&ap, ac);
        let d00 = dot(ab, ab);
        let d11 = dot(ac, ac);
        let d01 = dot(ab, ac);
        // Plane projection: barycentrics (v on ab, w on ac); NaN (never inside) when degenerate.
        let v = (d11 * d20 - d01 * d21) * self.inv_denom;
        let w = (d00 * d21 - d01 * d20) * self.inv_denom;
        let inside = v.simd_ge(ZERO4) & w.simd_ge(ZERO4) & (v + w).simd_le(one);
        let rp = [
            ap[0] - v * ab[0] - w * ac[0],
            ap[1] - v * ab[1] - w * ac[1],
            ap[2] - v * ab[2] - w * ac[2],
        ];
        let dp = dot(&rp, &rp);
        let clamp01 = |t: F4| t.fast_max(ZERO4).fast_min(one);
        // Edge ab.
        let t = clamp01(d20 * self.inv_ab);
        let r = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
        let e_ab = dot(&r, &r);
        // Edge ac.
        let t = clamp01(d21 * self.inv_ac);
        let r = [ap[0] - t * ac[0], ap[1] - t * ac[1], ap[2] - t * ac[2]];
        let e_ac = dot(&r, &r);
        // Edge bc, from b.
        let bp = [ap[0] - ab[0], ap[1] - ab[1], ap[2] - ab[2]];
        let bc = [ac[0] - ab[0], ac[1] - ab[1], ac[2] - ab[2]];
        let t = clamp01(dot(&bp, &bc) * self.inv_bc);
        let r = [bp[0] - t * bc[0], bp[1] - t * bc[1], bp[2] - t * bc[2]];
        let e_bc = dot(&r, &r);
        let edge = e_ab.fast_min(e_ac).fast_min(e_bc);
        inside.bitselect(dp.fast_min(edge), edge)
    }

    /// Bounds of the pack's triangles as the leaf test sees them (a, a + ab, a + ac).
    fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for k in 0..3 {
            let (a, b, c) = (self.a[k], self.a[k] + self.ab[k], self.a[k] + self.ac[k]);
            let l = a.fast_min(b).fast_min(c).to_array();
            let h = a.fast_max(b).fast_max(c).to_array();
            lo[k] = l[0].min(l[1]).min(l[2].min(l[3]));
            hi[k] = h[0].max(h[1]).max(h[2].max(h[3]));
        }
        (lo, hi)
    }
}

/// Squared distances from `p` to a node's 4 child boxes (∞ for empty lanes).
#[inline(always)]
fn box_dist2(n: &Node, p: [f32; 3]) -> F4 {
    let mut out = ZERO4;
    for k in 0..3 {
        let pk = F4::splat(p[k]);
        let d = (n.lo[k] - pk).fast_max(pk - n.hi[k]).fast_max(ZERO4);
        out += d * d;
    }
    out
}

/// A 4-wide BVH over a triangle mesh (see the module docs). Triangle indices in answers are
/// the mesh's face indices.
#[derive(Debug, Clone, Default)]
pub struct WideBvh {
    nodes: Vec<Node>,
    packs: Vec<Pack>,
    /// Absolute padding of every box (m), covering f32 rounding of the leaf geometry.
    pad: f32,
}

struct Prim {
    lo: [f32; 3],
    hi: [f32; 3],
    c: [f32; 3],
}

enum BKind {
    Leaf { start: usize, count: usize },
    Inner { left: usize, right: usize },
}

struct BNode {
    area: f32,
    kind: BKind,
}

fn area(lo: &[f32; 3], hi: &[f32; 3]) -> f32 {
    let d = [
        (hi[0] - lo[0]).max(0.0),
        (hi[1] - lo[1]).max(0.0),
        (hi[2] - lo[2]).max(0.0),
    ];
    d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
}

fn grow(lo: &mut [f32; 3], hi: &mut [f32; 3], plo: &[f32; 3], phi: &[f32; 3]) {
    for k in 0..3 {
        lo[k] = lo[k].min(plo[k]);
        hi[k] = hi[k].max(phi[k]);
    }
}

fn f32v(v: &Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl WideBvh {
    /// Builds the tree over `faces` of `vertices` (m). Faces with an out-of-range index are
    /// left out of the tree (the mesh loaders reject them before this).
    pub fn build(vertices: &[Vec3], faces: &[[u32; 3]]) -> Self {
        let corner = |f: &[u32; 3], k: usize| vertices.get(f[k] as usize).map(f32v);
        let mut prims = Vec::with_capacity(faces.len());
        let mut ids = Vec::with_capacity(faces.len());
        let mut scale = 0f32;
        for (t, f) in faces.iter().enumerate() {
            let (Some(a), Some(b), Some(c)) = (corner(f, 0), corner(f, 1), corner(f, 2)) else {
                continue;
            };
            let mut lo = a;
            let mut hi = a;
            grow(&mut lo, &mut hi, &b, &b);
            grow(&mut lo, &mut hi, &c, &c);
            for k in 0..3 {
                let m = lo[k].abs().max(hi[k].abs());
                if m.is_finite() {
                    scale = scale.max(m);
                }
            }
            let c = [
                0.5 * (lo[0] + hi[0]),
                0.5 * (lo[1] + hi[1]),
                0.5 * (lo[2] + hi[2]),
            ];
            prims.push(Prim { lo, hi, c });
            ids.push(t as u32);
        }
        let mut me = Self {
            nodes: Vec::new(),
            packs: Vec::new(),
            pad: 8.0 * f32::EPSILON * scale + 1e-9,
        };
        if prims.is_empty() {
            return me;
        }
        let mut order: Vec<usize> = (0..prims.len()).collect();
        let mut bnodes = Vec::with_capacity(2 * prims.len() / 3 + 1);
        let root = build_binary(&prims, &mut order, 0, 0, &mut bnodes);
        // Collapse into wide nodes; the root is always a node, even over a single leaf.
        let ordered: Vec<u32> = order.iter().map(|&i| ids[i]).collect();
        me.nodes.push(Node::empty());
        let mut kids = [root, 0, 0, 0];
        let mut n = 1;
        if let BKind::Inner { .. } = bnodes[root].kind {
            n = open_children(&bnodes, root, &mut kids);
        }
        for (lane, &k) in kids.iter().take(n).enumerate() {
            let r = me.collapse(&bnodes, k, &ordered, faces, vertices);
            me.nodes[0].child[lane] = r;
        }
        me.refit_bounds();
        me
    }

    fn collapse(
        &mut self,
        b: &[BNode],
        bi: usize,
        ordered: &[u32],
        faces: &[[u32; 3]],
        vertices: &[Vec3],
    ) -> u32 {
        match b[bi].kind {
            BKind::Leaf { start, count } => {
                let tris = &ordered[start..start + count];
                let lanes = [0, 1, 2, 3].map(|lane| tris[lane.min(count - 1)]);
                self.packs.push(Pack::of(lanes, faces, vertices));
                LEAF | (self.packs.len() as u32 - 1)
            }
            BKind::Inner { .. } => {
                let mut kids = [0usize; W];
                let n = open_children(b, bi, &mut kids);
                let me = self.nodes.len();
                self.nodes.push(Node::empty());
                for (lane, &k) in kids.iter().take(n).enumerate() {
                    let r = self.collapse(b, k, ordered, faces, vertices);
                    self.nodes[me].child[lane] = r;
                }
                me as u32
            }
        }
    }

    /// Recomputes every box bottom-up from the packs (children are stored after parents).
    fn refit_bounds(&mut self) {
        let pad = self.pad;
        for ni in (0..self.nodes.len()).rev() {
            let mut node = self.nodes[ni];
            let mut nlo = [[f32::INFINITY; W]; 3];
            let mut nhi = [[f32::NEG_INFINITY; W]; 3];
            for lane in 0..W {
                let c = node.child[lane];
                let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
                if c == EMPTY {
                } else if c & LEAF != 0 {
                    if let Some(p) = self.packs.get((c & !LEAF) as usize) {
                        (lo, hi) = p.bounds();
                    }
                } else if let Some(ch) = self.nodes.get(c as usize) {
                    // Empty lanes hold (+∞, −∞) and do not widen the union.
                    for k in 0..3 {
                        let l = ch.lo[k].to_array();
                        let h = ch.hi[k].to_array();
                        lo[k] = l[0].min(l[1]).min(l[2].min(l[3]));
                        hi[k] = h[0].max(h[1]).max(h[2].max(h[3]));
                    }
                }
                for k in 0..3 {
                    // Leaf boxes are padded once; inner boxes inherit the padding.
                    let p = if c & LEAF != 0 && c != EMPTY {
                        pad
                    } else {
                        0.0
                    };
                    nlo[k][lane] = lo[k] - p;
                    nhi[k][lane] = hi[k] + p;
                }
            }
            node.lo = nlo.map(F4::from);
            node.hi = nhi.map(F4::from);
            self.nodes[ni] = node;
        }
    }

    /// Refits the tree to moved vertices (same faces as at build): rewrites the packs and
    /// recomputes every box bottom-up. No rebuild.
    pub fn refit(&mut self, vertices: &[Vec3], faces: &[[u32; 3]]) {
        let mut scale = 0f32;
        for v in vertices {
            let m = v.x.abs().max(v.y.abs()).max(v.z.abs()) as f32;
            if m.is_finite() {
                scale = scale.max(m);
            }
        }
        self.pad = 8.0 * f32::EPSILON * scale + 1e-9;
        for p in &mut self.packs {
            *p = Pack::of(p.tri, faces, vertices);
        }
        self.refit_bounds();
    }

    /// The triangle nearest to `p` (object frame, m, f32) whose squared distance is below
    /// `max_d2` (m²), with that squared distance; `None` when there is none.
    #[inline]
    pub fn nearest(&self, p: [f32; 3], max_d2: f32) -> Option<(u32, f32)> {
        if self.nodes.is_empty() {
            return None;
        }
        STACK_BUF
            .try_with(|s| match s.try_borrow_mut() {
                Ok(mut s) if s.len() >= STACK => self.nearest_in(p, max_d2, &mut s),
                _ => self.nearest_in(p, max_d2, &mut vec![(0, 0.0); STACK]),
            })
            .unwrap_or_else(|_| self.nearest_in(p, max_d2, &mut vec![(0, 0.0); STACK]))
    }

    #[inline(never)]
    fn nearest_in(&self, p: [f32; 3], max_d2: f32, stack: &mut [(u32, f32)]) -> Option<(u32, f32)> {
        let mut best = max_d2.min(f32::MAX);
        let mut best_tri = None;
        stack[0] = (0, 0.0);
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let (r, d) = stack[sp];
            if d >= best {
                continue;
            }
            if r & LEAF != 0 {
                let Some(pack) = self.packs.get((r & !LEAF) as usize) else {
                    continue;
                };
                let ds = pack.dist2(p);
                let a = ds.to_array();
                let mn = |x: f32, y: f32| if y < x { y } else { x };
                let m = mn(mn(a[0], a[1]), mn(a[2], a[3]));
                if m < best {
                    best = m;
                    let lane = ds.simd_eq(F4::splat(m)).to_bitmask().trailing_zeros() as usize;
                    best_tri = pack.tri.get(lane).copied();
                }
                continue;
            }
            let Some(node) = self.nodes.get(r as usize) else {
                continue;
            };
            let ds = box_dist2(node, p);
            let mask = ds.simd_lt(F4::splat(best)).to_bitmask();
            if mask == 0 {
                continue;
            }
            if sp + W > stack.len() {
                // Unreachable with the build's depth bound; stay exact by skipping nothing.
                return self.nearest_brute(p, max_d2);
            }
            let a = ds.to_array();
            if mask.count_ones() == 1 {
                let i = mask.trailing_zeros() as usize;
                stack[sp] = (node.child[i], a[i]);
                sp += 1;
                continue;
            }
            // Sort the lanes by distance without branches: a non-negative f32's bits order as
            // the float does; the low 2 bits carry the lane (the distance kept is rounded down
            // by at most 3 ulp, which only makes the pruning test more conservative).
            let key = |i: usize| {
                if mask & (1 << i) != 0 {
                    (a[i].to_bits() & !3) | i as u32
                } else {
                    u32::MAX
                }
            };
            let mut k = [key(0), key(1), key(2), key(3)];
            let mut cx = |i: usize, j: usize| {
                let (x, y) = (k[i], k[j]);
                k[i] = x.min(y);
                k[j] = x.max(y);
            };
            cx(0, 1);
            cx(2, 3);
            cx(0, 2);
            cx(1, 3);
            cx(1, 2);
            // Farthest first, so the nearest is popped next.
            for j in (0..mask.count_ones() as usize).rev() {
                let lane = (k[j] & 3) as usize;
                stack[sp] = (node.child[lane], f32::from_bits(k[j] & !3));
                sp += 1;
            }
        }
        best_tri.map(|t| (t, best))
    }

    /// Every leaf tested, no pruning: the fallback if the stack would overflow.
    fn nearest_brute(&self, p: [f32; 3], max_d2: f32) -> Option<(u32, f32)> {
        let mut best = max_d2.min(f32::MAX);
        let mut tri = None;
        for pack in &self.packs {
            let ds = pack.dist2(p).to_array();
            for i in 0..W {
                if ds[i] < best {
                    best = ds[i];
                    tri = Some(pack.tri[i]);
                }
            }
        }
        tri.map(|t| (t, best))
    }

    /// Number of wide nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Number of leaf packs (of up to 4 triangles each).
    pub fn leaf_count(&self) -> usize {
        self.packs.len()
    }
}

/// Up to 4 binary descendants of inner node `bi`: its two children, then repeatedly the inner
/// one of largest area replaced by its own two children.
fn open_children(b: &[BNode], bi: usize, kids: &mut [usize; W]) -> usize {
    let BKind::Inner { left, right } = b[bi].kind else {
        kids[0] = bi;
        return 1;
    };
    kids[0] = left;
    kids[1] = right;
    let mut n = 2;
    while n < W {
        let mut pick = None;
        let mut best = f32::NEG_INFINITY;
        for (j, &k) in kids.iter().take(n).enumerate() {
            if matches!(b[k].kind, BKind::Inner { .. }) && b[k].area > best {
                best = b[k].area;
                pick = Some(j);
            }
        }
        let Some(j) = pick else { break };
        let BKind::Inner { left, right } = b[kids[j]].kind else {
            break;
        };
        kids[j] = left;
        kids[n] = right;
        n += 1;
    }
    n
}

/// Builds the binary SAH tree over `order[start..]` (all of `order` in this call's range) and
/// returns its node index.
fn build_binary(
    prims: &[Prim],
    order: &mut [usize],
    start: usize,
    depth: usize,
    out: &mut Vec<BNode>,
) -> usize {
    let count = order.len();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let (mut clo, mut chi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for &i in order.iter() {
        grow(&mut lo, &mut hi, &prims[i].lo, &prims[i].hi);
        grow(&mut clo, &mut chi, &prims[i].c, &prims[i].c);
    }
    let me = out.len();
    out.push(BNode {
        area: area(&lo, &hi),
        kind: BKind::Leaf { start, count },
    });
    if count <= W {
        return me;
    }
    let mid = sah_split(prims, order, &clo, &chi, depth).unwrap_or_else(|| {
        // Median on the widest centroid axis.
        let ax = (0..3)
            .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
            .unwrap_or(0);
        let m = count / 2;
        order.select_nth_unstable_by(m, |&a, &b| prims[a].c[ax].total_cmp(&prims[b].c[ax]));
        m
    });
    let (l, r) = order.split_at_mut(mid);
    let left = build_binary(prims, l, start, depth + 1, out);
    let right = build_binary(prims, r, start + mid, depth + 1, out);
    out[me].kind = BKind::Inner { left, right };
    me
}

/// Partitions `order` at the binned-SAH split and returns the left count, or `None` when no
/// split separates the centroids (or the depth bound is reached).
fn sah_split(
    prims: &[Prim],
    order: &mut [usize],
    clo: &[f32; 3],
    chi: &[f32; 3],
    depth: usize,
) -> Option<usize> {
    if depth >= SAH_DEPTH {
        return None;
    }
    let mut best: Option<(f32, usize, usize)> = None; // cost, axis, split bin
    for ax in 0..3 {
        let ext = chi[ax] - clo[ax];
        if ext.is_nan() || ext <= 0.0 || !ext.is_finite() {
            continue;
        }
        let scale = BINS as f32 / ext;
        let bin = |c: f32| (((c - clo[ax]) * scale) as usize).min(BINS - 1);
        let mut cnt = [0usize; BINS];
        let mut blo = [[f32::INFINITY; 3]; BINS];
        let mut bhi = [[f32::NEG_INFINITY; 3]; BINS];
        for &i in order.iter() {
            let b = bin(prims[i].c[ax]);
            cnt[b] += 1;
            grow(&mut blo[b], &mut bhi[b], &prims[i].lo, &prims[i].hi);
        }
        // Right-to-left sweep of areas and counts.
        let mut right_area = [0f32; BINS];
        let mut right_cnt = [0usize; BINS];
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        let mut c = 0;
        for b in (1..BINS).rev() {
            grow(&mut lo, &mut hi, &blo[b], &bhi[b]);
            c += cnt[b];
            right_area[b] = area(&lo, &hi);
            right_cnt[b] = c;
        }
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        let mut c = 0;
        for b in 0..BINS - 1 {
            grow(&mut lo, &mut hi, &blo[b], &bhi[b]);
            c += cnt[b];
            if c == 0 || right_cnt[b + 1] == 0 {
                continue;
            }
            let cost = area(&lo, &hi) * c as f32 + right_area[b + 1] * right_cnt[b + 1] as f32;
            if best.is_none_or(|x| cost < x.0) {
                best = Some((cost, ax, b + 1));
            }
        }
    }
    let (_, ax, split) = best?;
    let ext = chi[ax] - clo[ax];
    let scale = BINS as f32 / ext;
    let bin = |c: f32| (((c - clo[ax]) * scale) as usize).min(BINS - 1);
    // In-place partition: bins below `split` to the left.
    let mut i = 0;
    let mut j = order.len();
    while i < j {
        if bin(prims[order[i]].c[ax]) < split {
            i += 1;
        } else {
            j -= 1;
            order.swap(i, j);
        }
    }
    (i > 0 && i < order.len()).then_some(i)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn brute(v: &[Vec3], f: &[[u32; 3]], p: &Vec3) -> (u32, f64) {
        let mut best = (0, f64::INFINITY);
        for (t, x) in f.iter().enumerate() {
            let (q, _) = crate::geometry::closest_point_on_triangle(
                p,
                &v[x[0] as usize],
                &v[x[1] as usize],
                &v[x[2] as usize],
            );
            let d = (p - q).norm();
            if d < best.1 {
                best = (t as u32, d);
            }
        }
        best
    }

    #[test]
    fn finds_the_nearest_triangle_of_a_soup_and_after_refit() {
        let mut rng = crate::rng::Rng::new(7);
        let mut v = Vec::new();
        let mut f = Vec::new();
        for t in 0..300u32 {
            let c = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
            for _ in 0..3 {
                v.push(c + 0.05 * Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()));
            }
            f.push([3 * t, 3 * t + 1, 3 * t + 2]);
        }
        let mut bvh = WideBvh::build(&v, &f);
        assert!(bvh.node_count() > 1 && bvh.leaf_count() >= 75);
        for round in 0..2 {
            for _ in 0..500 {
                let p = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 1.2;
                let p32 = [p.x as f32, p.y as f32, p.z as f32];
                let (t, d2) = bvh.nearest(p32, f32::MAX).unwrap();
                let (_, bd) = brute(&v, &f, &p);
                assert!(((d2 as f64).sqrt() - bd).abs() < 1e-5, "round {round}");
                let x = f[t as usize];
                let (q, _) = crate::geometry::closest_point_on_triangle(
                    &p,
                    &v[x[0] as usize],
                    &v[x[1] as usize],
                    &v[x[2] as usize],
                );
                assert!(((p - q).norm() - bd).abs() < 1e-5);
            }
            // Move every vertex and refit.
            for x in &mut v {
                *x += 0.1 * Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
            }
            bvh.refit(&v, &f);
        }
        assert!(WideBvh::build(&[], &[])
            .nearest([0.0; 3], f32::MAX)
            .is_none());
    }
}
