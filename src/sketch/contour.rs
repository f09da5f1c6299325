//! Template contours under a view (docs/algorithms.md §11.1): the contour
//! (silhouette) edges of a mesh at given positions, chained into polylines,
//! and the outer **outline**, the part of the contour that bounds the
//! projected shape (what a user draws when sketching an outline).
//!
//! A face is *front-facing* when its normal points towards the viewer,
//! `n_f · r3 > 0` (for a [`Frame`], this is also the sign of its projected
//! area). A contour edge is an edge between a front-facing face and a face
//! that is not (back-facing or seen edge-on), or a boundary edge. Zero-area
//! faces take no part in that vote and their boundary edges are not contour,
//! so they add no spurious contour.
//!
//! Contour edges are chained through shared vertices and split at branch
//! points (vertices with other than two contour edges). Each chain is oriented
//! so that its outward 2D normal lies on the right of the direction of travel,
//! i.e. counter-clockwise around the projected shape in v-up coordinates,
//! which is the drawing convention of the strokes (docs/algorithms.md §7.5).
//!
//! An edge is on the outline when the point just outside its midpoint (offset
//! along its outward 2D normal by [`OUTLINE_OFFSET`] of its projected length)
//! is covered by no projected triangle; a uniform grid over the projected
//! triangles keeps that test at O(#F + #E_c·k) for k triangles per cell.
//! Where two outline edges project onto the same segment (a symmetric mesh
//! seen along its symmetry plane), only the one nearer the viewer is kept.
//!
//! [`ContourExtractor`] is built once per mesh (edge-to-face adjacency) and
//! re-run on new positions each round of a correspond-and-deform loop.
//! [`ContourIndex`] answers nearest-outline-point queries; [`outline_rms`] is
//! the fit metric.

use thiserror::Error;

use crate::mesh::normals::vertex_normals;
use crate::mesh::trimesh::{storable, DEGENERATE_REL_EPS};
use crate::mesh::{Topology, TriMesh};
use crate::sketch::grid::{box_of, typical_cell, Box2, Grid};
use crate::sketch::view::Frame;

/// A face counts as front-facing when `n_f · r3 > FACING_EPS · |n_f|` (for
/// the un-normalised face normal), i.e. it is more than about 1e-9 rad away
/// from edge-on; faces within that are seen edge-on.
pub const FACING_EPS: f64 = 1e-9;

/// Offset of the outline test point from an edge's midpoint, as a fraction
/// of the edge's projected length.
pub const OUTLINE_OFFSET: f64 = 1e-3;

/// Smallest in-view length of a unit vertex normal used as the 2D normal of
/// a contour vertex (below it the chain's polyline normal is used).
pub const MIN_IN_VIEW: f64 = 0.25;

/// One vertex of a contour chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContourPoint {
    /// Mesh vertex index.
    pub vertex: u32,
    /// Projected position `π_k = (r1·(p − o), r2·(p − o))`.
    pub position: [f64; 2],
    /// Unit 2D normal `m_k` pointing away from the projected interior; zero
    /// only where no direction is defined (an edge seen end-on with a face
    /// seen edge-on).
    pub normal: [f64; 2],
    /// Index of the chain in [`Contour::chains`].
    pub chain: u32,
    /// Position along the chain, `0..len`.
    pub order: u32,
    /// 2D arc length from the chain's first point.
    pub arc: f64,
}

/// A polyline of contour points: `points[start..start + len]` of its [`Contour`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    pub start: usize,
    pub len: usize,
    /// A closed chain also has the segment from its last point to its first
    /// (the first point is not repeated).
    pub closed: bool,
    /// 2D length, the closing segment included.
    pub length: f64,
}

/// Contour chains and their points (#C chains, #P points in chain order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Contour {
    pub points: Vec<ContourPoint>,
    pub chains: Vec<Chain>,
}

/// The contours of a mesh under one view.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewContours {
    /// Every contour edge, hidden and interior ones included.
    pub contour: Contour,
    /// The edges bounding the projected shape, chained anew.
    pub outline: Contour,
}

/// Why contours or the outline metric could not be computed.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum ContourError {
    #[error("expected {expected} positions (one per mesh vertex), got {found}")]
    VertexCount { expected: usize, found: usize },
    #[error("position {vertex} is not finite or is outside the f32 range")]
    NonFinite { vertex: usize },
    #[error("the outline is empty")]
    EmptyOutline,
    #[error("there are no sketch samples")]
    NoSamples,
    #[error("sketch sample {index} has a non-finite coordinate")]
    NonFiniteSample { index: usize },
}

impl Contour {
    /// Whether there is no chain.
    pub fn is_empty(&self) -> bool {
        self.chains.is_empty()
    }

    /// The points of chain `c` (empty when out of range).
    pub fn chain_points(&self, c: usize) -> &[ContourPoint] {
        self.chains
            .get(c)
            .and_then(|ch| self.points.get(ch.start..ch.start.saturating_add(ch.len)))
            .unwrap_or(&[])
    }

    /// Segments as pairs of indices into [`points`](Self::points), chain by
    /// chain, closing segments included; a one-point chain gives the
    /// zero-length segment `[i, i]`. Chains out of range are skipped.
    pub fn segments(&self) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        for ch in &self.chains {
            if ch.len == 0 || ch.start.saturating_add(ch.len) > self.points.len() {
                continue;
            }
            let (s, n) = (ch.start, ch.len);
            if n == 1 {
                out.push([s, s]);
                continue;
            }
            out.extend((0..n - 1).map(|i| [s + i, s + i + 1]));
            if ch.closed && n > 2 {
                out.push([s + n - 1, s]);
            }
        }
        out
    }
}

/// Edge-to-face adjacency of a mesh, built once; [`extract`](Self::extract)
/// then finds the contours for any positions and view.
#[derive(Debug, Clone)]
pub struct ContourExtractor {
    vertex_count: usize,
    triangles: Vec<[u32; 3]>,
    /// #E sorted undirected edges `a < b`.
    edges: Vec<[u32; 2]>,
    /// CSR edge → faces using it.
    face_off: Vec<usize>,
    faces: Vec<u32>,
}

impl ContourExtractor {
    /// Adjacency of `mesh` (#V vertices, #F faces); builds its [`Topology`].
    pub fn new(mesh: &TriMesh) -> Self {
        Self::with_topology(mesh, &Topology::build(mesh))
    }

    /// Adjacency of `mesh` from its already built `topology`.
    pub fn with_topology(mesh: &TriMesh, topology: &Topology) -> Self {
        let nv = mesh.positions.len();
        let nf = mesh.triangles.len();
        let mut edges = Vec::with_capacity(topology.edges().len());
        let mut face_off = vec![0usize];
        let mut faces = Vec::with_capacity(2 * topology.edges().len());
        for &[a, b] in topology.edges() {
            if a as usize >= nv || b as usize >= nv {
                continue;
            }
            // Both vertex-to-face lists are sorted: merge them.
            let (fa, fb) = (topology.faces_of(a as usize), topology.faces_of(b as usize));
            let (mut i, mut j) = (0, 0);
            let before = faces.len();
            while i < fa.len() && j < fb.len() {
                match fa[i].cmp(&fb[j]) {
                    std::cmp::Ordering::Less => i += 1,
                    std::cmp::Ordering::Greater => j += 1,
                    std::cmp::Ordering::Equal => {
                        if (fa[i] as usize) < nf {
                            faces.push(fa[i]);
                        }
                        i += 1;
                        j += 1;
                    }
                }
            }
            if faces.len() > before {
                edges.push([a, b]);
                face_off.push(faces.len());
            }
        }
        ContourExtractor {
            vertex_count: nv,
            triangles: mesh.triangles.clone(),
            edges,
            face_off,
            faces,
        }
    }

    /// Number of mesh vertices the positions must have.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    fn edge_faces(&self, e: usize) -> &[u32] {
        &self.faces[self.face_off[e]..self.face_off[e + 1]]
    }

    /// Contour and outline of the mesh at `positions` (#V by 3, e.g. the
    /// deformed positions) under `frame`.
    ///
    /// Output: chains of [`ContourPoint`]s (projected position, outward unit
    /// 2D normal, chain and order). Errors: a position count other than #V, or
    /// a position that is not finite or exceeds the f32 range.
    pub fn extract(
        &self,
        positions: &[[f64; 3]],
        frame: &Frame,
    ) -> Result<ViewContours, ContourError> {
        if positions.len() != self.vertex_count {
            return Err(ContourError::VertexCount {
                expected: self.vertex_count,
                found: positions.len(),
            });
        }
        if let Some(v) = positions.iter().position(|p| !storable(p)) {
            return Err(ContourError::NonFinite { vertex: v });
        }
        let proj: Vec<[f64; 2]> = positions.iter().map(|&p| frame.project(p)).collect();
        let faces: Vec<Facing> = self
            .triangles
            .iter()
            .map(|t| Facing::of(positions, &proj, t))
            .collect();

        // Contour edges and their outward 2D normals.
        let mut contour = Vec::new();
        for e in 0..self.edges.len() {
            // Zero-area faces neither vote nor make an edge interior.
            let (mut front, mut other, mut count) = (false, false, 0);
            for f in self.edge_faces(e).iter().map(|&f| &faces[f as usize]) {
                if !f.degenerate {
                    count += 1;
                    front |= f.front;
                    other |= !f.front;
                }
            }
            let boundary = count == 1;
            if boundary || (front && other) {
                contour.push(ContourEdge {
                    ends: self.edges[e],
                    normal: self.edge_normal(e, &proj, &faces, frame),
                    boundary,
                });
            }
        }

        // Outline: the point just outside the edge's midpoint is uncovered.
        let covering: Vec<u32> = (0..faces.len() as u32)
            .filter(|&f| faces[f as usize].covers)
            .collect();
        let boxes: Vec<Box2> = covering
            .iter()
            .map(|&f| {
                let t = self.triangles[f as usize];
                box_of(&[
                    proj[t[0] as usize],
                    proj[t[1] as usize],
                    proj[t[2] as usize],
                ])
            })
            .collect();
        let grid = Grid::new(&boxes, typical_cell(&boxes));
        let outline: Vec<ContourEdge> = contour
            .iter()
            .filter(|ce| {
                let (a, b) = (proj[ce.ends[0] as usize], proj[ce.ends[1] as usize]);
                let len = dist(a, b);
                let s = OUTLINE_OFFSET * len;
                let q = [
                    0.5 * (a[0] + b[0]) + s * ce.normal[0],
                    0.5 * (a[1] + b[1]) + s * ce.normal[1],
                ];
                !grid.at(q).iter().any(|&k| {
                    let t = self.triangles[covering[k as usize] as usize];
                    strictly_inside(
                        q,
                        proj[t[0] as usize],
                        proj[t[1] as usize],
                        proj[t[2] as usize],
                    )
                })
            })
            .copied()
            .collect();
        let outline = drop_coincident(outline, &proj, |v| frame.depth(positions[v as usize]));

        let normals = vertex_normals(positions, &self.triangles);
        let build =
            |edges: &[ContourEdge]| assemble(self.vertex_count, edges, &proj, &normals, frame);
        Ok(ViewContours {
            contour: build(&contour),
            outline: build(&outline),
        })
    }

    /// Unit 2D normal of edge `e` pointing away from the projection of its
    /// faces: opposite to the side where the third corner of the adjacent
    /// face lies (the face farthest from the edge's line decides). For an edge
    /// whose faces are all seen edge-on (or that projects to a point), the
    /// in-view part of the mean face normal; zero when that vanishes too.
    fn edge_normal(
        &self,
        e: usize,
        proj: &[[f64; 2]],
        faces: &[Facing],
        frame: &Frame,
    ) -> [f64; 2] {
        let [a, b] = self.edges[e];
        let (pa, pb) = (proj[a as usize], proj[b as usize]);
        let d = [pb[0] - pa[0], pb[1] - pa[1]];
        let dl = norm(d);
        let fs = self.edge_faces(e);
        let mut best = 0.0f64;
        for pass in 0..2 {
            // Non-degenerate faces first; degenerate ones only if no other decides.
            for &f in fs {
                if faces[f as usize].degenerate != (pass == 1) {
                    continue;
                }
                let Some(&c) = self.triangles[f as usize]
                    .iter()
                    .find(|&&v| v != a && v != b)
                else {
                    continue;
                };
                let pc = proj[c as usize];
                let w = [pc[0] - pa[0], pc[1] - pa[1]];
                let cr = d[0] * w[1] - d[1] * w[0];
                if cr.abs() > FACING_EPS * dl * norm(w) && cr.abs() > best.abs() {
                    best = cr;
                }
            }
            if best != 0.0 {
                break;
            }
        }
        if best != 0.0 {
            // Left normal (−d_y, d_x); the faces lie on the left when best > 0.
            let s = -best.signum() / dl;
            return [-d[1] * s, d[0] * s];
        }
        let mut n = [0.0; 3];
        for &f in fs {
            let fc = &faces[f as usize];
            if !fc.degenerate {
                n.iter_mut().zip(fc.unit_normal).for_each(|(a, b)| *a += b);
            }
        }
        normalize2(frame.project_direction(n)).unwrap_or([0.0; 2])
    }
}

/// Relative tolerance (of the projected extent) under which two projected
/// points coincide.
const COINCIDENT_REL: f64 = 1e-9;

/// Of outline edges whose projections coincide (both ends within
/// [`COINCIDENT_REL`] of the extent), keep only the one nearest the viewer
/// (largest mean `depth`). Symmetric meshes seen along a symmetry plane have
/// such doubled contours (the torus' top circle seen from the side projects
/// to one segment twice); only the front copy is seen.
fn drop_coincident(
    edges: Vec<ContourEdge>,
    proj: &[[f64; 2]],
    depth: impl Fn(u32) -> f64,
) -> Vec<ContourEdge> {
    let mut verts: Vec<u32> = edges.iter().flat_map(|e| e.ends).collect();
    verts.sort_unstable();
    verts.dedup();
    // Position of each listed vertex in `verts`.
    let mut slot = vec![0usize; proj.len()];
    for (i, &v) in verts.iter().enumerate() {
        slot[v as usize] = i;
    }
    let pts: Vec<[f64; 2]> = verts.iter().map(|&v| proj[v as usize]).collect();
    let b = box_of(&pts);
    let tol = COINCIDENT_REL * (b[2] - b[0]).hypot(b[3] - b[1]);

    // Union points within tol of each other: sweep in x order.
    let mut class: Vec<usize> = (0..verts.len()).collect();
    fn find(class: &mut [usize], mut i: usize) -> usize {
        while class[i] != i {
            class[i] = class[class[i]];
            i = class[i];
        }
        i
    }
    let mut by_x: Vec<usize> = (0..verts.len()).collect();
    by_x.sort_by(|&i, &j| pts[i][0].total_cmp(&pts[j][0]));
    for (a, &i) in by_x.iter().enumerate() {
        for &j in &by_x[a + 1..] {
            if pts[j][0] - pts[i][0] > tol {
                break;
            }
            if (pts[j][1] - pts[i][1]).abs() <= tol {
                let (ri, rj) = (find(&mut class, i), find(&mut class, j));
                class[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut key = |v: u32| find(&mut class, slot[v as usize]);
    let mut keyed: Vec<((usize, usize), f64, usize)> = edges
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (a, b) = (key(e.ends[0]), key(e.ends[1]));
            let d = 0.5 * (depth(e.ends[0]) + depth(e.ends[1]));
            ((a.min(b), a.max(b)), d, k)
        })
        .collect();
    // Per key, nearest first (ties: first edge).
    keyed.sort_by(|x, y| x.0.cmp(&y.0).then(y.1.total_cmp(&x.1)).then(x.2.cmp(&y.2)));
    let mut keep = vec![false; edges.len()];
    for (i, k) in keyed.iter().enumerate() {
        if i == 0 || keyed[i - 1].0 != k.0 {
            keep[k.2] = true;
        }
    }
    edges
        .into_iter()
        .zip(keep)
        .filter_map(|(e, k)| k.then_some(e))
        .collect()
}

/// Per-face data for one extraction.
struct Facing {
    /// Zero area in 3D (repeated index or collinear corners).
    degenerate: bool,
    /// `n_f · r3 > FACING_EPS · |n_f|`.
    front: bool,
    /// Projects to a triangle of non-zero area (can hide a point).
    covers: bool,
    unit_normal: [f64; 3],
}

impl Facing {
    /// A face that takes no part: zero area, or an index out of range (not
    /// possible in a validated [`TriMesh`]).
    const NONE: Facing = Facing {
        degenerate: true,
        front: false,
        covers: false,
        unit_normal: [0.0; 3],
    };

    fn of(positions: &[[f64; 3]], proj: &[[f64; 2]], t: &[u32; 3]) -> Facing {
        if t.iter().any(|&v| v as usize >= positions.len()) {
            return Facing::NONE;
        }
        let [p0, p1, p2] = t.map(|v| positions[v as usize]);
        let e0 = sub3(p1, p0);
        let e1 = sub3(p2, p0);
        let e2 = sub3(p2, p1);
        let c = [
            e0[1] * e1[2] - e0[2] * e1[1],
            e0[2] * e1[0] - e0[0] * e1[2],
            e0[0] * e1[1] - e0[1] * e1[0],
        ];
        let cn = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let lmax2 = [e0, e1, e2]
            .iter()
            .map(|e| e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            .fold(0.0, f64::max);
        let repeated = t[0] == t[1] || t[1] == t[2] || t[0] == t[2];
        let degenerate = repeated || cn <= DEGENERATE_REL_EPS * lmax2;
        // Projected doubled area = n_f · r3 (r1 × r2 = r3).
        let [q0, q1, q2] = t.map(|v| proj[v as usize]);
        let area2 = (q1[0] - q0[0]) * (q2[1] - q0[1]) - (q1[1] - q0[1]) * (q2[0] - q0[0]);
        let visible = area2.abs() > FACING_EPS * cn;
        Facing {
            degenerate,
            front: !degenerate && visible && area2 > 0.0,
            covers: !degenerate && visible,
            unit_normal: if degenerate {
                [0.0; 3]
            } else {
                [c[0] / cn, c[1] / cn, c[2] / cn]
            },
        }
    }
}

/// A contour edge with its outward 2D normal.
#[derive(Debug, Clone, Copy)]
struct ContourEdge {
    ends: [u32; 2],
    normal: [f64; 2],
    /// Used by one face only.
    boundary: bool,
}

/// A chain before orientation: vertices and the edges between them
/// (`edges[i]` joins `vertices[i]` and `vertices[i + 1]`; for a closed chain
/// the last one joins the last vertex to the first).
struct RawChain {
    vertices: Vec<u32>,
    edges: Vec<usize>,
    closed: bool,
}

/// Chain undirected `edges` (on vertices `0..nv`) through shared vertices,
/// splitting at vertices with other than two of them. A walk that comes back
/// to its start is closed.
fn chain_edges(nv: usize, edges: &[ContourEdge]) -> Vec<RawChain> {
    let mut off = vec![0usize; nv + 1];
    for e in edges {
        off[e.ends[0] as usize + 1] += 1;
        off[e.ends[1] as usize + 1] += 1;
    }
    for v in 0..nv {
        off[v + 1] += off[v];
    }
    let mut cursor = off[..nv].to_vec();
    let mut inc = vec![0usize; off[nv]];
    for (k, e) in edges.iter().enumerate() {
        for v in e.ends {
            inc[cursor[v as usize]] = k;
            cursor[v as usize] += 1;
        }
    }
    let degree = |v: u32| off[v as usize + 1] - off[v as usize];
    let incident = |v: u32| &inc[off[v as usize]..off[v as usize + 1]];

    let mut used = vec![false; edges.len()];
    let walk = |start: u32, first: usize, used: &mut [bool]| -> RawChain {
        let mut chain = RawChain {
            vertices: vec![start],
            edges: Vec::new(),
            closed: false,
        };
        let (mut e, mut cur) = (first, start);
        loop {
            used[e] = true;
            chain.edges.push(e);
            let [a, b] = edges[e].ends;
            let next = if a == cur { b } else { a };
            if next == start {
                chain.closed = true;
                return chain;
            }
            chain.vertices.push(next);
            cur = next;
            if degree(next) != 2 {
                return chain;
            }
            match incident(next).iter().find(|&&k| !used[k]) {
                Some(&k) => e = k,
                None => return chain,
            }
        }
    };

    let mut out = Vec::new();
    for v in 0..nv as u32 {
        if degree(v) != 2 {
            for &k in incident(v) {
                if !used[k] {
                    out.push(walk(v, k, &mut used));
                }
            }
        }
    }
    for k in 0..edges.len() {
        if !used[k] {
            out.push(walk(edges[k].ends[0], k, &mut used));
        }
    }
    out
}

/// Chain `edges`, orient each chain with its outward normals on the right,
/// and give each point its 2D normal and arc length.
fn assemble(
    nv: usize,
    edges: &[ContourEdge],
    proj: &[[f64; 2]],
    vertex_normals: &[[f64; 3]],
    frame: &Frame,
) -> Contour {
    let mut out = Contour::default();
    for mut raw in chain_edges(nv, edges) {
        let n = raw.vertices.len();
        let pos = |vs: &[u32], i: usize| proj[vs[i % n] as usize];
        // Length-weighted vote: right normal of the travel direction · edge normal.
        let vote: f64 = raw
            .edges
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let (a, b) = (pos(&raw.vertices, i), pos(&raw.vertices, i + 1));
                let t = [b[0] - a[0], b[1] - a[1]];
                t[1] * edges[k].normal[0] - t[0] * edges[k].normal[1]
            })
            .sum();
        if vote < 0.0 {
            raw.vertices.reverse();
            let closing = raw.closed.then(|| raw.edges.pop()).flatten();
            raw.edges.reverse();
            raw.edges.extend(closing);
        }

        let chain = out.chains.len() as u32;
        let start = out.points.len();
        let mut arc = 0.0;
        for i in 0..n {
            let v = raw.vertices[i];
            if i > 0 {
                arc += dist(proj[raw.vertices[i - 1] as usize], proj[v as usize]);
            }
            // Chain edges at this point: before and after it.
            let before = if i > 0 {
                Some(raw.edges[i - 1])
            } else if raw.closed {
                raw.edges.last().copied()
            } else {
                None
            };
            let after = raw.edges.get(i).copied();
            let incident = || before.into_iter().chain(after).map(|k| &edges[k]);
            let mut poly = [0.0; 2];
            for e in incident() {
                poly[0] += e.normal[0];
                poly[1] += e.normal[1];
            }
            let poly = normalize2(poly);
            let on_boundary = incident().any(|e| e.boundary);
            let vn = frame.project_direction(vertex_normals[v as usize]);
            let vl = norm(vn);
            let vunit = (vl > 0.0).then(|| [vn[0] / vl, vn[1] / vl]);
            let agrees = poly.is_none_or(|p| dot(p, vn) > 0.0);
            let normal = match (vunit, poly) {
                (Some(u), _) if !on_boundary && vl >= MIN_IN_VIEW && agrees => u,
                (_, Some(p)) => p,
                (Some(u), None) => u,
                (None, None) => [0.0; 2],
            };
            out.points.push(ContourPoint {
                vertex: v,
                position: proj[v as usize],
                normal,
                chain,
                order: i as u32,
                arc,
            });
        }
        let length = if raw.closed && n > 2 {
            arc + dist(pos(&raw.vertices, n - 1), pos(&raw.vertices, 0))
        } else {
            arc
        };
        out.chains.push(Chain {
            start,
            len: n,
            closed: raw.closed,
            length,
        });
    }
    out
}

/// The nearest point of a contour's polylines to a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestPoint {
    /// The nearest point on the polylines.
    pub point: [f64; 2],
    /// Its distance from the query.
    pub distance: f64,
    /// The segment it lies on, as indices into [`Contour::points`].
    pub segment: [usize; 2],
    /// Parameter along the segment, `point = a + t (b − a)`, in `[0, 1]`.
    pub t: f64,
}

/// Nearest-point queries on the polylines of a [`Contour`] (an outline, say),
/// accelerated by a uniform grid over its segments.
#[derive(Debug, Clone)]
pub struct ContourIndex {
    segments: Vec<[usize; 2]>,
    ends: Vec<[[f64; 2]; 2]>,
    grid: Grid,
}

impl ContourIndex {
    /// Index the #S segments of `contour` ([`Contour::segments`]).
    pub fn new(contour: &Contour) -> Self {
        let segments = contour.segments();
        let ends: Vec<[[f64; 2]; 2]> = segments
            .iter()
            .map(|&[a, b]| [contour.points[a].position, contour.points[b].position])
            .collect();
        let boxes: Vec<Box2> = ends.iter().map(|e| box_of(e)).collect();
        let grid = Grid::new(&boxes, typical_cell(&boxes));
        ContourIndex {
            segments,
            ends,
            grid,
        }
    }

    /// Whether there is no segment to query.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// The nearest point of the polylines to `q` (docs/algorithms.md §7.6:
    /// `t = clamp((q − a)·(b − a) / |b − a|², 0, 1)`); `None` when the
    /// contour is empty or `q` is not finite.
    pub fn nearest(&self, q: [f64; 2]) -> Option<NearestPoint> {
        let (k, distance) = self.grid.nearest(q, |k| foot(q, self.ends[k as usize]).1)?;
        let (t, _) = foot(q, self.ends[k as usize]);
        let [a, b] = self.ends[k as usize];
        Some(NearestPoint {
            point: [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])],
            distance,
            segment: self.segments[k as usize],
            t,
        })
    }
}

/// Parameter and distance of the point of segment `[a, b]` nearest to `q`.
fn foot(q: [f64; 2], [a, b]: [[f64; 2]; 2]) -> (f64, f64) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    let t = if l2 > 0.0 {
        (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let p = [a[0] + t * d[0], a[1] + t * d[1]];
    (t, dist(p, q))
}

/// Root mean square, over the #T sketch `samples`, of the distance to the
/// nearest point of the `outline` polylines: the service's fit RMS.
///
/// Errors: no samples, a non-finite sample, an empty outline.
pub fn outline_rms(samples: &[[f64; 2]], outline: &Contour) -> Result<f64, ContourError> {
    if samples.is_empty() {
        return Err(ContourError::NoSamples);
    }
    if let Some(i) = samples
        .iter()
        .position(|s| !(s[0].is_finite() && s[1].is_finite()))
    {
        return Err(ContourError::NonFiniteSample { index: i });
    }
    let index = ContourIndex::new(outline);
    if index.is_empty() {
        return Err(ContourError::EmptyOutline);
    }
    let d: Vec<f64> = samples
        .iter()
        .map(|&s| index.nearest(s).map_or(0.0, |n| n.distance))
        .collect();
    // Scaled by the largest distance, so that squares cannot overflow.
    let m = d.iter().copied().fold(0.0, f64::max);
    if m == 0.0 {
        return Ok(0.0);
    }
    let mean = d.iter().map(|x| (x / m) * (x / m)).sum::<f64>() / d.len() as f64;
    Ok(m * mean.sqrt())
}

/// Whether `q` lies strictly inside the triangle `a b c` (either orientation).
fn strictly_inside(q: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> bool {
    let o =
        |p: [f64; 2], r: [f64; 2]| (r[0] - p[0]) * (q[1] - p[1]) - (r[1] - p[1]) * (q[0] - p[0]);
    let (s0, s1, s2) = (o(a, b), o(b, c), o(c, a));
    (s0 > 0.0 && s1 > 0.0 && s2 > 0.0) || (s0 < 0.0 && s1 < 0.0 && s2 < 0.0)
}

fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    norm([a[0] - b[0], a[1] - b[1]])
}

/// `a / |a|`, or `None` for a zero vector.
fn normalize2(a: [f64; 2]) -> Option<[f64; 2]> {
    let l = norm(a);
    (l > 0.0 && l.is_finite()).then(|| [a[0] / l, a[1] / l])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::templates::{builtin, BUILTIN_IDS};
    use crate::sketch::view::{Plane, View};

    fn plane_frames() -> [Frame; 3] {
        [Plane::Xz, Plane::Xy, Plane::Yz].map(|p| Frame::new(&View::Plane(p)).unwrap())
    }

    fn contours(mesh: &TriMesh, frame: &Frame) -> ViewContours {
        ContourExtractor::new(mesh)
            .extract(&mesh.positions, frame)
            .unwrap()
    }

    /// Twice the signed area of a closed chain (> 0 counter-clockwise).
    fn signed_area2(pts: &[ContourPoint]) -> f64 {
        (0..pts.len())
            .map(|i| {
                let (a, b) = (pts[i].position, pts[(i + 1) % pts.len()].position);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum()
    }

    /// Longest edge of the mesh.
    fn max_edge(mesh: &TriMesh) -> f64 {
        let top = Topology::build(mesh);
        top.edges()
            .iter()
            .map(|&[a, b]| {
                let (p, q) = (mesh.positions[a as usize], mesh.positions[b as usize]);
                sub3(p, q).iter().map(|c| c * c).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn sphere_contour_is_one_closed_loop_on_the_great_circle() {
        let mesh = builtin("sphere").unwrap();
        let h = max_edge(&mesh);
        let frame = Frame::new(&View::Orthographic {
            eye: [2.0, -1.3, 0.7],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 0.0, 1.0],
        })
        .unwrap();
        let vc = contours(&mesh, &frame);
        for c in [&vc.contour, &vc.outline] {
            assert_eq!(c.chains.len(), 1);
            assert!(c.chains[0].closed);
            assert!(c.points.len() > 50);
            let d = frame.view_direction();
            for p in &c.points {
                let x = mesh.positions[p.vertex as usize];
                // Distance from the great circle perpendicular to d.
                let along = x[0] * d[0] + x[1] * d[1] + x[2] * d[2];
                assert!(
                    along.abs() < h,
                    "vertex {} is {along} off the plane",
                    p.vertex
                );
                // The 2D normal points outward (the sphere is centred on the origin).
                let r = normalize2(p.position).unwrap();
                assert!(
                    dot(r, p.normal) > 0.9,
                    "normal {:?} at {:?}",
                    p.normal,
                    p.position
                );
                assert!((norm(p.normal) - 1.0).abs() < 1e-12);
            }
            // Counter-clockwise, with the chain's arc length its perimeter.
            assert!(signed_area2(&c.points) > 0.0);
            let perimeter = 2.0 * std::f64::consts::PI * 0.5;
            assert!((c.chains[0].length - perimeter).abs() < 0.02 * perimeter);
        }
    }

    #[test]
    fn every_template_has_an_outline_in_every_plane_view() {
        for id in BUILTIN_IDS {
            let mesh = builtin(id).unwrap();
            let closed = Topology::build(&mesh).is_closed();
            for frame in plane_frames() {
                let vc = contours(&mesh, &frame);
                let o = &vc.outline;
                assert!(!o.is_empty(), "{id}: empty outline");
                assert!(o.points.len() <= vc.contour.points.len() + o.chains.len());
                if closed {
                    assert!(
                        o.chains.iter().all(|c| c.closed),
                        "{id}: open outline chain"
                    );
                }
                let samples: Vec<[f64; 2]> = o.points.iter().map(|p| p.position).collect();
                assert_eq!(outline_rms(&samples, o).unwrap(), 0.0, "{id}");
                for p in &o.points {
                    assert!(p.normal.iter().all(|c| c.is_finite()));
                    assert_eq!(o.chain_points(p.chain as usize)[p.order as usize], *p);
                }
            }
        }
    }

    #[test]
    fn torus_along_its_axis_outlines_an_annulus() {
        // The torus turns around +y; the xz view looks along +y.
        let mesh = builtin("torus").unwrap();
        let h = max_edge(&mesh);
        let frame = Frame::new(&View::Plane(Plane::Xz)).unwrap();
        let o = contours(&mesh, &frame).outline;
        assert_eq!(o.chains.len(), 2);
        assert!(o.chains.iter().all(|c| c.closed));
        let radius = |p: &ContourPoint| norm(p.position);
        let mut rims: Vec<&[ContourPoint]> = (0..2).map(|c| o.chain_points(c)).collect();
        rims.sort_by(|a, b| radius(&a[0]).total_cmp(&radius(&b[0])));
        let (inner, outer) = (rims[0], rims[1]);
        assert!(inner.iter().all(|p| (radius(p) - 0.25).abs() < h));
        assert!(outer.iter().all(|p| (radius(p) - 0.55).abs() < h));
        // The outer rim runs counter-clockwise with outward normals; the hole
        // clockwise, its normals pointing into the hole (away from the shape).
        assert!(signed_area2(outer) > 0.0 && signed_area2(inner) < 0.0);
        for p in outer {
            assert!(dot(normalize2(p.position).unwrap(), p.normal) > 0.9);
        }
        for p in inner {
            assert!(dot(normalize2(p.position).unwrap(), p.normal) < -0.9);
        }
    }

    #[test]
    fn torus_from_the_side_hides_its_inner_contours() {
        // Seen along -z the torus projects to a filled stadium: the union of
        // tube circles of radius 0.15 centred on the segment |x| <= 0.4, y = 0.
        let mesh = builtin("torus").unwrap();
        let h = max_edge(&mesh);
        let frame = Frame::new(&View::Plane(Plane::Xy)).unwrap();
        let vc = contours(&mesh, &frame);
        assert_eq!(vc.outline.chains.len(), 1);
        assert!(vc.outline.chains[0].closed);
        assert!(signed_area2(&vc.outline.points) > 0.0);
        let stadium = |p: [f64; 2]| foot(p, [[-0.4, 0.0], [0.4, 0.0]]).1;
        for p in &vc.outline.points {
            assert!((stadium(p.position) - 0.15).abs() < h, "{:?}", p.position);
        }
        // The full contour also has the hidden rims around the hole.
        assert!(vc.contour.points.len() > vc.outline.points.len() + 50);
        assert!(vc.contour.points.iter().any(|p| stadium(p.position) < 0.1));
    }

    #[test]
    fn a_sphere_in_front_of_a_larger_one_is_no_part_of_the_outline() {
        // Radius 0.5 at the origin and radius 0.1 at y = -1, nearer the
        // viewer of the xz view (which looks along +y): the small sphere's
        // contour projects inside the large disc.
        let big = builtin("sphere").unwrap();
        let nv = big.positions.len() as u32;
        let mut mesh = big.clone();
        mesh.positions.extend(
            big.positions
                .iter()
                .map(|p| [0.2 * p[0] + 0.1, 0.2 * p[1] - 1.0, 0.2 * p[2]]),
        );
        mesh.triangles
            .extend(big.triangles.iter().map(|t| t.map(|v| v + nv)));
        let h = max_edge(&big);
        let vc = contours(&mesh, &plane_frames()[0]);
        assert_eq!(vc.contour.chains.len(), 2);
        assert_eq!(vc.outline.chains.len(), 1);
        assert!(vc.outline.chains[0].closed);
        for p in &vc.outline.points {
            assert!(p.vertex < nv);
            assert!((norm(p.position) - 0.5).abs() < h);
        }
    }

    #[test]
    fn cylinder_along_its_axis_outlines_the_rim() {
        // Side faces are exactly edge-on; the outline is the front cap's rim.
        let mesh = builtin("cylinder").unwrap();
        let frame = Frame::new(&View::Plane(Plane::Xz)).unwrap();
        let o = contours(&mesh, &frame).outline;
        assert_eq!(o.chains.len(), 1);
        assert!(o.chains[0].closed);
        assert_eq!(o.points.len(), 64);
        for p in &o.points {
            assert!((norm(p.position) - 0.25).abs() < 1e-12);
            assert!(
                mesh.positions[p.vertex as usize][1].abs() < 1e-12,
                "front cap is y = 0"
            );
            assert!(dot(normalize2(p.position).unwrap(), p.normal) > 0.99);
        }
    }

    #[test]
    fn outline_rms_and_nearest_point_have_known_answers() {
        // The bar seen along +y outlines its end, the square |x|, |z| <= 0.1.
        let mesh = builtin("bar").unwrap();
        let frame = Frame::new(&View::Plane(Plane::Xz)).unwrap();
        let o = contours(&mesh, &frame).outline;
        assert_eq!(o.chains.len(), 1);
        let delta = 0.03;
        let s = 0.1 + delta;
        let samples = [
            [0.0, s],
            [s, 0.0],
            [0.0, -s],
            [-s, 0.05],
            [0.02, 0.1 - delta],
        ];
        let rms = outline_rms(&samples, &o).unwrap();
        assert!((rms - delta).abs() < 1e-12, "rms {rms}");

        let index = ContourIndex::new(&o);
        let n = index.nearest([0.25, 0.25]).unwrap();
        assert!(dist(n.point, [0.1, 0.1]) < 1e-12);
        let n = index.nearest([0.013, -0.5]).unwrap();
        assert!(dist(n.point, [0.013, -0.1]) < 1e-12);
        assert!((n.distance - 0.4).abs() < 1e-12);
        let [a, b] = n.segment;
        let (pa, pb) = (o.points[a].position, o.points[b].position);
        let on = [pa[0] + n.t * (pb[0] - pa[0]), pa[1] + n.t * (pb[1] - pa[1])];
        assert!(dist(on, n.point) < 1e-15);
        assert!(index.nearest([f64::NAN, 0.0]).is_none());

        // Against brute force over every segment, on the torus outline.
        let mesh = builtin("torus").unwrap();
        let o = contours(&mesh, &frame).outline;
        let index = ContourIndex::new(&o);
        let segs = o.segments();
        for i in 0..200 {
            let a = i as f64 * 0.37;
            let r = 0.1 + (i % 17) as f64 * 0.05;
            let q = [r * a.cos(), r * a.sin()];
            let brute = segs
                .iter()
                .map(|&[a, b]| foot(q, [o.points[a].position, o.points[b].position]).1)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(index.nearest(q).unwrap().distance, brute);
        }
    }

    #[test]
    fn outline_rms_refuses_degenerate_input() {
        let mesh = builtin("sphere").unwrap();
        let o = contours(&mesh, &plane_frames()[0]).outline;
        assert_eq!(outline_rms(&[], &o), Err(ContourError::NoSamples));
        assert_eq!(
            outline_rms(&[[0.0, 0.0], [f64::INFINITY, 0.0]], &o),
            Err(ContourError::NonFiniteSample { index: 1 })
        );
        assert_eq!(
            outline_rms(&[[0.0, 0.0]], &Contour::default()),
            Err(ContourError::EmptyOutline)
        );
    }

    #[test]
    fn positions_are_checked() {
        let mesh = builtin("sphere").unwrap();
        let ex = ContourExtractor::new(&mesh);
        let frame = plane_frames()[0];
        assert_eq!(
            ex.extract(&mesh.positions[1..], &frame),
            Err(ContourError::VertexCount {
                expected: mesh.positions.len(),
                found: mesh.positions.len() - 1
            })
        );
        let mut p = mesh.positions.clone();
        p[7][2] = f64::NAN;
        assert_eq!(
            ex.extract(&p, &frame),
            Err(ContourError::NonFinite { vertex: 7 })
        );
        p[7][2] = 1e300;
        assert_eq!(
            ex.extract(&p, &frame),
            Err(ContourError::NonFinite { vertex: 7 })
        );
    }

    #[test]
    fn deformed_positions_move_the_contour() {
        // Stretch the sphere 2x along x: seen along +y the outline is an
        // ellipse with semi-axes 1.0 (u = x) and 0.5 (v = z).
        let mesh = builtin("sphere").unwrap();
        let h = 2.0 * max_edge(&mesh);
        let stretched: Vec<[f64; 3]> = mesh
            .positions
            .iter()
            .map(|p| [2.0 * p[0], p[1], p[2]])
            .collect();
        let frame = plane_frames()[0];
        let o = ContourExtractor::new(&mesh)
            .extract(&stretched, &frame)
            .unwrap()
            .outline;
        assert_eq!(o.chains.len(), 1);
        for p in &o.points {
            let [u, v] = p.position;
            let r = (u * u + 4.0 * v * v).sqrt();
            assert!((r - 1.0).abs() < h, "{:?}", p.position);
        }
    }

    #[test]
    fn degenerate_meshes_do_not_panic() {
        let frame = plane_frames()[1];
        // A unit square in the xy plane, split into two triangles, plus a
        // zero-area sliver on its diagonal, a face with a repeated index, a
        // collapsed face and an unreferenced vertex (index 5).
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.5, 0.5, 0.0],
            [9.0, 9.0, 9.0],
            [2.0, 2.0, 0.0],
        ];
        let triangles = vec![[0, 1, 2], [0, 2, 3], [0, 4, 2], [1, 1, 2], [6, 6, 6]];
        let mesh = TriMesh::new(positions, triangles).unwrap();
        let vc = contours(&mesh, &frame);
        // The sliver adds no contour: the outline is the square's rim.
        let o = &vc.outline;
        assert_eq!(o.chains.len(), 1);
        assert!(o.chains[0].closed);
        let mut vs: Vec<u32> = o.points.iter().map(|p| p.vertex).collect();
        vs.sort_unstable();
        assert_eq!(vs, [0, 1, 2, 3]);
        assert!(signed_area2(&o.points) > 0.0);
        for p in &o.points {
            assert!(p.normal.iter().all(|c| c.is_finite()));
            assert!((norm(p.normal) - 1.0).abs() < 1e-12);
        }

        // A face with an index out of range (the fields are public) is ignored.
        let mut bad = mesh.clone();
        bad.triangles.push([0, 1, 99]);
        assert_eq!(contours(&bad, &frame), vc);

        // Everything collapsed to one point, a single edge-on triangle, no faces.
        for (positions, triangles) in [
            (vec![[0.3; 3]; 4], vec![[0, 1, 2], [0, 2, 3]]),
            (
                vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                vec![[0, 1, 2]],
            ),
            (vec![[0.0; 3]; 3], vec![]),
        ] {
            let mesh = TriMesh::new(positions, triangles).unwrap();
            let vc = contours(&mesh, &frame);
            for c in [&vc.contour, &vc.outline] {
                for p in &c.points {
                    assert!(p.position.iter().chain(&p.normal).all(|x| x.is_finite()));
                    assert!(p.arc.is_finite());
                }
                let samples: Vec<[f64; 2]> = c.points.iter().map(|p| p.position).collect();
                if !c.is_empty() {
                    assert_eq!(outline_rms(&samples, c).unwrap(), 0.0);
                }
            }
        }
    }
}
