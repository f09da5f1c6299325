//! Laplacian surface editing with cotangent weights on real meshes with many
//! obtuse triangles (docs/algorithms.md §3.6): negative cotangent weights do
//! not make the system indefinite (knight, a closed manifold), and Suzanne's
//! eyes, welded to the head at one vertex each, are parts of their own that
//! need their own constraints, with either weighting.

use std::collections::HashMap;

use deformd::deform::lse::Lse;
use deformd::deform::operators::cotangent_weights;
use std::sync::Arc;

use deformd::deform::follow::NEIGHBOURS;
use deformd::deform::{
    Constraints, Deformer, FreeParts, Layout, Method, Params, PreparedMethod, Weights,
};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::{Connectivity, Topology, TriMesh};
use nalgebra::{DMatrix, Matrix3, Vector3};

mod oracle;
use oracle::{diag, max_err};

fn load(name: &str) -> TriMesh {
    let path = format!(
        "{}/tests/data/meshes/{name}.obj",
        env!("CARGO_MANIFEST_DIR")
    );
    let s = read_obj(&std::fs::read(path).unwrap()).unwrap();
    TriMesh::new(s.positions, s.triangles).unwrap()
}

/// Eigenvalues of the dense `MᵀM`, ascending by absolute value.
fn spectrum(lse: &Lse) -> Vec<f64> {
    let q = lse.normal_matrix().unwrap();
    let n = q.ncols();
    let mut d = DMatrix::<f64>::zeros(n, n);
    for c in 0..n {
        for (&r, &v) in q.row_idx_of_col_raw(c).iter().zip(q.val_of_col(c)) {
            d[(r, c)] += v;
        }
    }
    let mut ev: Vec<f64> = d.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    ev
}

/// Eigenvalues of `MᵀM` at round-off level. The entries are O(1) (uniform)
/// to O(10²) (cotangent); the null directions come out below 3e-14 and the
/// smallest true eigenvalues above 6e-12 on both meshes.
fn null_dimension(lse: &Lse) -> usize {
    spectrum(lse).iter().take_while(|x| x.abs() < 1e-13).count()
}

/// Three non-collinear vertices of `set`: the first, the farthest from it,
/// the farthest from the line through both.
fn three_spread(p: &[[f64; 3]], set: &[u32]) -> [u32; 3] {
    let v = |i: u32| Vector3::from(p[i as usize]);
    let a = set[0];
    let far =
        |f: &dyn Fn(u32) -> f64| *set.iter().max_by(|&&x, &&y| f(x).total_cmp(&f(y))).unwrap();
    let b = far(&|x| (v(x) - v(a)).norm());
    let ab = (v(b) - v(a)).normalize();
    let c = far(&|x| (v(x) - v(a)).cross(&ab).norm());
    assert!((v(c) - v(a)).cross(&ab).norm() > 1e-3 * diag(p));
    [a, b, c]
}

/// The linearised similarity of docs/algorithms.md §3 test 4.
fn similarity(p: [f64; 3]) -> [f64; 3] {
    let m = Matrix3::identity() * 1.2 + Vector3::new(0.05, -0.1, 0.2).cross_matrix();
    let q = m * Vector3::from(p) + Vector3::new(0.1, -0.2, 0.3);
    [q[0], q[1], q[2]]
}

/// Solve with every vertex of `held` a hard handle at `similarity(p)`, and
/// check that the whole mesh is the similarity image to `tol` of its diagonal.
fn check_similarity(mesh: &TriMesh, topo: &Topology, weights: Weights, held: &[u32], tol: f64) {
    let c = Constraints {
        handles: held
            .iter()
            .map(|&i| (i, similarity(mesh.positions[i as usize])))
            .collect(),
        ..Default::default()
    };
    let layout = Layout::resolve(&mesh.positions, topo, &c).unwrap();
    let mut lse = Lse::new(mesh, topo, weights);
    lse.prepare(&layout)
        .unwrap_or_else(|e| panic!("{weights:?}: {e}"));
    let s = lse.solve(&layout, &mesh.positions, 1, 0.0).unwrap();
    let target: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| similarity(p)).collect();
    let err = max_err(&s.positions, &target);
    assert!(err < tol * diag(&target), "{weights:?}: {err}");
}

/// Knight: a closed manifold (502 vertices) with 137 negative cotangent
/// edge weights. `MᵀM` stays positive semidefinite with exactly the seven
/// similarity null directions, and three non-collinear vertices pin it.
#[test]
fn negative_cotangent_weights_keep_the_system_definite() {
    let mesh = load("knight");
    let topo = Topology::build(&mesh);
    assert!(topo.is_closed());
    let negative = cotangent_weights(&mesh, false)
        .iter()
        .filter(|e| e.2 < 0.0)
        .count();
    assert_eq!(negative, 137);
    let all: Vec<u32> = (0..mesh.positions.len() as u32).collect();
    let three = three_spread(&mesh.positions, &all);
    for w in [Weights::Uniform, Weights::Cotangent] {
        let lse = Lse::new(&mesh, &topo, w);
        let ev = spectrum(&lse);
        assert!(ev[0] > -1e-13, "{w:?}: {}", ev[0]);
        assert_eq!(null_dimension(&lse), 7, "{w:?}");
        // Three handles only: the smallest free eigenvalue is about 1e-9
        // against a largest of 2 (uniform) to 270 (cotangent), so round-off
        // reaches about 1e-8 of the diagonal.
        check_similarity(&mesh, &topo, w, &three, 1e-6);
    }
}

/// Faces glued along edges: the parts of a surface when pieces that touch at
/// a single vertex count apart. Returns the vertices of each part, largest first.
fn edge_connected_parts(mesh: &TriMesh) -> Vec<Vec<u32>> {
    let nf = mesh.triangles.len();
    let mut parent: Vec<usize> = (0..nf).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut by_edge: HashMap<(u32, u32), usize> = HashMap::new();
    for (f, t) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
            if let Some(&g) = by_edge.get(&(a, b)) {
                let (rf, rg) = (find(&mut parent, f), find(&mut parent, g));
                parent[rf] = rg;
            } else {
                by_edge.insert((a, b), f);
            }
        }
    }
    let mut parts: HashMap<usize, Vec<u32>> = HashMap::new();
    for (f, t) in mesh.triangles.iter().enumerate() {
        let r = find(&mut parent, f);
        parts.entry(r).or_default().extend(t);
    }
    let mut out: Vec<Vec<u32>> = parts
        .into_values()
        .map(|mut v| {
            v.sort_unstable();
            v.dedup();
            v
        })
        .collect();
    out.sort_by_key(|v| std::cmp::Reverse(v.len()));
    out
}

/// Suzanne (tests/data/meshes/suzanne.obj, welded): one connected component,
/// but each eye touches the head at a single vertex. Rotating an eye about
/// that vertex changes only that vertex's row of `M` (3 equations against
/// 4 parameters: rotation and scale), so `MᵀM` has one null direction per
/// eye beyond the seven similarities, with uniform and cotangent weights
/// alike. With three non-collinear constrained vertices on each of the
/// three parts, both weightings solve and reproduce a similarity exactly.
#[test]
fn suzanne_eyes_need_their_own_constraints() {
    let mesh = load("suzanne");
    let topo = Topology::build(&mesh);
    assert_eq!(mesh.positions.len(), 505);
    assert_eq!(topo.component_count(), 1);
    assert!(cotangent_weights(&mesh, false).iter().any(|e| e.2 < 0.0));
    let parts = edge_connected_parts(&mesh);
    let sizes: Vec<usize> = parts.iter().map(Vec::len).collect();
    assert_eq!(sizes.len(), 3, "{sizes:?}");
    // Each eye shares exactly one vertex with the head.
    for eye in &parts[1..] {
        let shared = eye
            .iter()
            .filter(|v| parts[0].binary_search(v).is_ok())
            .count();
        assert_eq!(shared, 1);
    }
    // The topology's pieces are these parts, each shared vertex in the head.
    assert_eq!(topo.part_count(Connectivity::Edge), 3);
    for (k, part) in parts.iter().enumerate() {
        let own: Vec<u32> = (0..mesh.positions.len() as u32)
            .filter(|&v| {
                topo.part_of(Connectivity::Edge, v as usize)
                    == topo.part_of(Connectivity::Edge, part[1] as usize)
            })
            .collect();
        assert_eq!(own.len(), if k == 0 { part.len() } else { part.len() - 1 });
    }
    for w in [Weights::Uniform, Weights::Cotangent] {
        let lse = Lse::new(&mesh, &topo, w);
        let ev = spectrum(&lse);
        assert!(ev[0] > -1e-13, "{w:?}: {}", ev[0]);
        assert_eq!(null_dimension(&lse), 9, "{w:?}");
        let held: Vec<u32> = parts
            .iter()
            .flat_map(|p| three_spread(&mesh.positions, p))
            .collect();
        check_similarity(&mesh, &topo, w, &held, 1e-9);
    }
}

/// The reported failure: lse on Suzanne with anchors and a handle on the head
/// only. A `Deformer` takes pieces joined at one vertex as parts of their own
/// (docs/algorithms.md §3.6): the eyes, which nothing holds, are eliminated
/// in the solve and then follow the head (§1.5), so every request solves
/// with either weighting; with `free_parts: rest` they stay at rest.
#[test]
fn suzanne_solves_with_the_head_held_and_the_eyes_follow() {
    let mesh = Arc::new(load("suzanne"));
    let topo = Arc::new(Topology::build(&mesh));
    let rest = &mesh.positions;
    let piece = |k: usize| -> Vec<u32> {
        (0..rest.len() as u32)
            .filter(|&v| topo.part_of(Connectivity::Edge, v as usize) == Some(k))
            .collect()
    };
    let head = (0..3).max_by_key(|&k| piece(k).len()).unwrap();
    let head_vertices = piece(head);
    let eyes: Vec<Vec<usize>> = (0..3)
        .filter(|&k| k != head)
        .map(|k| piece(k).into_iter().map(|v| v as usize).collect())
        .collect();
    assert_eq!(eyes.len(), 2);
    // Anchor the head's left fifth (in x, the left ear), lift its right fifth.
    let xs: Vec<f64> = head_vertices.iter().map(|&v| rest[v as usize][0]).collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
            (a.min(y), b.max(y))
        });
    let d = diag(rest);
    let mut anchors = Vec::new();
    let mut handles = Vec::new();
    for &v in &head_vertices {
        let p = rest[v as usize];
        if p[0] < lo + 0.2 * (hi - lo) {
            anchors.push(v);
        } else if p[0] > hi - 0.2 * (hi - lo) {
            handles.push((v, [p[0], p[1] + 0.1 * d, p[2] + 0.02 * d]));
        }
    }
    let mean_disp = |x: &[[f64; 3]], set: &[usize]| {
        set.iter()
            .map(|&v| Vector3::from(x[v]) - Vector3::from(rest[v]))
            .sum::<Vector3<f64>>()
            / set.len() as f64
    };
    for w in [Weights::Uniform, Weights::Cotangent] {
        for free_parts in [FreeParts::Follow, FreeParts::Rest] {
            let params = Params {
                method: Method::Lse,
                weights: w,
                ..Default::default()
            };
            let mut deformer = Deformer::new(mesh.clone(), topo.clone(), params);
            let c = Constraints {
                anchors: anchors.clone(),
                handles: handles.clone(),
                free_parts,
                ..Default::default()
            };
            let out = deformer
                .deform(&c)
                .unwrap_or_else(|e| panic!("{w:?} {free_parts:?}: {e}"));
            let x = &out.solution.positions;
            assert!(x.iter().flatten().all(|c| c.is_finite()));
            assert!(out.max_constraint_error < 1e-9 * d, "{w:?}: handles met");
            let mut checked = 0;
            for eye in &eyes {
                let moved = mean_disp(x, eye);
                if free_parts == FreeParts::Rest {
                    assert_eq!(moved.norm(), 0.0, "{w:?}: eye at rest");
                    continue;
                }
                // The head vertices nearest to the eye.
                let dist = |h: u32| {
                    eye.iter()
                        .map(|&c| (Vector3::from(rest[h as usize]) - Vector3::from(rest[c])).norm())
                        .fold(f64::INFINITY, f64::min)
                };
                let mut near: Vec<(f64, usize)> = head_vertices
                    .iter()
                    .map(|&h| (dist(h), h as usize))
                    .collect();
                near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let near: Vec<usize> = near.iter().take(NEIGHBOURS).map(|n| n.1).collect();
                let around = mean_disp(x, &near);
                // Checked where the head moves by more than 1 % of the diagonal.
                if around.norm() > 0.01 * d {
                    checked += 1;
                    assert!(
                        (moved - around).norm() <= 0.5 * around.norm(),
                        "{w:?}: eye moved {moved} against {around} around it"
                    );
                }
            }
            if free_parts == FreeParts::Follow {
                assert!(checked >= 1, "{w:?}: an eye where the head moves");
            }
        }
    }
}
