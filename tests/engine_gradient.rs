//! The deformation-gradient method in Poisson form and its rotation field
//! (docs/algorithms.md §5): the tests of §5 on the bumpy strip of
//! `tests/oracle/numpy/t4_defgrad.py`, the Sumner–Popović fourth-vertex
//! formulation (both frames) written here as a dense oracle, the §5.5 depth
//! gauge, anchor rotations and harmonic blending, the §13 invariance row, and
//! a rotated transform handle on spot.

use std::sync::Arc;

use deformd::deform::anchor_rotation::{
    anchor_facet, anchor_rotation, augmented_sketch_normal, sketch_anchor,
};
use deformd::deform::gradient::Gradient;
use deformd::deform::operators::face_areas;
use deformd::deform::rotation_field::{
    blend_rotations, rotation_log, transform_rotation, RotationField,
};
use deformd::deform::{
    Constraints, Deformer, Layout, Method, Params, PreparedMethod, Projection, Weight,
};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::{Topology, TriMesh};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Unit, Vector3};

mod oracle;

/// Deterministic pseudo-random numbers in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn unit(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(self.next(), self.next(), self.next());
            if v.norm() > 0.1 {
                return v.normalize();
            }
        }
    }
}

/// `grid(12, 4, 6.0, 2.0, 0.2)` of `t4_defgrad.py`: 65 vertices, 96 faces.
fn strip() -> TriMesh {
    oracle::grid(12, 4, 6.0, 2.0, 0.2)
}

/// The oracle's handles: x < 0.3 or x > 5.7 (the two end columns).
fn strip_handles(mesh: &TriMesh) -> Vec<u32> {
    (0..mesh.positions.len() as u32)
        .filter(|&v| !(0.3..=5.7).contains(&mesh.positions[v as usize][0]))
        .collect()
}

fn rot(axis: [f64; 3], angle: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), angle).into_inner()
}

fn apply(r: &Matrix3<f64>, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let q = r * Vector3::from(p) + Vector3::from(t);
    [q.x, q.y, q.z]
}

/// Per-face targets `Rx(0.3 sin f) (I + 0.1 noise)` as in `t4_defgrad.py`.
fn random_targets(m: usize, seed: u64) -> Vec<Matrix3<f64>> {
    let mut rng = Rng(seed);
    (0..m)
        .map(|f| {
            let noise = Matrix3::from_fn(|_, _| 0.1 * rng.next());
            rot([1.0, 0.0, 0.0], 0.3 * (f as f64).sin()) * (Matrix3::identity() + noise)
        })
        .collect()
}

fn gradient_on(mesh: &TriMesh) -> Gradient {
    Gradient::new(mesh, &Topology::build(mesh))
}

/// Prepare and solve `c` through the `PreparedMethod` interface.
fn solve(g: &mut Gradient, mesh: &TriMesh, c: &Constraints) -> Vec<[f64; 3]> {
    let layout = Layout::resolve(&mesh.positions, &Topology::build(mesh), c).unwrap();
    g.prepare(&layout).unwrap();
    let s = g.solve(&layout, &mesh.positions, 1, 0.0).unwrap();
    assert!(s.positions.iter().flatten().all(|x| x.is_finite()));
    s.positions
}

fn handles(mesh: &TriMesh, vs: &[u32], f: impl Fn([f64; 3]) -> [f64; 3]) -> Vec<(u32, [f64; 3])> {
    vs.iter()
        .map(|&v| (v, f(mesh.positions[v as usize])))
        .collect()
}

fn hard(h: Vec<(u32, [f64; 3])>) -> Constraints {
    Constraints {
        handles: h,
        ..Default::default()
    }
}

fn soft(h: Vec<(u32, [f64; 3])>, w: f64) -> Constraints {
    Constraints {
        handles: h,
        handle_weight: Weight::new(w),
        ..Default::default()
    }
}

/// Projection constraints in the xz plane view (depth along y) pulling the
/// handles' x and z towards their targets with weight `w`.
fn xz_projection(h: &[(u32, [f64; 3])], w: f64) -> Projection {
    Projection {
        axes: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
        origin: [0.0; 3],
        points: h
            .iter()
            .map(|&(v, t)| (v, [t[0], t[2]], Weight::new(w).unwrap()))
            .collect(),
    }
}

/// Which 3×3 rest frame the fourth-vertex oracle uses.
#[derive(Clone, Copy)]
enum Frame4 {
    /// Sumner & Popović: `(v2 − v1, v3 − v1, v4 − v1)`.
    Sumner,
    /// Thesis eq. 4.2/4.3: `(v4 − v1, v4 − v2, v4 − v3)`.
    Thesis,
}

/// The fourth-vertex formulation, solved densely (docs/algorithms.md §5.1–5.2;
/// `t4_defgrad.py`'s `solve`): per coordinate d, unknowns the #V vertices and
/// the #F fourth vertices, rows `√ψ_f (Ṽ_f V_f⁻¹)[d, k] = √ψ_f T_f[d, k]`,
/// soft positional rows `√β (x_h − c_h)` on the coordinates in `coords`, and
/// `√reg (x_v − rest_v)` on the other coordinates. Returns #V by 3.
#[allow(clippy::too_many_arguments)]
fn fourth_vertex_oracle(
    mesh: &TriMesh,
    targets: &[Matrix3<f64>],
    psi: &[f64],
    frame: Frame4,
    handles: &[(u32, [f64; 3])],
    beta: f64,
    coords: &[usize],
    reg: f64,
) -> Vec<[f64; 3]> {
    let p = |i: u32| Vector3::from(mesh.positions[i as usize]);
    let n = mesh.positions.len();
    let m = mesh.triangles.len();
    let u = n + m;
    let mut out = vec![[0.0; 3]; n];
    for d in 0..3 {
        let mut rows: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
        for (f, t) in mesh.triangles.iter().enumerate() {
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let cr = (b - a).cross(&(c - a));
            let v4 = a + cr / cr.norm().sqrt();
            let q = n + f;
            let (cols, vm) = match frame {
                Frame4::Sumner => (
                    [
                        (t[1] as usize, t[0] as usize),
                        (t[2] as usize, t[0] as usize),
                        (q, t[0] as usize),
                    ],
                    Matrix3::from_columns(&[b - a, c - a, v4 - a]),
                ),
                Frame4::Thesis => (
                    [(q, t[0] as usize), (q, t[1] as usize), (q, t[2] as usize)],
                    Matrix3::from_columns(&[v4 - a, v4 - b, v4 - c]),
                ),
            };
            let vi = vm.try_inverse().unwrap();
            let w = psi[f].sqrt();
            for k in 0..3 {
                let entries = (0..3)
                    .flat_map(|j| {
                        let (plus, minus) = cols[j];
                        [(plus, w * vi[(j, k)]), (minus, -w * vi[(j, k)])]
                    })
                    .collect();
                rows.push((entries, w * targets[f][(d, k)]));
            }
        }
        if coords.contains(&d) {
            for &(v, c) in handles {
                rows.push((vec![(v as usize, beta.sqrt())], beta.sqrt() * c[d]));
            }
        } else if reg > 0.0 {
            for v in 0..n {
                rows.push((vec![(v, reg.sqrt())], reg.sqrt() * mesh.positions[v][d]));
            }
        }
        let mut ata = DMatrix::<f64>::zeros(u, u);
        let mut atb = DVector::<f64>::zeros(u);
        for (entries, rhs) in &rows {
            for &(i, a) in entries {
                atb[i] += a * rhs;
                for &(j, b) in entries {
                    ata[(i, j)] += a * b;
                }
            }
        }
        let x = ata
            .cholesky()
            .expect("the oracle system is SPD")
            .solve(&atb);
        for v in 0..n {
            out[v][d] = x[v];
        }
    }
    out
}

// §5 test 1 and the §13 row "zero displacement → rest".
#[test]
fn identity_targets_and_rest_handles_give_rest() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let tol = 1e-9 * oracle::diag(&mesh.positions);
    let mut g = gradient_on(&mesh);
    for c in [
        hard(handles(&mesh, &h, |p| p)),
        soft(handles(&mesh, &h, |p| p), 1.0),
    ] {
        let x = solve(&mut g, &mesh, &c);
        assert!(oracle::max_err(&x, &mesh.positions) < tol);
    }
    // Through the Deformer (the `build_method` arm).
    let mut d = Deformer::new(
        Arc::new(mesh.clone()),
        Arc::new(Topology::build(&mesh)),
        Params {
            method: Method::Gradient,
            ..Params::default()
        },
    );
    let out = d.deform(&hard(handles(&mesh, &h, |p| p))).unwrap();
    assert!(oracle::max_err(&out.solution.positions, &mesh.positions) < tol);
    assert!(
        out.solution.energy.unwrap() < 1e-20,
        "{:?}",
        out.solution.energy
    );
}

// §5 test 2: T_f = R everywhere, handles at R p + t → R V + t.
#[test]
fn rotated_targets_and_rigid_handles_give_the_rigid_motion() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let r = rot([1.0, 0.0, 0.0], 1.1);
    let t = [2.0, 3.0, -1.0];
    let want: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| apply(&r, t, p)).collect();
    let tol = 1e-9 * oracle::diag(&mesh.positions);
    let mut g = gradient_on(&mesh);
    g.set_face_targets(&vec![r; mesh.triangles.len()]).unwrap();
    for c in [
        hard(handles(&mesh, &h, |p| apply(&r, t, p))),
        soft(handles(&mesh, &h, |p| apply(&r, t, p)), 1.0),
    ] {
        let x = solve(&mut g, &mesh, &c);
        let e = oracle::max_err(&x, &want);
        assert!(e < tol, "{e}");
    }
    // Identity targets with the same handles do not give the rigid motion.
    g.set_face_targets(&vec![Matrix3::identity(); mesh.triangles.len()])
        .unwrap();
    let x = solve(
        &mut g,
        &mesh,
        &hard(handles(&mesh, &h, |p| apply(&r, t, p))),
    );
    assert!(oracle::max_err(&x, &want) > 0.1);
}

// §5 test 3 and the §13 row "translation → exact".
#[test]
fn translated_handles_give_the_exact_translation() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let t = [2.0, 3.0, -1.0];
    let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
    let want: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| moved(p)).collect();
    let tol = 1e-9 * oracle::diag(&mesh.positions);
    let mut g = gradient_on(&mesh);
    for c in [
        soft(handles(&mesh, &h, moved), 0.01),
        hard(handles(&mesh, &h, moved)),
    ] {
        let x = solve(&mut g, &mesh, &c);
        assert!(oracle::max_err(&x, &want) < tol);
    }
    let mut d = Deformer::new(
        Arc::new(mesh.clone()),
        Arc::new(Topology::build(&mesh)),
        Params {
            method: Method::Gradient,
            ..Params::default()
        },
    );
    let out = d.deform(&hard(handles(&mesh, &h, moved))).unwrap();
    assert!(oracle::max_err(&out.solution.positions, &want) < tol);
    assert_eq!(out.max_constraint_error, 0.0);
}

// §5 test 4: the thesis frame and the Sumner frame give the same solution.
#[test]
fn thesis_frame_equals_sumner_frame() {
    let mesh = strip();
    let h = handles(&mesh, &strip_handles(&mesh), |p| p);
    let tr = random_targets(mesh.triangles.len(), 3);
    let ones = vec![1.0; mesh.triangles.len()];
    let all = [0, 1, 2];
    let a = fourth_vertex_oracle(&mesh, &tr, &ones, Frame4::Sumner, &h, 5.0, &all, 0.0);
    let b = fourth_vertex_oracle(&mesh, &tr, &ones, Frame4::Thesis, &h, 5.0, &all, 0.0);
    let e = oracle::max_err(&a, &b);
    assert!(e < 1e-10, "{e}");
    // The targets matter: the solution is not the rest mesh.
    assert!(oracle::max_err(&a, &mesh.positions) > 1e-2);
}

// §5 test 5: the fourth-vertex formulation equals the Poisson form, ψ = area and ψ = 1.
#[test]
fn fourth_vertex_formulation_equals_poisson_form() {
    let mesh = strip();
    let topo = Topology::build(&mesh);
    let hv = strip_handles(&mesh);
    let h = handles(&mesh, &hv, |p| p);
    let tr = random_targets(mesh.triangles.len(), 7);
    let beta = 3.0;
    for psi in [face_areas(&mesh), vec![1.0; mesh.triangles.len()]] {
        let mut g = Gradient::with_face_weights(&mesh, &topo, &psi).unwrap();
        g.set_face_targets(&tr).unwrap();
        let x = solve(&mut g, &mesh, &soft(h.clone(), beta));
        for frame in [Frame4::Sumner, Frame4::Thesis] {
            let o = fourth_vertex_oracle(&mesh, &tr, &psi, frame, &h, beta, &[0, 1, 2], 0.0);
            let e = oracle::max_err(&x, &o);
            assert!(e < 1e-8, "{e}");
        }
    }
}

// GᵀΨG with ψ = area is the negated cotangent Laplacian (docs/algorithms.md §1.2, §5.3).
#[test]
fn area_weighted_system_is_minus_cot_laplacian() {
    let mesh = strip();
    let g = gradient_on(&mesh);
    let k = g.system_matrix().as_ref().to_dense();
    let l = deformd::deform::operators::cotangent_laplacian(&mesh, false)
        .as_ref()
        .to_dense();
    let n = mesh.positions.len();
    for i in 0..n {
        for j in 0..n {
            assert!((k[(i, j)] + l[(i, j)]).abs() < 1e-12, "({i},{j})");
        }
    }
}

// §5 test 6 / §5.5: constraints on x and z only (a sketch in the xz plane).
#[test]
fn two_coordinate_constraints_are_gauged_in_depth() {
    let mesh = strip();
    let topo = Topology::build(&mesh);
    let h = handles(&mesh, &strip_handles(&mesh), |p| p);
    let tr = random_targets(mesh.triangles.len(), 3);
    let mut g = gradient_on(&mesh);
    g.set_face_targets(&tr).unwrap();
    let c = Constraints {
        projection: Some(xz_projection(&h, 5.0)),
        ..Default::default()
    };
    let layout = Layout::resolve(&mesh.positions, &topo, &c).unwrap();
    assert!(g.prepare(&layout).unwrap());
    // The in-view system and the depth system.
    assert_eq!(g.factorizations(), 2);
    let x = g.solve(&layout, &mesh.positions, 1, 0.0).unwrap().positions;
    assert!(x.iter().flatten().all(|c| c.is_finite()));
    // One vertex of the (only) component has its depth gauged, held exactly
    // where the solve starts: the shape energy is translation invariant.
    let g0 = layout.projection().unwrap().gauge().to_vec();
    assert_eq!(g0.len(), 1);
    let gauged = |p: &[[f64; 3]]| p[g0[0]][1];
    let shift = (gauged(&x) - gauged(&mesh.positions)).abs();
    assert!(shift < 1e-9, "the gauged depth moved by {shift}");
    // x and z do not see the gauge: they equal an all-coordinate solve's.
    let full = solve(&mut gradient_with(&mesh, &tr), &mesh, &soft(h.clone(), 5.0));
    for (a, b) in x.iter().zip(&full) {
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[2] - b[2]).abs() < 1e-12);
    }
    // y is the fourth-vertex oracle's regularised y up to the depth
    // translation, which each gauge fixes its own way: the gauge does not
    // bias the shape.
    let psi = face_areas(&mesh);
    let o = fourth_vertex_oracle(&mesh, &tr, &psi, Frame4::Sumner, &h, 5.0, &[0, 2], 1e-8);
    let dy: Vec<f64> = x.iter().zip(&o).map(|(a, b)| a[1] - b[1]).collect();
    let mean = dy.iter().sum::<f64>() / dy.len() as f64;
    let ey = dy.iter().map(|d| (d - mean).abs()).fold(0.0, f64::max);
    assert!(ey < 1e-6, "{ey}");
    // The gauge holds depth where the solve starts.
    let lifted: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|p| [p[0], p[1] + 4.0, p[2]])
        .collect();
    let y = g.solve(&layout, &lifted, 1, 0.0).unwrap().positions;
    assert!((gauged(&y) - gauged(&lifted)).abs() < 1e-9);
    assert_eq!(g.factorizations(), 2, "new targets, same systems");
}

fn gradient_with(mesh: &TriMesh, targets: &[Matrix3<f64>]) -> Gradient {
    let mut g = gradient_on(mesh);
    g.set_face_targets(targets).unwrap();
    g
}

// §5 test 9: no positional constraint at all.
#[test]
fn no_positional_constraint_holds_the_part_at_rest() {
    let mesh = strip();
    // The constraint policy holds an unconstrained part at rest instead of
    // handing a singular system (translation null space) to the solver.
    let mut d = Deformer::new(
        Arc::new(mesh.clone()),
        Arc::new(Topology::build(&mesh)),
        Params {
            method: Method::Gradient,
            ..Params::default()
        },
    );
    let out = d.deform(&Constraints::default()).unwrap();
    assert_eq!(out.solution.positions, mesh.positions);
}

// New targets change only the right-hand side.
#[test]
fn new_targets_reuse_the_factorization() {
    let mesh = strip();
    let h = handles(&mesh, &strip_handles(&mesh), |p| p);
    let mut g = gradient_on(&mesh);
    let c = soft(h, 2.0);
    solve(&mut g, &mesh, &c);
    assert_eq!(g.factorizations(), 1);
    let tr = random_targets(mesh.triangles.len(), 11);
    g.set_face_targets(&tr).unwrap();
    let x = solve(&mut g, &mesh, &c);
    assert_eq!(g.factorizations(), 1);
    let mut fresh = gradient_on(&mesh);
    fresh.set_face_targets(&tr).unwrap();
    assert!(oracle::max_err(&x, &solve(&mut fresh, &mesh, &c)) < 1e-12);
    assert!(oracle::max_err(&x, &mesh.positions) > 1e-2);
    // Wrong count and non-finite targets are refused and change nothing.
    assert!(g.set_face_targets(&tr[1..]).is_err());
    let mut bad = tr.clone();
    bad[5][(1, 1)] = f64::NAN;
    assert!(g.set_face_targets(&bad).is_err());
    assert_eq!(g.face_targets(), &tr[..]);
}

// §5 test 7: anchor rotations from normals.
#[test]
fn anchor_rotation_maps_model_normal_to_sketch_normal() {
    let mut rng = Rng(42);
    for _ in 0..50 {
        let (a, b) = (rng.unit(), rng.unit());
        let t = anchor_rotation(&(2.0 * a), &(0.5 * b)).unwrap();
        assert!((t * a - b).amax() < 1e-12);
        assert!((t.transpose() * t - Matrix3::identity()).amax() < 1e-12);
        assert!((t.determinant() - 1.0).abs() < 1e-12);
        // The smallest such rotation: its axis is ⊥ both normals.
        let l = rotation_log(&t);
        assert!(l.dot(&a).abs() < 1e-9 && l.dot(&b).abs() < 1e-9);
        // Parallel → identity; antiparallel → det 1, N ↦ −N.
        assert_eq!(
            anchor_rotation(&a, &(3.0 * a)).unwrap(),
            Matrix3::identity()
        );
        let flip = anchor_rotation(&a, &(-a)).unwrap();
        assert!((flip * a + a).amax() < 1e-12);
        assert!((flip.determinant() - 1.0).abs() < 1e-12);
        assert!((flip.transpose() * flip - Matrix3::identity()).amax() < 1e-12);
    }
    assert!(anchor_rotation(&Vector3::zeros(), &Vector3::x()).is_err());
    assert!(anchor_rotation(&Vector3::x(), &Vector3::new(f64::NAN, 0.0, 0.0)).is_err());
}

// §5.4.2: the xz sketch's augmented normal is (n_x^c, n_y^v, n_z^c), normalised.
#[test]
fn augmented_sketch_normal_borrows_the_depth_component() {
    let xz = Frame::new(&View::Plane(Plane::Xz)).unwrap().rotation;
    let nm = Vector3::new(0.2, -0.6, 0.3).normalize();
    let s = [0.6, 0.8];
    let got = augmented_sketch_normal(&xz, s, &nm).unwrap();
    let want = Vector3::new(0.6, nm.y, 0.8).normalize();
    assert!((got - want).amax() < 1e-15);
    // Any view: the in-view direction is the sketch's, the depth the model's.
    let ortho = Frame::new(&View::Orthographic {
        eye: [1.0, 2.0, 3.0],
        target: [0.0, 0.5, -0.2],
        up: [0.0, 0.0, 1.0],
    })
    .unwrap()
    .rotation;
    let got = ortho * augmented_sketch_normal(&ortho, [3.0, -4.0], &nm).unwrap();
    let depth = (ortho * nm).z;
    let scale = (1.0 + depth * depth).sqrt();
    assert!((got - Vector3::new(0.6, -0.8, depth) / scale).amax() < 1e-15);
    assert!(augmented_sketch_normal(&xz, [0.0, 0.0], &nm).is_err());
}

// §5.4.3: the anchor facet is the incident face whose projected normal best matches.
#[test]
fn anchor_facet_picks_the_best_matching_face() {
    // A ridge along y seen in the xz plane: face 0 faces −x and up, face 1 +x and up.
    let mesh = TriMesh::new(
        vec![
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ],
        vec![[0, 1, 2], [0, 3, 1]],
    )
    .unwrap();
    let topo = Topology::build(&mesh);
    let xz = Frame::new(&View::Plane(Plane::Xz)).unwrap().rotation;
    assert_eq!(anchor_facet(&mesh, &topo, 0, &xz, [-1.0, 0.2]).unwrap(), 0);
    assert_eq!(anchor_facet(&mesh, &topo, 0, &xz, [1.0, 0.2]).unwrap(), 1);
    let a = sketch_anchor(&mesh, &topo, 0, &xz, [1.0, 0.0]).unwrap();
    assert_eq!(a.facet, 1);
    assert!((a.rotation * a.model_normal - a.sketch_normal).amax() < 1e-12);
    // Face 1's normal (1, 0, 1)/√2 rotated onto the augmented (1, 0, 0)…
    assert!((a.sketch_normal - Vector3::x()).amax() < 1e-15);
    // …which keeps the model's depth component (0 here).
    assert!(anchor_facet(&mesh, &topo, 9, &xz, [1.0, 0.0]).is_err());
}

// §5 test 8: blending in rotation-vector space.
#[test]
fn blending_scales_the_rotation_vector() {
    let r = rot([0.3, -1.0, 0.5], 1.2);
    assert!((blend_rotations(&[(1.0, r)]) - r).amax() < 1e-14);
    assert_eq!(blend_rotations(&[(0.0, r)]), Matrix3::identity());
    let half = blend_rotations(&[(0.5, r)]);
    let (lh, lr) = (rotation_log(&half), rotation_log(&r));
    assert!((lh.norm() - 0.6).abs() < 1e-14);
    assert!((lh.normalize() - lr.normalize()).amax() < 1e-14);
    assert!((half * half - r).amax() < 1e-14);
    // Two groups with weights summing to 1 on the same axis interpolate the angle.
    let q = rot([0.3, -1.0, 0.5], 0.2);
    let mix = blend_rotations(&[(0.25, r), (0.75, q)]);
    assert!((rotation_log(&mix).norm() - (0.25 * 1.2 + 0.75 * 0.2)).abs() < 1e-14);
}

// §5 test 8: harmonic weights.
#[test]
fn harmonic_weights_interpolate_and_sum_to_one() {
    let mut mesh = strip();
    // A second component no group reaches.
    let n0 = mesh.positions.len() as u32;
    mesh.positions
        .extend([[10.0, 0.0, 0.0], [11.0, 0.0, 0.0], [10.0, 1.0, 0.0]]);
    mesh.triangles.push([n0, n0 + 1, n0 + 2]);
    let mesh = TriMesh::new(mesh.positions, mesh.triangles).unwrap();
    let n = mesh.positions.len();
    let left: Vec<u32> = (0..n0)
        .filter(|&v| mesh.positions[v as usize][0] < 0.3)
        .collect();
    let right: Vec<u32> = (0..n0)
        .filter(|&v| mesh.positions[v as usize][0] > 5.7)
        .collect();
    let middle: Vec<u32> = (0..n0)
        .filter(|&v| (mesh.positions[v as usize][0] - 3.0).abs() < 0.1)
        .collect();
    let mut field = RotationField::new(&mesh);
    let sets: [&[u32]; 3] = [&left, &right, &middle];
    let w = field.weights(&sets).unwrap().clone();
    let k = gradient_on(&mesh).system_matrix().as_ref().to_dense();
    for v in 0..n {
        let sum: f64 = (0..3).map(|a| w.vertex[(v, a)]).sum();
        if v < n0 as usize {
            assert!((sum - 1.0).abs() < 1e-10, "vertex {v}: {sum}");
        } else {
            assert_eq!(sum, 0.0, "unreachable vertex {v}");
        }
    }
    for (a, set) in sets.iter().enumerate() {
        for &v in set.iter() {
            for b in 0..3 {
                assert_eq!(w.vertex[(v as usize, b)], if a == b { 1.0 } else { 0.0 });
            }
        }
    }
    // Harmonic at the free vertices: (L ω)_v = 0.
    for v in 0..n0 as usize {
        if sets.iter().any(|s| s.contains(&(v as u32))) {
            continue;
        }
        for a in 0..3 {
            let lw: f64 = (0..n).map(|j| k[(v, j)] * w.vertex[(j, a)]).sum();
            assert!(lw.abs() < 1e-10, "vertex {v} group {a}: {lw}");
        }
    }
    // Face weights are corner means.
    for (f, t) in mesh.triangles.iter().enumerate() {
        let mean = t.iter().map(|&v| w.vertex[(v as usize, 0)]).sum::<f64>() / 3.0;
        assert!((w.face[(f, 0)] - mean).abs() < 1e-15);
    }
}

// The field: ω = 1 → T_a, ω = 0 → I, and reuse while the sets stay.
#[test]
fn face_targets_blend_group_rotations_and_reuse_the_weights() {
    let mesh = strip();
    let left: Vec<u32> = (0..mesh.positions.len() as u32)
        .filter(|&v| mesh.positions[v as usize][0] < 1.0)
        .collect();
    let right: Vec<u32> = (0..mesh.positions.len() as u32)
        .filter(|&v| mesh.positions[v as usize][0] > 5.0)
        .collect();
    let inside = |set: &[u32], t: &[u32; 3]| t.iter().all(|v| set.contains(v));
    let mut field = RotationField::new(&mesh);
    let mut rotated = 0;
    for (i, angle) in [0.7, -1.4].into_iter().enumerate() {
        let r = rot([0.0, 1.0, 0.2], angle);
        let t = field
            .face_targets(&[(left.clone(), r), (right.clone(), Matrix3::identity())])
            .unwrap();
        assert_eq!(t.len(), mesh.triangles.len());
        for (f, tri) in mesh.triangles.iter().enumerate() {
            if inside(&left, tri) {
                assert!((t[f] - r).amax() < 1e-12);
                rotated += 1;
            } else if inside(&right, tri) {
                assert!((t[f] - Matrix3::identity()).amax() < 1e-15);
            } else {
                let a = rotation_log(&t[f]).norm();
                assert!(a > 0.0 && a < angle.abs(), "face {f}: {a}");
            }
        }
        assert_eq!((field.factorizations(), field.solves()), (1, 1), "call {i}");
    }
    assert!(rotated > 0);
    // All groups at identity: identity targets, no solve.
    let mut fresh = RotationField::new(&mesh);
    let t = fresh
        .face_targets(&[(left.clone(), Matrix3::identity())])
        .unwrap();
    assert!(t.iter().all(|m| *m == Matrix3::identity()));
    assert_eq!(fresh.solves(), 0);
    // One group: the whole mesh turns with it.
    let r = rot([1.0, 0.0, 0.0], 0.4);
    let t = fresh.face_targets(&[(right.clone(), r)]).unwrap();
    assert!(t.iter().all(|m| (m - r).amax() < 1e-12));
    // Refused: overlapping groups, an empty group, a reflection, an index out of range.
    assert!(field
        .face_targets(&[(left.clone(), r), (left.clone(), r)])
        .is_err());
    assert!(field.face_targets(&[(vec![], r)]).is_err());
    assert!(field
        .face_targets(&[(left.clone(), -Matrix3::<f64>::identity())])
        .is_err());
    assert!(field.face_targets(&[(vec![9999], r)]).is_err());
}

fn face_normal(p: &[[f64; 3]], t: [u32; 3]) -> Vector3<f64> {
    let q = |i: usize| Vector3::from(p[t[i] as usize]);
    (q(1) - q(0)).cross(&(q(2) - q(0)))
}

/// Area-weighted stretch `Σ_f A_f Σ_k (σ_k − 1)²` over the two in-plane
/// singular values of each face's deformation `rest → def`.
fn stretch(mesh: &TriMesh, def: &[[f64; 3]]) -> f64 {
    let areas = face_areas(mesh);
    let mut s = 0.0;
    for (f, &t) in mesh.triangles.iter().enumerate() {
        let p = |q: &[[f64; 3]], i: usize| Vector3::from(q[t[i] as usize]);
        let n = face_normal(&mesh.positions, t).normalize();
        let rest = Matrix3::from_columns(&[
            p(&mesh.positions, 1) - p(&mesh.positions, 0),
            p(&mesh.positions, 2) - p(&mesh.positions, 0),
            n,
        ]);
        let moved = Matrix3::from_columns(&[p(def, 1) - p(def, 0), p(def, 2) - p(def, 0), n]);
        // F maps the rest edges onto the deformed ones (and n to n): its two
        // largest singular values beyond the normal direction are the stretches.
        let fm = moved * rest.try_inverse().unwrap();
        let proj = Matrix3::identity() - n * n.transpose();
        let sv = (fm * proj).singular_values();
        let mut v: Vec<f64> = sv.iter().copied().collect();
        v.sort_by(|a, b| b.total_cmp(a));
        s += areas[f] * ((v[0] - 1.0).powi(2) + (v[1] - 1.0).powi(2));
    }
    s
}

// A rotated transform handle on spot: constraints met, no NaN, no flipped
// faces, and the propagated rotations stretch less than identity targets.
#[test]
fn spot_with_a_rotated_transform_handle() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let s = read_obj(&std::fs::read(format!("{dir}/meshes/spot.obj")).unwrap()).unwrap();
    let mesh = TriMesh::new(s.positions, s.triangles).unwrap();
    let topo = Topology::build(&mesh);
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{dir}/scenarios/spot.json")).unwrap(),
    )
    .unwrap();
    let ids = |k: &str| -> Vec<u32> {
        j[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as u32)
            .collect()
    };
    let (fixed, hv) = (ids("fixed"), ids("handles"));
    let diag = oracle::diag(&mesh.positions);
    // The scenario's rotate45: handles → c + R(p − c), R = 45° about −x, c the
    // fixed vertices' centroid; as a column-major 4×4 `[sR | t]` whose
    // uniform scale s the rotation part ignores.
    let mut c = Vector3::zeros();
    for &v in &fixed {
        c += Vector3::from(mesh.positions[v as usize]) / fixed.len() as f64;
    }
    let r = rot([-1.0, 0.0, 0.0], std::f64::consts::FRAC_PI_4);
    let t = c - r * c;
    let mut m = [0.0; 16];
    for col in 0..3 {
        for row in 0..3 {
            m[4 * col + row] = 1.3 * r[(row, col)];
        }
    }
    m[15] = 1.0;
    let rr = transform_rotation(&m).unwrap();
    assert!((rr - r).amax() < 1e-12);
    let moved = handles(&mesh, &hv, |p| apply(&r, [t.x, t.y, t.z], p));
    let scenario = j["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "rotate45")
        .unwrap();
    for (k, (_, q)) in moved.iter().enumerate() {
        let want = &scenario["handle_targets"][k];
        for d in 0..3 {
            assert!((q[d] - want[d].as_f64().unwrap()).abs() < 1e-9);
        }
    }
    let c = Constraints {
        anchors: fixed.clone(),
        handles: moved,
        ..Default::default()
    };
    let layout = Layout::resolve(&mesh.positions, &topo, &c).unwrap();

    let mut field = RotationField::new(&mesh);
    let targets = field
        .face_targets(&[(hv.clone(), rr), (fixed.clone(), Matrix3::identity())])
        .unwrap();
    let mut g = Gradient::new(&mesh, &topo);
    g.prepare(&layout).unwrap();
    let plain = g.solve(&layout, &mesh.positions, 1, 0.0).unwrap().positions;
    g.set_face_targets(&targets).unwrap();
    let x = g.solve(&layout, &mesh.positions, 1, 0.0).unwrap().positions;
    assert_eq!(g.factorizations(), 1);

    assert!(x.iter().flatten().all(|v| v.is_finite()));
    assert!(
        layout.max_error(&x) <= 1e-9 * diag,
        "{}",
        layout.max_error(&x)
    );
    let flipped = mesh
        .triangles
        .iter()
        .enumerate()
        .filter(|&(f, &tri)| {
            let a = targets[f] * face_normal(&mesh.positions, tri);
            a.norm() > 0.0 && a.dot(&face_normal(&x, tri)) <= 0.0
        })
        .count();
    assert_eq!(flipped, 0);
    let (s_field, s_plain) = (stretch(&mesh, &x), stretch(&mesh, &plain));
    println!("spot stretch: propagated rotations {s_field:.4e}, identity targets {s_plain:.4e}");
    assert!(s_field < 0.5 * s_plain, "{s_field} vs {s_plain}");
}
