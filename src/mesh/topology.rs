//! Topology of a triangle mesh: edges, one-rings, vertex-to-face lists,
//! boundary loops, connected components.
//!
//! Everything is built once in O(#F + #V) (counting sorts into CSR arrays,
//! plus small per-vertex sorts) with no per-vertex allocation, so it stays fast
//! on meshes of a few hundred thousand vertices.
//!
//! Degenerate faces (a repeated vertex index) are handled, not refused: a face
//! contributes each *distinct* undirected edge once (self-loops `a-a` are
//! skipped) and each distinct vertex once to the vertex-to-face lists. A face
//! `[a, a, a]` has no edge but still makes `a` referenced.

use crate::mesh::TriMesh;

/// Sentinel for "no component" in the dense component table.
const NONE: u32 = u32::MAX;

/// Connectivity of a [`TriMesh`] with #V vertices and #F faces.
///
/// Shapes: `edges` #E by 2 (sorted, `a < b`), one-rings as CSR with 2·#E
/// entries, vertex-to-faces as CSR, boundary loops as lists of vertices.
#[derive(Debug, Clone, Default)]
pub struct Topology {
    vertex_count: usize,
    face_count: usize,
    /// #E sorted unique undirected edges, `a < b`.
    edges: Vec<[u32; 2]>,
    /// #E number of (distinct) faces using each edge.
    edge_face_count: Vec<u32>,
    /// CSR one-rings: `ring[ring_off[v]..ring_off[v+1]]`, sorted.
    ring_off: Vec<usize>,
    ring: Vec<u32>,
    /// CSR vertex-to-faces: `vf[vf_off[v]..vf_off[v+1]]`, sorted.
    vf_off: Vec<usize>,
    vf: Vec<u32>,
    /// Ordered boundary loops (open chains where the boundary is not manifold).
    boundary_loops: Vec<Vec<u32>>,
    boundary_edge_count: usize,
    unreferenced: Vec<u32>,
    non_manifold_edges: usize,
    /// #V component of each vertex, `NONE` for unreferenced vertices.
    component: Vec<u32>,
    component_count: usize,
    /// #V piece of each vertex (see [`Topology::part_of`]), `NONE` for
    /// unreferenced vertices.
    piece: Vec<u32>,
    piece_count: usize,
}

/// What joins faces into one part of a mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Connectivity {
    /// Faces sharing a vertex: the connected components.
    #[default]
    Vertex,
    /// Faces sharing an edge: *pieces*. Pieces that touch only at a vertex
    /// (a non-manifold vertex, such as where welding joins an eye to a head
    /// at one position) are separate, and that vertex belongs to the
    /// largest of them (most faces; ties to the one met first).
    Edge,
}

/// One face-edge incidence, bucketed by the smaller vertex of the edge.
#[derive(Debug, Clone, Copy, Default)]
struct Incidence {
    /// The larger vertex of the edge.
    other: u32,
    /// The face using the edge.
    face: u32,
    /// Whether the face traverses the edge from the smaller vertex to the larger.
    forward: bool,
}

/// Union-find with path halving and union by size.
struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        DisjointSets {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = self.parent[x as usize];
        }
        x
    }

    fn union(&mut self, a: u32, b: u32) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size[ra as usize] < self.size[rb as usize] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb as usize] = ra;
        self.size[ra as usize] += self.size[rb as usize];
    }
}

/// Exclusive prefix sum of `counts` (length n) into offsets (length n + 1).
fn offsets(counts: &[usize]) -> Vec<usize> {
    let mut off = Vec::with_capacity(counts.len() + 1);
    let mut acc = 0usize;
    off.push(0);
    for &c in counts {
        acc += c;
        off.push(acc);
    }
    off
}

/// CSR arrays (#buckets + 1 offsets, values) of the `(bucket, value)` pairs
/// that `pairs` yields, each bucket's values in the order yielded: a counting
/// pass, a prefix sum and a filling pass over the same pairs (a counting sort).
fn csr<T, I>(buckets: usize, pairs: impl Fn() -> I) -> (Vec<usize>, Vec<T>)
where
    T: Copy + Default,
    I: Iterator<Item = (usize, T)>,
{
    // `for_each` (internal iteration) keeps flattened producers as fast as
    // hand-written loops.
    let mut cursor = vec![0usize; buckets];
    pairs().for_each(|(b, _)| cursor[b] += 1);
    let off = offsets(&cursor);
    cursor.copy_from_slice(&off[..buckets]);
    let mut values = vec![T::default(); off[buckets]];
    pairs().for_each(|(b, v)| {
        values[cursor[b]] = v;
        cursor[b] += 1;
    });
    (off, values)
}

/// The distinct vertices of face `t`, in face order.
fn face_vertices(t: &[u32; 3]) -> impl Iterator<Item = u32> + '_ {
    (0..3)
        .filter(move |&k| !t[..k].contains(&t[k]))
        .map(move |k| t[k])
}

/// The distinct undirected edges of face `t`, as directed pairs in face order
/// (self-loops and repeats dropped).
fn face_edges(t: &[u32; 3]) -> ([(u32, u32); 3], usize) {
    let mut out = [(0u32, 0u32); 3];
    let mut n = 0;
    for k in 0..3 {
        let (a, b) = (t[k], t[(k + 1) % 3]);
        if a == b {
            continue;
        }
        let key = (a.min(b), a.max(b));
        if out[..n].iter().any(|&(x, y)| (x.min(y), x.max(y)) == key) {
            continue;
        }
        out[n] = (a, b);
        n += 1;
    }
    (out, n)
}

impl Topology {
    /// Build the topology of `mesh` (#V vertices, #F faces).
    ///
    /// Faces referencing a vertex outside `0..#V` cannot exist in a validated
    /// [`TriMesh`]; if one does (fields are public) it is ignored.
    pub fn build(mesh: &TriMesh) -> Self {
        let nv = mesh.positions.len();
        let valid = |t: &[u32; 3]| t.iter().all(|&v| (v as usize) < nv);

        let faces = || {
            mesh.triangles
                .iter()
                .enumerate()
                .filter(|(_, t)| valid(t))
                .map(|(f, t)| (f as u32, t))
        };

        // --- Vertex-to-faces CSR (each distinct vertex of a face once). ---
        let (vf_off, vf) = csr(nv, || {
            faces().flat_map(|(f, t)| face_vertices(t).map(move |v| (v as usize, f)))
        });

        // --- Face-edge incidences bucketed by the smaller vertex. ---
        let (inc_off, mut inc) = csr(nv, || {
            faces().flat_map(|(face, t)| {
                let (es, n) = face_edges(t);
                es.into_iter().take(n).map(move |(a, b)| {
                    let incidence = Incidence {
                        other: a.max(b),
                        face,
                        forward: a < b,
                    };
                    (a.min(b) as usize, incidence)
                })
            })
        });

        // --- Unique edges, face counts, boundary half-edges. ---
        let mut edges = Vec::with_capacity(inc.len() / 2 + 1);
        let mut edge_face_count = Vec::with_capacity(inc.len() / 2 + 1);
        // Boundary edges directed as their single face traverses them.
        let mut boundary: Vec<[u32; 2]> = Vec::new();
        let mut non_manifold_edges = 0usize;
        // Faces sharing an edge are one piece.
        let mut face_sets = DisjointSets::new(mesh.triangles.len());
        for lo in 0..nv {
            let bucket = &mut inc[inc_off[lo]..inc_off[lo + 1]];
            bucket.sort_unstable_by_key(|i| (i.other, i.face));
            let mut s = 0;
            while s < bucket.len() {
                let hi = bucket[s].other;
                let mut e = s + 1;
                while e < bucket.len() && bucket[e].other == hi {
                    e += 1;
                }
                let count = e - s;
                for i in &bucket[s + 1..e] {
                    face_sets.union(bucket[s].face, i.face);
                }
                edges.push([lo as u32, hi]);
                edge_face_count.push(count as u32);
                if count == 1 {
                    boundary.push(if bucket[s].forward {
                        [lo as u32, hi]
                    } else {
                        [hi, lo as u32]
                    });
                } else if count > 2 {
                    non_manifold_edges += 1;
                }
                s = e;
            }
        }
        drop(inc);

        // --- One-rings: edges are sorted by (a, b), so pushing b to a and a
        // to b in edge order leaves each ring sorted. ---
        let (ring_off, ring) = csr(nv, || {
            edges
                .iter()
                .flat_map(|&[a, b]| [(a as usize, b), (b as usize, a)])
        });

        // --- Components over faces, numbered by smallest vertex. ---
        let mut sets = DisjointSets::new(nv);
        for (_, t) in faces() {
            sets.union(t[0], t[1]);
            sets.union(t[1], t[2]);
        }
        let mut root_label = vec![NONE; nv];
        let mut component = vec![NONE; nv];
        let mut unreferenced = Vec::new();
        let mut component_count = 0usize;
        for v in 0..nv {
            if vf_off[v] == vf_off[v + 1] {
                unreferenced.push(v as u32);
                continue;
            }
            let r = sets.find(v as u32) as usize;
            if root_label[r] == NONE {
                root_label[r] = component_count as u32;
                component_count += 1;
            }
            component[v] = root_label[r];
        }

        // --- Pieces: each vertex in the largest edge-connected piece of its
        // faces, numbered in order of each piece's smallest vertex. ---
        let mut piece_label = vec![NONE; mesh.triangles.len()];
        let mut piece = vec![NONE; nv];
        let mut piece_count = 0usize;
        for v in 0..nv {
            let mut best: Option<(u32, u32)> = None; // (faces, root)
            for &f in &vf[vf_off[v]..vf_off[v + 1]] {
                let r = face_sets.find(f);
                let size = face_sets.size[r as usize];
                if best.is_none_or(|(s, _)| size > s) {
                    best = Some((size, r));
                }
            }
            if let Some((_, r)) = best {
                if piece_label[r as usize] == NONE {
                    piece_label[r as usize] = piece_count as u32;
                    piece_count += 1;
                }
                piece[v] = piece_label[r as usize];
            }
        }

        let boundary_edge_count = boundary.len();
        let boundary_loops = chain_boundary(nv, &boundary);

        Topology {
            vertex_count: nv,
            face_count: mesh.triangles.len(),
            edges,
            edge_face_count,
            ring_off,
            ring,
            vf_off,
            vf,
            boundary_loops,
            boundary_edge_count,
            unreferenced,
            non_manifold_edges,
            component,
            component_count,
            piece,
            piece_count,
        }
    }

    /// Number of vertices (#V) of the mesh this was built from.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Number of faces (#F) of the mesh this was built from.
    pub fn face_count(&self) -> usize {
        self.face_count
    }

    /// Number of connected components that contain at least one face.
    pub fn component_count(&self) -> usize {
        self.component_count
    }

    /// Number of parts of the mesh under `by` (for [`Connectivity::Vertex`],
    /// [`component_count`](Self::component_count)).
    pub fn part_count(&self, by: Connectivity) -> usize {
        match by {
            Connectivity::Vertex => self.component_count,
            Connectivity::Edge => self.piece_count,
        }
    }

    /// Part of vertex `v` under `by`, in `0..part_count(by)`, numbered in
    /// order of each part's smallest vertex; `None` for unreferenced
    /// vertices (and `v` out of range). Every part has a vertex.
    pub fn part_of(&self, by: Connectivity, v: usize) -> Option<usize> {
        let labels = match by {
            Connectivity::Vertex => &self.component,
            Connectivity::Edge => &self.piece,
        };
        match labels.get(v) {
            Some(&c) if c != NONE => Some(c as usize),
            _ => None,
        }
    }

    /// Component of vertex `v` in `0..component_count()`, numbered in order of
    /// each component's smallest vertex; `None` for unreferenced vertices (and
    /// for `v` out of range).
    pub fn component_of(&self, v: usize) -> Option<usize> {
        self.part_of(Connectivity::Vertex, v)
    }

    /// #E by 2 sorted unique undirected edges, each `[a, b]` with `a < b`.
    pub fn edges(&self) -> &[[u32; 2]] {
        &self.edges
    }

    /// #E number of faces using each edge of [`edges`](Self::edges)
    /// (1 on the boundary, 2 inside a manifold, more at non-manifold edges).
    pub fn edge_face_counts(&self) -> &[u32] {
        &self.edge_face_count
    }

    /// Sorted one-ring (edge neighbours) of vertex `v`; empty when out of range.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        if v >= self.vertex_count {
            return &[];
        }
        &self.ring[self.ring_off[v]..self.ring_off[v + 1]]
    }

    /// Number of edge neighbours of `v` (0 when out of range).
    pub fn degree(&self, v: usize) -> usize {
        self.neighbors(v).len()
    }

    /// Sorted faces incident to vertex `v`; empty when out of range.
    pub fn faces_of(&self, v: usize) -> &[u32] {
        if v >= self.vertex_count {
            return &[];
        }
        &self.vf[self.vf_off[v]..self.vf_off[v + 1]]
    }

    /// Ordered vertex loops made of the edges used by exactly one face, each
    /// following the orientation of its faces (without repeating the first
    /// vertex). Where the boundary is not a disjoint union of cycles (a vertex
    /// with an odd number of boundary edges), the leftover pieces are open chains.
    pub fn boundary_loops(&self) -> &[Vec<u32>] {
        &self.boundary_loops
    }

    /// Number of edges used by exactly one face.
    pub fn boundary_edge_count(&self) -> usize {
        self.boundary_edge_count
    }

    /// Sorted vertices that no face references.
    pub fn unreferenced(&self) -> &[u32] {
        &self.unreferenced
    }

    /// Number of edges used by more than two faces.
    pub fn non_manifold_edges(&self) -> usize {
        self.non_manifold_edges
    }

    /// Whether every edge is used by exactly two faces (a closed surface).
    pub fn is_closed(&self) -> bool {
        self.face_count > 0 && self.edge_face_count.iter().all(|&c| c == 2)
    }

    /// Euler characteristic χ = V − E + F over referenced vertices.
    pub fn euler_characteristic(&self) -> i64 {
        (self.vertex_count - self.unreferenced.len()) as i64 - self.edges.len() as i64
            + self.face_count as i64
    }
}

/// Chain directed boundary edges (#B by 2) into loops.
///
/// Walks prefer the edge leaving the current vertex in face orientation, and
/// fall back to any unused incident boundary edge (inconsistent orientation).
fn chain_boundary(nv: usize, boundary: &[[u32; 2]]) -> Vec<Vec<u32>> {
    if boundary.is_empty() {
        return Vec::new();
    }
    // CSR vertex -> incident boundary edges.
    let mut count = vec![0usize; nv];
    for &[a, b] in boundary {
        count[a as usize] += 1;
        count[b as usize] += 1;
    }
    let off = offsets(&count);
    let mut cursor: Vec<usize> = off[..nv].to_vec();
    let mut inc = vec![0u32; off[nv]];
    for (e, &[a, b]) in boundary.iter().enumerate() {
        inc[cursor[a as usize]] = e as u32;
        cursor[a as usize] += 1;
        inc[cursor[b as usize]] = e as u32;
        cursor[b as usize] += 1;
    }
    drop(cursor);

    let mut used = vec![false; boundary.len()];
    let mut loops = Vec::new();
    for start_edge in 0..boundary.len() {
        if used[start_edge] {
            continue;
        }
        used[start_edge] = true;
        let [start, mut cur] = boundary[start_edge];
        let mut chain = vec![start];
        while cur != start {
            chain.push(cur);
            let around = &inc[off[cur as usize]..off[cur as usize + 1]];
            let next = around
                .iter()
                .copied()
                .find(|&e| !used[e as usize] && boundary[e as usize][0] == cur)
                .or_else(|| around.iter().copied().find(|&e| !used[e as usize]));
            let Some(e) = next else { break };
            used[e as usize] = true;
            let [a, b] = boundary[e as usize];
            cur = if a == cur { b } else { a };
        }
        loops.push(chain);
    }
    loops
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mesh(nv: usize, t: &[[u32; 3]]) -> TriMesh {
        TriMesh {
            positions: (0..nv).map(|i| [i as f64, (i * i) as f64, 0.0]).collect(),
            triangles: t.to_vec(),
        }
    }

    /// Octahedron: closed, genus 0.
    fn octahedron() -> TriMesh {
        let t = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        mesh(6, &t)
    }

    #[test]
    fn octahedron_is_closed_genus_zero() {
        let top = Topology::build(&octahedron());
        assert_eq!(top.edges().len(), 12);
        assert!(top.edges().windows(2).all(|w| w[0] < w[1]));
        assert!(top.edges().iter().all(|e| e[0] < e[1]));
        assert!(top.is_closed());
        assert_eq!(top.boundary_loops().len(), 0);
        assert_eq!(top.non_manifold_edges(), 0);
        assert_eq!(top.euler_characteristic(), 2);
        assert_eq!(top.component_count(), 1);
        for v in 0..6 {
            assert_eq!(top.degree(v), 4);
            assert_eq!(top.faces_of(v).len(), 4);
            assert!(top.neighbors(v).windows(2).all(|w| w[0] < w[1]));
            assert!(!top.neighbors(v).contains(&(v as u32)));
        }
        assert_eq!(top.neighbors(4), &[0, 1, 2, 3]);
        assert_eq!(top.faces_of(4), &[0, 1, 2, 3]);
    }

    #[test]
    fn square_has_one_ordered_loop() {
        // 3x3 grid of vertices, 8 triangles, CCW.
        let mut t = Vec::new();
        for j in 0..2u32 {
            for i in 0..2u32 {
                let a = j * 3 + i;
                t.push([a, a + 1, a + 4]);
                t.push([a, a + 4, a + 3]);
            }
        }
        let top = Topology::build(&mesh(9, &t));
        assert_eq!(top.boundary_loops().len(), 1);
        let lp = &top.boundary_loops()[0];
        assert_eq!(lp.len(), 8);
        assert!(!lp.contains(&4));
        // Consecutive loop vertices are boundary edges traversed as in the faces.
        for k in 0..lp.len() {
            let (a, b) = (lp[k], lp[(k + 1) % lp.len()]);
            assert!(t
                .iter()
                .any(|f| (0..3).any(|i| f[i] == a && f[(i + 1) % 3] == b)));
        }
        assert_eq!(top.boundary_edge_count(), 8);
        assert_eq!(top.euler_characteristic(), 1);
    }

    #[test]
    fn components_and_unreferenced() {
        // Two triangles apart, vertex 3 unused.
        let top = Topology::build(&mesh(7, &[[4, 5, 6], [0, 1, 2]]));
        assert_eq!(top.component_count(), 2);
        assert_eq!(top.component_of(0), Some(0));
        assert_eq!(top.component_of(2), Some(0));
        assert_eq!(top.component_of(5), Some(1));
        assert_eq!(top.component_of(3), None);
        assert_eq!(top.component_of(100), None);
        assert_eq!(top.unreferenced(), &[3]);
        assert_eq!(top.boundary_loops().len(), 2);
        assert!(top.neighbors(3).is_empty());
        assert!(top.neighbors(1000).is_empty());
    }

    #[test]
    fn pieces_split_where_parts_touch_at_one_vertex() {
        // A two-triangle quad (0 1 2 3) and a triangle (3 4 5) hanging from
        // its vertex 3: one component, two pieces; vertex 3 belongs to the
        // quad (more faces). Vertex 6 is unused.
        let top = Topology::build(&mesh(7, &[[0, 1, 2], [0, 2, 3], [3, 4, 5]]));
        assert_eq!(top.component_count(), 1);
        assert_eq!(top.part_count(Connectivity::Vertex), 1);
        assert_eq!(top.part_count(Connectivity::Edge), 2);
        let pieces: Vec<Option<usize>> =
            (0..7).map(|v| top.part_of(Connectivity::Edge, v)).collect();
        assert_eq!(
            pieces,
            [Some(0), Some(0), Some(0), Some(0), Some(1), Some(1), None]
        );
        // Faces sharing an edge, even a non-manifold one, are one piece.
        let fin = Topology::build(&mesh(5, &[[0, 1, 2], [1, 0, 3], [0, 1, 4]]));
        assert_eq!(fin.part_count(Connectivity::Edge), 1);
        assert_eq!(fin.non_manifold_edges(), 1);
    }

    #[test]
    fn degenerate_faces_do_not_break_it() {
        let top = Topology::build(&mesh(4, &[[0, 1, 2], [2, 2, 3], [3, 3, 3]]));
        assert_eq!(top.edges(), &[[0, 1], [0, 2], [1, 2], [2, 3]]);
        assert_eq!(top.edge_face_counts(), &[1, 1, 1, 1]);
        assert_eq!(top.faces_of(2), &[0, 1]);
        assert_eq!(top.faces_of(3), &[1, 2]);
        assert_eq!(top.component_count(), 1);
        assert!(top.unreferenced().is_empty());
        assert_eq!(top.non_manifold_edges(), 0);
    }

    #[test]
    fn counts_non_manifold_edges() {
        // Three triangles on edge 0-1.
        let top = Topology::build(&mesh(5, &[[0, 1, 2], [1, 0, 3], [0, 1, 4]]));
        assert_eq!(top.non_manifold_edges(), 1);
        assert_eq!(top.edge_face_counts()[0], 3);
        assert!(!top.is_closed());
    }

    #[test]
    fn empty_mesh() {
        let top = Topology::build(&TriMesh::default());
        assert_eq!(top.component_count(), 0);
        assert!(top.edges().is_empty());
        assert!(!top.is_closed());
    }

    #[test]
    fn csr_groups_values_by_bucket_in_order() {
        let pairs = [(2usize, 'a'), (0, 'b'), (2, 'c'), (3, 'd'), (0, 'e')];
        let (off, values) = csr(5, || pairs.iter().copied());
        assert_eq!(off, vec![0, 2, 2, 4, 5, 5]);
        assert_eq!(values, vec!['b', 'e', 'a', 'c', 'd']);
        let (off, values) = csr::<u32, _>(3, std::iter::empty);
        assert_eq!((off, values), (vec![0, 0, 0, 0], vec![]));
    }
}
