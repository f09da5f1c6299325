//! Discrete differential operators on a triangle mesh (docs/algorithms.md §1):
//! cotangent and uniform Laplacians, barycentric and mixed-Voronoi mass,
//! the per-face gradient of the hat functions, and face areas.
//!
//! Conventions follow libigl: `L_ij = w_ij` for an edge ij, `L_ii = -Σ_j w_ij`,
//! so the cotangent Laplacian is symmetric **negative** semidefinite and
//! `K = -L` is the PSD system matrix. Everything is assembled from
//! `mesh.triangles` alone (no topology needed); duplicate triplets are summed.
//!
//! Degenerate faces: a face whose doubled area is at most
//! [`DEGENERATE_RELATIVE_AREA`] times its squared longest edge (zero area,
//! repeated vertex, collinear corners) contributes **zero** cotangents, zero
//! gradient rows and zero (or its tiny true) area, never `inf`/`NaN`. Faces
//! with an out-of-range vertex index (which [`TriMesh::new`] refuses) are
//! skipped, so no function here panics on a hand-built mesh.

use faer::sparse::Triplet;

use crate::deform::solver::{sparse_from_triplets, SparseMatrix};
use crate::mesh::TriMesh;

/// A face is treated as degenerate when `2·area <= DEGENERATE_RELATIVE_AREA · l_max²`
/// (its smallest angle is then below about 1e-12 rad, so a cotangent would
/// exceed 1e12).
pub const DEGENERATE_RELATIVE_AREA: f64 = 1e-12;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Faces whose three indices are in range, as `(face index, [i, j, k])`.
fn valid_faces(mesh: &TriMesh) -> impl Iterator<Item = (usize, [usize; 3])> + '_ {
    let n = mesh.positions.len();
    mesh.triangles.iter().enumerate().filter_map(move |(f, t)| {
        let t = [t[0] as usize, t[1] as usize, t[2] as usize];
        (t.iter().all(|&v| v < n)).then_some((f, t))
    })
}

/// Per-face geometry: corner positions, doubled area and whether the face is degenerate.
struct FaceGeom {
    p: [[f64; 3]; 3],
    /// `|(p1 - p0) × (p2 - p0)|`, the doubled area.
    dbl_a: f64,
    degenerate: bool,
}

impl FaceGeom {
    fn new(mesh: &TriMesh, t: [usize; 3]) -> Self {
        let p = [
            mesh.positions[t[0]],
            mesh.positions[t[1]],
            mesh.positions[t[2]],
        ];
        let dbl_a = norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
        let lmax2 = (0..3)
            .map(|k| {
                let e = sub(p[(k + 2) % 3], p[(k + 1) % 3]);
                dot(e, e)
            })
            .fold(0.0, f64::max);
        let degenerate =
            !(dbl_a.is_finite() && lmax2.is_finite()) || dbl_a <= DEGENERATE_RELATIVE_AREA * lmax2;
        FaceGeom {
            p,
            dbl_a,
            degenerate,
        }
    }

    /// `(p_{k+1} - p_k) · (p_{k+2} - p_k)`: the (unnormalised) cosine at corner k.
    fn corner_dot(&self, k: usize) -> f64 {
        dot(
            sub(self.p[(k + 1) % 3], self.p[k]),
            sub(self.p[(k + 2) % 3], self.p[k]),
        )
    }

    /// Half-cotangents of the angles at the three corners (0 when degenerate).
    fn half_cots(&self) -> [f64; 3] {
        if self.degenerate {
            return [0.0; 3];
        }
        let c = |k: usize| {
            let v = self.corner_dot(k) / (2.0 * self.dbl_a);
            if v.is_finite() {
                v
            } else {
                0.0
            }
        };
        [c(0), c(1), c(2)]
    }
}

/// Half-cotangent of the angle at each corner of each face.
///
/// Input: a mesh with #V vertices and #F faces. Output: #F by 3, entry `[f][k]`
/// = `cot(θ_k)/2`, θ_k the angle at corner k of face f, which is the weight
/// that face gives to the edge opposite corner k (the edge from corner k+1 to
/// corner k+2). Equals libigl `cotmatrix_entries`,
/// `(l1² + l2² − l0²)/(4·dblA)` (docs/algorithms.md §1.2), computed here as
/// `(e_a · e_b)/(2·|e_a × e_b|)`. Degenerate faces give `[0, 0, 0]`.
pub fn cotangent_entries(mesh: &TriMesh) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0; 3]; mesh.triangles.len()];
    for (f, t) in valid_faces(mesh) {
        out[f] = FaceGeom::new(mesh, t).half_cots();
    }
    out
}

/// Area of each face, #F (0 for faces with an out-of-range index).
pub fn face_areas(mesh: &TriMesh) -> Vec<f64> {
    let mut out = vec![0.0; mesh.triangles.len()];
    for (f, t) in valid_faces(mesh) {
        let g = FaceGeom::new(mesh, t);
        out[f] = if g.dbl_a.is_finite() {
            0.5 * g.dbl_a
        } else {
            0.0
        };
    }
    out
}

/// Cotangent weight of every unique edge.
///
/// Output: (a, b, w_ab) with a < b, sorted by (a, b), one entry per undirected
/// edge of the faces, `w_ab = ½(cot α + cot β)` summed over the (one or two,
/// or more on a non-manifold edge) faces containing the edge (Pinkall &
/// Polthier 1993; CGAL `Surface_mesh_deformation`; docs/algorithms.md §1.2). A
/// boundary edge gets the single term `½ cot α`.
///
/// `clamp_negative`: clamp each **edge** weight at 0 *after* summing its
/// half-edge terms, `w_ab = max(0, ½cot α + ½cot β)` — what CGAL's ARAP does
/// with its summed weights. A single negative half-edge term is kept when its
/// partner compensates it.
pub fn cotangent_weights(mesh: &TriMesh, clamp_negative: bool) -> Vec<(u32, u32, f64)> {
    let mut half: Vec<(u32, u32, f64)> = Vec::with_capacity(3 * mesh.triangles.len());
    for (_, t) in valid_faces(mesh) {
        let c = FaceGeom::new(mesh, t).half_cots();
        for k in 0..3 {
            let (i, j) = (t[(k + 1) % 3] as u32, t[(k + 2) % 3] as u32);
            if i != j {
                half.push((i.min(j), i.max(j), c[k]));
            }
        }
    }
    half.sort_unstable_by_key(|&(a, b, _)| (a, b));
    let mut out: Vec<(u32, u32, f64)> = Vec::with_capacity(half.len() / 2 + 1);
    for (a, b, w) in half {
        match out.last_mut() {
            Some(last) if last.0 == a && last.1 == b => last.2 += w,
            _ => out.push((a, b, w)),
        }
    }
    if clamp_negative {
        for e in &mut out {
            e.2 = e.2.max(0.0);
        }
    }
    out
}

/// The symmetric Laplacian of per-edge weights.
///
/// Input: #V and (a, b, w_ab) edges (as [`cotangent_weights`] returns; each
/// undirected edge once, a ≠ b, indices < #V). Output: #V by #V with
/// `L_ab = L_ba = w_ab`, `L_ii = −Σ_j w_ij`, and a structural diagonal entry
/// for every vertex (0 for isolated ones). Edges with an out-of-range index
/// or a == b are skipped.
pub fn laplacian_from_weights(n: usize, weights: &[(u32, u32, f64)]) -> SparseMatrix {
    let mut diag = vec![0.0; n];
    let mut trip = Vec::with_capacity(2 * weights.len() + n);
    for &(a, b, w) in weights {
        let (a, b) = (a as usize, b as usize);
        if a == b || a >= n || b >= n {
            continue;
        }
        trip.push(Triplet::new(a, b, w));
        trip.push(Triplet::new(b, a, w));
        diag[a] -= w;
        diag[b] -= w;
    }
    trip.extend(diag.iter().enumerate().map(|(i, &d)| Triplet::new(i, i, d)));
    build(n, n, &trip)
}

/// Cotangent Laplacian (libigl `cotmatrix` convention, docs/algorithms.md §1.2).
///
/// Input: a mesh with #V vertices. Output: #V by #V sparse, symmetric,
/// negative semidefinite, rows summing to 0: `L_ij = w_ij = ½(cot α_ij + cot β_ij)`,
/// `L_ii = −Σ_j w_ij`. With `clamp_negative` every edge weight is clamped at
/// 0 after summation (per edge, see [`cotangent_weights`]); `−L` stays PSD
/// either way for the unclamped case, and for the clamped case it is a
/// weighted graph Laplacian with non-negative weights.
pub fn cotangent_laplacian(mesh: &TriMesh, clamp_negative: bool) -> SparseMatrix {
    laplacian_from_weights(
        mesh.positions.len(),
        &cotangent_weights(mesh, clamp_negative),
    )
}

/// Unique undirected edges (a < b), sorted, of the valid faces.
fn unique_edges(mesh: &TriMesh) -> Vec<(u32, u32)> {
    let mut e: Vec<(u32, u32)> = Vec::with_capacity(3 * mesh.triangles.len());
    for (_, t) in valid_faces(mesh) {
        for k in 0..3 {
            let (i, j) = (t[k] as u32, t[(k + 1) % 3] as u32);
            if i != j {
                e.push((i.min(j), i.max(j)));
            }
        }
    }
    e.sort_unstable();
    e.dedup();
    e
}

/// Uniform (umbrella) Laplacian `L_u = I − D⁻¹A` (docs/algorithms.md §1.1; thesis
/// eq. 2.1; CSE 554 lecture).
///
/// Input: a mesh with #V vertices. Output: #V by #V sparse, **not**
/// symmetric: row i has 1 at i and `−1/d_i` at each of its d_i one-ring
/// neighbours, so rows sum to 0 and `(L_u p)_i = p_i − mean of the neighbours`.
/// Isolated or unreferenced vertices get a zero row (a structural 0 diagonal).
pub fn uniform_laplacian(mesh: &TriMesh) -> SparseMatrix {
    let n = mesh.positions.len();
    let edges = unique_edges(mesh);
    let mut degree = vec![0usize; n];
    for &(a, b) in &edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    let mut trip = Vec::with_capacity(2 * edges.len() + n);
    for &(a, b) in &edges {
        let (a, b) = (a as usize, b as usize);
        trip.push(Triplet::new(a, b, -1.0 / degree[a] as f64));
        trip.push(Triplet::new(b, a, -1.0 / degree[b] as f64));
    }
    trip.extend(
        degree
            .iter()
            .enumerate()
            .map(|(i, &d)| Triplet::new(i, i, if d > 0 { 1.0 } else { 0.0 })),
    );
    build(n, n, &trip)
}

/// Barycentric lumped mass: `M_ii = Σ_{f ∋ i} A_f / 3` (docs/algorithms.md §1.3).
/// Output: #V (0 for vertices in no face).
pub fn mass_barycentric(mesh: &TriMesh) -> Vec<f64> {
    let mut m = vec![0.0; mesh.positions.len()];
    let areas = face_areas(mesh);
    for (f, t) in valid_faces(mesh) {
        for &v in &t {
            m[v] += areas[f] / 3.0;
        }
    }
    m
}

/// Mixed Voronoi lumped mass (Meyer, Desbrun, Schröder & Barr 2003; libigl
/// `massmatrix_intrinsic` with `MASSMATRIX_TYPE_VORONOI`; docs/algorithms.md §1.3).
///
/// Per face (i, j, k): when no angle is obtuse,
/// `M_ii += ⅛(|p_i − p_j|² cot θ_k + |p_i − p_k|² cot θ_j)` (the Voronoi area
/// of the corner); when the angle at i is obtuse `M_ii += A_f/2`, when
/// another angle is obtuse `M_ii += A_f/4` (libigl's test: the cosine is
/// negative; a right angle uses the Voronoi form, which then equals it).
/// Output: #V, summing to the total area.
pub fn mass_voronoi(mesh: &TriMesh) -> Vec<f64> {
    let mut m = vec![0.0; mesh.positions.len()];
    for (_, t) in valid_faces(mesh) {
        let g = FaceGeom::new(mesh, t);
        let area = if g.dbl_a.is_finite() {
            0.5 * g.dbl_a
        } else {
            0.0
        };
        let obtuse = (0..3).find(|&k| g.corner_dot(k) < 0.0);
        match obtuse {
            Some(o) => {
                for k in 0..3 {
                    m[t[k]] += if k == o { area / 2.0 } else { area / 4.0 };
                }
            }
            None => {
                let c = g.half_cots();
                for k in 0..3 {
                    let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
                    let e1 = sub(g.p[k1], g.p[k]);
                    let e2 = sub(g.p[k2], g.p[k]);
                    // ⅛ l² cot = ¼ l² (cot/2).
                    m[t[k]] += 0.25 * (dot(e1, e1) * c[k2] + dot(e2, e2) * c[k1]);
                }
            }
        }
    }
    m
}

/// Gradient of piecewise-linear functions (libigl `grad` layout).
///
/// Input: a mesh with #V vertices and #F faces. Output: 3·#F by #V sparse
/// `G`, rows stacked by coordinate (`[G_x; G_y; G_z]`, row `d·#F + f`): for a
/// per-vertex function u (#V), `(G u)` holds the constant gradient of u on
/// each face. On face f, `∇φ_k = (n_f × e_k)/(2 A_f)` with `e_k = p_{k+2} −
/// p_{k+1}` the edge opposite corner k and n_f the unit normal (docs/algorithms.md
/// §1.2). Degenerate faces get zero rows. Identity (tested):
/// `L = −Gᵀ diag(A ⊗ 1₃) G` for the unclamped cotangent Laplacian.
pub fn gradient_operator(mesh: &TriMesh) -> SparseMatrix {
    let m = mesh.triangles.len();
    let mut trip = Vec::with_capacity(9 * m);
    for (f, t) in valid_faces(mesh) {
        let g = FaceGeom::new(mesh, t);
        if g.degenerate {
            continue;
        }
        let nrm = cross(sub(g.p[1], g.p[0]), sub(g.p[2], g.p[0]));
        let nrm = [nrm[0] / g.dbl_a, nrm[1] / g.dbl_a, nrm[2] / g.dbl_a];
        for (k, &vk) in t.iter().enumerate() {
            let e = sub(g.p[(k + 2) % 3], g.p[(k + 1) % 3]);
            let gr = cross(nrm, e);
            for (d, &gd) in gr.iter().enumerate() {
                let v = gd / g.dbl_a;
                if v.is_finite() {
                    trip.push(Triplet::new(d * m + f, vk, v));
                }
            }
        }
    }
    build(3 * m, mesh.positions.len(), &trip)
}

/// Assemble triplets whose indices were checked in range by construction.
fn build(nrows: usize, ncols: usize, trip: &[Triplet<usize, usize, f64>]) -> SparseMatrix {
    // Indices are in range by construction, so the only failure is allocation,
    // which aborts elsewhere in Rust too.
    sparse_from_triplets(nrows, ncols, trip).expect("triplet indices are in range by construction")
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// Deterministic pseudo-random numbers in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// An nx by ny grid on [0,1]², lifted to a bumpy surface and jittered.
    fn noisy_grid(nx: usize, ny: usize, seed: u64) -> TriMesh {
        let mut rng = Rng(seed);
        let mut p = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (i as f64 / (nx - 1) as f64, j as f64 / (ny - 1) as f64);
                let jx = 0.2 / nx as f64 * rng.next();
                let jy = 0.2 / ny as f64 * rng.next();
                let z = 0.3 * (3.0 * x).sin() * (2.0 * y).cos() + 0.02 * rng.next();
                p.push([x + jx, y + jy, z]);
            }
        }
        let mut t = Vec::new();
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let a = (j * nx + i) as u32;
                let (b, c, d) = (a + 1, a + nx as u32, a + nx as u32 + 1);
                if (i + j) % 2 == 0 {
                    t.push([a, b, d]);
                    t.push([a, d, c]);
                } else {
                    t.push([a, b, c]);
                    t.push([b, d, c]);
                }
            }
        }
        TriMesh::new(p, t).unwrap()
    }

    fn dense(a: &SparseMatrix) -> Mat<f64> {
        a.as_ref().to_dense()
    }

    fn row_sums(a: &SparseMatrix) -> Vec<f64> {
        let d = dense(a);
        (0..d.nrows())
            .map(|i| (0..d.ncols()).map(|j| d[(i, j)]).sum())
            .collect()
    }

    fn tri(p: [[f64; 3]; 3]) -> TriMesh {
        TriMesh::new(p.to_vec(), vec![[0, 1, 2]]).unwrap()
    }

    #[test]
    fn laplacians_annihilate_constants() {
        let mesh = noisy_grid(7, 6, 3);
        for l in [
            cotangent_laplacian(&mesh, false),
            cotangent_laplacian(&mesh, true),
        ] {
            let s = row_sums(&l);
            assert!(s.iter().all(|x| x.abs() < 1e-12), "{s:?}");
        }
        let s = row_sums(&uniform_laplacian(&mesh));
        assert!(s.iter().all(|x| x.abs() < 1e-12));
    }

    #[test]
    fn cot_laplacian_symmetric_negative_semidefinite() {
        let mesh = noisy_grid(8, 7, 11);
        let l = dense(&cotangent_laplacian(&mesh, false));
        let n = l.nrows();
        for i in 0..n {
            for j in 0..n {
                assert!((l[(i, j)] - l[(j, i)]).abs() < 1e-14);
            }
        }
        let mut rng = Rng(5);
        for _ in 0..20 {
            let x: Vec<f64> = (0..n).map(|_| rng.next()).collect();
            let mut q = 0.0;
            for i in 0..n {
                for j in 0..n {
                    q -= x[i] * l[(i, j)] * x[j];
                }
            }
            assert!(q >= -1e-12, "xᵀ(−L)x = {q}");
            assert!(q > 1e-6, "a random vector is not in the null space");
        }
        // The constant vector is in the null space (row sums, above) and -L is
        // positive on the non-constant vector x = coordinate.
        let xs: Vec<f64> = mesh.positions.iter().map(|p| p[0]).collect();
        let mut q = 0.0;
        for i in 0..n {
            for j in 0..n {
                q -= xs[i] * l[(i, j)] * xs[j];
            }
        }
        assert!(q > 0.0);
    }

    #[test]
    fn uniform_laplacian_rows() {
        let mesh = noisy_grid(4, 4, 1);
        let l = dense(&uniform_laplacian(&mesh));
        // Vertex 5 is interior on a 4x4 grid; count its neighbours.
        let edges = unique_edges(&mesh);
        for v in 0..16usize {
            let nb: Vec<usize> = edges
                .iter()
                .filter_map(|&(a, b)| {
                    if a as usize == v {
                        Some(b as usize)
                    } else if b as usize == v {
                        Some(a as usize)
                    } else {
                        None
                    }
                })
                .collect();
            assert_eq!(l[(v, v)], 1.0);
            for &j in &nb {
                assert!((l[(v, j)] + 1.0 / nb.len() as f64).abs() < 1e-15);
            }
        }
        assert!((0..16).any(|i| (0..16).any(|j| (l[(i, j)] - l[(j, i)]).abs() > 1e-3)));
    }

    #[test]
    fn isolated_vertex_gets_zero_row() {
        let mut mesh = noisy_grid(3, 3, 2);
        mesh.positions.push([5.0, 5.0, 5.0]);
        let n = mesh.positions.len();
        for l in [uniform_laplacian(&mesh), cotangent_laplacian(&mesh, false)] {
            let d = dense(&l);
            assert_eq!(d.nrows(), n);
            assert!((0..n).all(|j| d[(n - 1, j)] == 0.0 && d[(j, n - 1)] == 0.0));
        }
        assert_eq!(mass_voronoi(&mesh)[n - 1], 0.0);
    }

    #[test]
    fn cot_equals_minus_gradient_gram() {
        let mesh = noisy_grid(6, 5, 9);
        let g = dense(&gradient_operator(&mesh));
        let a = face_areas(&mesh);
        let m = mesh.triangles.len();
        let n = mesh.positions.len();
        assert_eq!((g.nrows(), g.ncols()), (3 * m, n));
        let l = dense(&cotangent_laplacian(&mesh, false));
        for i in 0..n {
            for j in 0..n {
                let mut s = 0.0;
                for r in 0..3 * m {
                    s += g[(r, i)] * a[r % m] * g[(r, j)];
                }
                assert!(
                    (l[(i, j)] + s).abs() < 1e-12,
                    "({i},{j}): {} vs {}",
                    l[(i, j)],
                    -s
                );
            }
        }
        // The gradient of a linear function x ↦ c·x restricted to a planar face is exact.
        let flat = tri([[0.0, 0.0, 0.0], [2.0, 0.1, 0.0], [0.3, 1.5, 0.0]]);
        let gf = dense(&gradient_operator(&flat));
        let u: Vec<f64> = flat
            .positions
            .iter()
            .map(|p| 3.0 * p[0] - 2.0 * p[1])
            .collect();
        let grad: Vec<f64> = (0..3)
            .map(|d| (0..3).map(|v| gf[(d, v)] * u[v]).sum())
            .collect();
        assert!(
            (grad[0] - 3.0).abs() < 1e-12 && (grad[1] + 2.0).abs() < 1e-12 && grad[2].abs() < 1e-12
        );
    }

    #[test]
    fn cot_entries_known_values_and_weights() {
        // Right isosceles triangle: angles 90°, 45°, 45° → half-cots 0, ½, ½.
        let m = tri([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        let c = cotangent_entries(&m)[0];
        assert!(c[0].abs() < 1e-15 && (c[1] - 0.5).abs() < 1e-15 && (c[2] - 0.5).abs() < 1e-15);
        // libigl formula (l1² + l2² − l0²)/(4·dblA) on a scalene triangle.
        let s = tri([[0.0, 0.0, 0.0], [3.0, 0.2, 0.5], [1.0, 2.0, -0.3]]);
        let c = cotangent_entries(&s)[0];
        let l2 = |a: usize, b: usize| {
            let e = sub(s.positions[a], s.positions[b]);
            dot(e, e)
        };
        let l = [l2(1, 2), l2(2, 0), l2(0, 1)];
        let dbl_a = 2.0 * face_areas(&s)[0];
        for k in 0..3 {
            let want = (l[(k + 1) % 3] + l[(k + 2) % 3] - l[k]) / (4.0 * dbl_a);
            assert!((c[k] - want).abs() < 1e-14);
        }
        // Two triangles sharing an edge with an obtuse opposite pair → a negative
        // summed weight, clamped per edge to exactly 0.
        let kite = TriMesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.5, 0.1, 0.0],
                [0.5, -0.1, 0.0],
            ],
            vec![[0, 1, 2], [1, 0, 3]],
        )
        .unwrap();
        let w = cotangent_weights(&kite, false);
        let shared = w.iter().find(|e| (e.0, e.1) == (0, 1)).unwrap().2;
        assert!(shared < 0.0);
        let wc = cotangent_weights(&kite, true);
        assert_eq!(wc.iter().find(|e| (e.0, e.1) == (0, 1)).unwrap().2, 0.0);
        assert_eq!(w.len(), 5);
        assert!(w.windows(2).all(|p| (p[0].0, p[0].1) < (p[1].0, p[1].1)));
    }

    #[test]
    fn voronoi_mass() {
        let mesh = noisy_grid(7, 5, 4);
        let total: f64 = face_areas(&mesh).iter().sum();
        let mv: f64 = mass_voronoi(&mesh).iter().sum();
        let mb: f64 = mass_barycentric(&mesh).iter().sum();
        assert!((mv - total).abs() < 1e-12 && (mb - total).abs() < 1e-12);

        let h = 3f64.sqrt() / 2.0;
        let eq = tri([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0]]);
        let a = face_areas(&eq)[0];
        for m in mass_voronoi(&eq) {
            assert!((m - a / 3.0).abs() < 1e-15);
        }
        // Obtuse at corner 2.
        let ob = tri([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.3, 0.0]]);
        let a = face_areas(&ob)[0];
        let m = mass_voronoi(&ob);
        assert!((m[2] - a / 2.0).abs() < 1e-15);
        assert!((m[0] - a / 4.0).abs() < 1e-15 && (m[1] - a / 4.0).abs() < 1e-15);
        // Acute scalene: the cot formula equals the circumcentre construction.
        let ac = tri([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.4, 0.9, 0.0]]);
        let m = mass_voronoi(&ac);
        // Circumcentre of the triangle in the plane z = 0.
        let (bx, cx, cy) = (1.0f64, 0.4f64, 0.9f64);
        let d = 2.0 * (bx * cy);
        let ux = (cy * bx * bx) / d;
        let uy = (bx * (cx * cx + cy * cy) - cx * bx * bx) / d;
        // Corner 0's Voronoi region: quadrilateral (p0, mid01, circumcentre, mid02).
        let q = [[0.0, 0.0], [0.5, 0.0], [ux, uy], [0.2, 0.45]];
        let area0 = 0.5
            * (0..4)
                .map(|i| q[i][0] * q[(i + 1) % 4][1] - q[(i + 1) % 4][0] * q[i][1])
                .sum::<f64>()
                .abs();
        assert!((m[0] - area0).abs() < 1e-15, "{} vs {area0}", m[0]);
    }

    #[test]
    fn degenerate_faces_are_finite() {
        // Collinear corners, a repeated vertex and a point triangle.
        let mesh = TriMesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 1, 3], [3, 3, 1], [2, 2, 2]],
        )
        .unwrap();
        let c = cotangent_entries(&mesh);
        assert_eq!(c[0], [0.0; 3]);
        assert_eq!(c[2], [0.0; 3]);
        assert_eq!(c[3], [0.0; 3]);
        assert!(c.iter().flatten().all(|x| x.is_finite()));
        for l in [
            cotangent_laplacian(&mesh, false),
            uniform_laplacian(&mesh),
            gradient_operator(&mesh),
        ] {
            assert!(l.val().iter().all(|x| x.is_finite()));
        }
        assert!(mass_voronoi(&mesh).iter().all(|x| x.is_finite()));
        let s = row_sums(&cotangent_laplacian(&mesh, false));
        assert!(s.iter().all(|x| x.abs() < 1e-12));
        // A hand-built mesh with an out-of-range index does not panic.
        let bad = TriMesh {
            positions: vec![[0.0; 3]; 2],
            triangles: vec![[0, 1, 7]],
        };
        assert_eq!(cotangent_laplacian(&bad, false).nrows(), 2);
        assert_eq!(gradient_operator(&bad).nrows(), 3);
    }
}
