//! Projection constraints (sketch points in one view, docs/algorithms.md §8)
//! through every method: the tests of §8 with known answers. A sketch that is
//! the projection of the rest mesh gives the rest mesh (§8 test 3); in the
//! identity view a point is a positional constraint on x and y with z free
//! (§8 test 1; in any view, on the two in-view coordinates); turning the
//! camera about its axis with the sketch, or moving the sketch origin with the
//! targets, changes nothing (§8 test 4); a translated sketch translates a free
//! part in the view plane, its depth held by the gauge (§5.5); one
//! factorization serves new targets; the layout's policies and errors; LSE's
//! plane views; the energy and constraint error with the projection term; and
//! the gauge on a mesh with a vertex that has no energy.
//!
//! Meshes: the bumpy strip of the numpy oracles (`tests/oracle/mod.rs`), two
//! copies of it as a two-part mesh, and the built-in bar.

use std::sync::Arc;

use deformd::deform::arap::Arap;
use deformd::deform::laplacian::Laplacian;
use deformd::deform::lse::Lse;
use deformd::deform::operators::{face_areas, gradient_operator};
use deformd::deform::{
    build_method, ConstraintError, ConstraintPart, Constraints, DeformError, Deformer, FreeParts,
    Layout, Method, Outcome, Params, PreparedMethod, Projection, SolverError, Weight, Weights,
};
use deformd::mesh::{templates, Topology, TriMesh};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{Matrix3, Vector3};

mod oracle;
use oracle::{diag, grid, max_err};

/// The methods solved per coordinate in the view frame.
const PER_COORDINATE: [Method; 3] = [Method::Laplacian, Method::Arap, Method::Gradient];

/// ARAP iterations of the multi-iteration solves.
const ARAP_ITERATIONS: usize = 4;

/// `grid(12, 4, 6.0, 2.0, 0.2)` of `tests/oracle/numpy/t4_defgrad.py`: 65
/// vertices on [0, 6] × [0, 2], bumped in z.
fn strip() -> TriMesh {
    grid(12, 4, 6.0, 2.0, 0.2)
}

/// The strip and a copy of it moved by (0, 3, 0.5): two components, the
/// copy's vertices `65..130`.
fn two_strips() -> TriMesh {
    let a = strip();
    let n = a.positions.len() as u32;
    let mut positions = a.positions.clone();
    positions.extend(a.positions.iter().map(|p| [p[0], p[1] + 3.0, p[2] + 0.5]));
    let mut triangles = a.triangles.clone();
    triangles.extend(a.triangles.iter().map(|t| t.map(|i| i + n)));
    TriMesh::new(positions, triangles).unwrap()
}

fn bar() -> TriMesh {
    templates::builtin("bar").expect("the built-in bar")
}

/// A smooth, non-affine change of the strip (size 6 by 2): positions whose
/// projections make sketches the rest mesh does not meet.
fn warp(p: [f64; 3]) -> [f64; 3] {
    [
        p[0] + 0.15 * (0.5 * p[1]).sin(),
        p[1] + 0.2 * (0.6 * p[0]).sin(),
        p[2] + 0.1 * p[0] * p[1] / 6.0,
    ]
}

/// A small bend of the strip: a start for iterative solves other than rest.
fn nudge(p: [f64; 3]) -> [f64; 3] {
    [
        p[0],
        p[1] + 0.05 * (p[0] - 3.0).powi(2),
        p[2] + 0.1 * (0.8 * p[0]).sin(),
    ]
}

fn plane(p: Plane) -> Frame {
    Frame::new(&View::Plane(p)).unwrap()
}

/// An orthographic view along no coordinate axis, its origin off zero.
fn oblique() -> Frame {
    Frame::new(&View::Orthographic {
        eye: [4.0, -3.0, 2.5],
        target: [2.5, 1.0, 0.1],
        up: [0.2, 0.3, 1.0],
    })
    .unwrap()
}

/// The three plane views and the oblique one.
fn views() -> [(&'static str, Frame); 4] {
    [
        ("xz", plane(Plane::Xz)),
        ("xy", plane(Plane::Xy)),
        ("yz", plane(Plane::Yz)),
        ("oblique", oblique()),
    ]
}

fn is_plane_view(frame: &Frame) -> bool {
    frame
        .rotation
        .row_iter()
        .all(|r| r.iter().filter(|x| x.abs() == 1.0).count() == 1)
}

fn weight(w: f64) -> Weight {
    Weight::new(w).unwrap()
}

/// The engine's projection for `frame`: its rotation rows as the axes.
fn projection(frame: &Frame, points: Vec<(u32, [f64; 2], Weight)>) -> Projection {
    let r = frame.rotation;
    Projection {
        axes: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
        origin: [frame.origin.x, frame.origin.y, frame.origin.z],
        points,
    }
}

/// Sketch points: the projections in `frame` of `shape` (#V by 3) at
/// `vertices`, each with weight `w`.
fn sketch(
    frame: &Frame,
    shape: &[[f64; 3]],
    vertices: &[u32],
    w: f64,
) -> Vec<(u32, [f64; 2], Weight)> {
    vertices
        .iter()
        .map(|&v| (v, frame.project(shape[v as usize]), weight(w)))
        .collect()
}

fn sketched(frame: &Frame, points: Vec<(u32, [f64; 2], Weight)>, anchors: &[u32]) -> Constraints {
    Constraints {
        anchors: anchors.to_vec(),
        projection: Some(projection(frame, points)),
        ..Default::default()
    }
}

/// Vertices within 1% of the extent from the lowest coordinate `axis`: one
/// end of the strip (`axis` 0) or of the bar (`axis` 1).
fn end(mesh: &TriMesh, axis: usize) -> Vec<u32> {
    let lo = mesh
        .positions
        .iter()
        .map(|p| p[axis])
        .fold(f64::MAX, f64::min);
    let hi = mesh
        .positions
        .iter()
        .map(|p| p[axis])
        .fold(f64::MIN, f64::max);
    (0..mesh.positions.len() as u32)
        .filter(|&v| mesh.positions[v as usize][axis] <= lo + 0.01 * (hi - lo))
        .collect()
}

fn all(mesh: &TriMesh) -> Vec<u32> {
    (0..mesh.positions.len() as u32).collect()
}

/// Every `k`-th vertex from `first`.
fn every(mesh: &TriMesh, first: usize, k: usize) -> Vec<u32> {
    (first..mesh.positions.len())
        .step_by(k)
        .map(|v| v as u32)
        .collect()
}

fn deformer(mesh: &TriMesh, method: Method, iterations: usize) -> Deformer {
    let mesh = Arc::new(mesh.clone());
    let topology = Arc::new(Topology::build(&mesh));
    let params = Params {
        method,
        weights: Weights::Cotangent,
        iterations,
        tolerance: 0.0,
    };
    Deformer::new(mesh, topology, params)
}

/// Deform `mesh` by `c` with a fresh deformer started at `start` (rest when
/// `None`); the solution must be finite.
fn solve(
    mesh: &TriMesh,
    method: Method,
    iterations: usize,
    start: Option<&[[f64; 3]]>,
    c: &Constraints,
) -> Outcome {
    let mut d = deformer(mesh, method, iterations);
    if let Some(s) = start {
        assert!(d.set_positions(s));
    }
    let out = d.deform(c).unwrap_or_else(|e| panic!("{method:?}: {e}"));
    assert!(
        out.solution
            .positions
            .iter()
            .flatten()
            .all(|x| x.is_finite()),
        "{method:?}: a non-finite solution"
    );
    out
}

fn positions(out: &Outcome) -> &[[f64; 3]] {
    &out.solution.positions
}

fn layout(mesh: &TriMesh, c: &Constraints) -> Layout {
    Layout::resolve(&mesh.positions, &Topology::build(mesh), c).unwrap()
}

fn add(p: [f64; 3], s: f64, d: Vector3<f64>) -> [f64; 3] {
    [p[0] + s * d.x, p[1] + s * d.y, p[2] + s * d.z]
}

fn row(frame: &Frame, i: usize) -> Vector3<f64> {
    frame.rotation.row(i).transpose()
}

// §8 test 3: an unchanged sketch (the projection of the rest mesh, on all
// vertices or a subset, weight 1) gives the rest mesh, anchored or not, in
// every plane view and an oblique one (LSE: plane views).
#[test]
fn an_unchanged_sketch_gives_the_rest_mesh() {
    for (name, mesh, axis) in [("strip", strip(), 0), ("bar", bar(), 1)] {
        let rest = &mesh.positions;
        let tol = 1e-9 * diag(rest);
        let anchored = end(&mesh, axis);
        for (view, frame) in views() {
            let mut methods = PER_COORDINATE.to_vec();
            if is_plane_view(&frame) {
                methods.push(Method::Lse);
            }
            for vertices in [all(&mesh), every(&mesh, 1, 3)] {
                for anchors in [&[][..], &anchored[..]] {
                    let c = sketched(&frame, sketch(&frame, rest, &vertices, 1.0), anchors);
                    let l = layout(&mesh, &c);
                    assert_eq!(l.components_at_rest(), 0);
                    let gauged = l.projection().unwrap().gauge().len();
                    assert_eq!(gauged, usize::from(anchors.is_empty()), "{name} {view}");
                    for &method in &methods {
                        let out = solve(&mesh, method, ARAP_ITERATIONS, None, &c);
                        let e = max_err(positions(&out), rest);
                        let case = format!(
                            "{name} {view} {method:?}, {} points, {} anchors",
                            vertices.len(),
                            anchors.len()
                        );
                        assert!(e <= tol, "{case}: {e}");
                        assert!(out.max_constraint_error <= tol, "{case}");
                    }
                }
            }
        }
    }
}

// §8 test 1: in the identity view (xy) a projection point is the positional
// constraint on (x, y) with z free. The projection's solution X is the fixed
// point of soft handles with the same weight at (u, v, z of X): the depth
// energy is translation invariant, so the gauge's residual vanishes and X's
// depth is stationary without it. ARAP takes one iteration from a bent start
// (both solves fit the same rotations there); LSE's coupled system too.
#[test]
fn in_the_identity_view_a_point_is_a_positional_constraint_on_x_and_y() {
    let mesh = strip();
    let frame = plane(Plane::Xy);
    assert_eq!(frame.rotation, Matrix3::identity());
    let shape: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| warp(p)).collect();
    let start: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| nudge(p)).collect();
    let vertices = every(&mesh, 2, 3);
    let tol = 1e-9 * diag(&mesh.positions);
    let mut methods = PER_COORDINATE.to_vec();
    methods.push(Method::Lse);
    for anchors in [vec![], end(&mesh, 0)] {
        let c = sketched(&frame, sketch(&frame, &shape, &vertices, 3.0), &anchors);
        for &method in &methods {
            let x = solve(&mesh, method, 1, Some(&start), &c);
            let x = positions(&x);
            let handles = Constraints {
                anchors: anchors.clone(),
                handles: vertices
                    .iter()
                    // A handle on an anchor would free it (a handle wins over an
                    // anchor), while a point on one has no effect.
                    .filter(|v| !anchors.contains(v))
                    .map(|&v| {
                        let [u, w] = frame.project(shape[v as usize]);
                        (v, [u, w, x[v as usize][2]])
                    })
                    .collect(),
                handle_weight: Weight::new(3.0),
                ..Default::default()
            };
            let y = solve(&mesh, method, 1, Some(&start), &handles);
            let y = positions(&y);
            let case = format!("{method:?}, {} anchors", anchors.len());
            let exy = x
                .iter()
                .zip(y)
                .flat_map(|(a, b)| [(a[0] - b[0]).abs(), (a[1] - b[1]).abs()])
                .fold(0.0, f64::max);
            assert!(exy <= tol, "{case}: x, y differ by {exy}");
            assert!(max_err(x, y) <= tol, "{case}: not a fixed point");
            // The sketch moved the mesh: the comparison is not at rest.
            assert!(max_err(x, &mesh.positions) > 0.05, "{case}");
        }
    }
}

// §8 test 1 in any view: the point constrains the two in-view coordinates;
// soft handles at the sketch target unprojected at the solution's own depth
// give the same answer.
#[test]
fn in_an_oblique_view_a_point_is_a_positional_constraint_in_the_view_plane() {
    let mesh = strip();
    let frame = oblique();
    let shape: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| warp(p)).collect();
    let start: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| nudge(p)).collect();
    let vertices = every(&mesh, 0, 2);
    let tol = 1e-9 * diag(&mesh.positions);
    for anchors in [vec![], end(&mesh, 0)] {
        let points = sketch(&frame, &shape, &vertices, 2.0);
        let c = sketched(&frame, points.clone(), &anchors);
        for method in PER_COORDINATE {
            let x = solve(&mesh, method, 1, Some(&start), &c);
            let x = positions(&x);
            let handles = Constraints {
                anchors: anchors.clone(),
                handles: points
                    .iter()
                    .filter(|p| !anchors.contains(&p.0))
                    .map(|&(v, [u, w], _)| {
                        (v, frame.from_camera([u, w, frame.depth(x[v as usize])]))
                    })
                    .collect(),
                handle_weight: Weight::new(2.0),
                ..Default::default()
            };
            let y = solve(&mesh, method, 1, Some(&start), &handles);
            let e = max_err(x, positions(&y));
            assert!(e <= tol, "{method:?}, {} anchors: {e}", anchors.len());
            assert!(max_err(x, &mesh.positions) > 0.05);
        }
    }
}

/// `frame` turned by `theta` about its view axis: `r1' = c r1 + s r2`,
/// `r2' = −s r1 + c r2`, `r3` and the origin kept. A point's sketch
/// coordinates turn by the same angle.
fn turned(frame: &Frame, c: f64, s: f64) -> Frame {
    let (r1, r2, r3) = (row(frame, 0), row(frame, 1), row(frame, 2));
    let u = c * r1 + s * r2;
    let v = -s * r1 + c * r2;
    Frame {
        rotation: Matrix3::from_rows(&[u.transpose(), v.transpose(), r3.transpose()]),
        origin: frame.origin,
    }
}

/// `frame` with its origin moved by `delta`.
fn shifted(frame: &Frame, delta: Vector3<f64>) -> Frame {
    Frame {
        rotation: frame.rotation,
        origin: frame.origin + delta,
    }
}

// §8 test 4: turning the camera about its view axis and the sketch with it
// (the same constraints) gives the same 3D result, and so does moving the
// sketch origin with the targets moved accordingly. The depth axis, hence the
// depth gauge, is the same in the three views.
#[test]
fn turning_the_camera_with_the_sketch_or_moving_its_origin_changes_nothing() {
    let mesh = strip();
    let shape: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| warp(p)).collect();
    let vertices = every(&mesh, 1, 2);
    let tol = 1e-9 * diag(&mesh.positions);
    let delta = Vector3::new(0.7, -1.3, 2.1);
    let theta: f64 = 0.7;
    let oblique_views = {
        let f = oblique();
        [f, turned(&f, theta.cos(), theta.sin()), shifted(&f, delta)]
    };
    // LSE needs plane views: a quarter turn of xz (r1 = z, r2 = −x) is one.
    let plane_views = {
        let f = plane(Plane::Xz);
        [f, turned(&f, 0.0, 1.0), shifted(&f, delta)]
    };
    assert!(plane_views.iter().all(is_plane_view));
    let mut cases: Vec<(Method, &[Frame; 3])> = PER_COORDINATE
        .iter()
        .map(|&m| (m, &oblique_views))
        .collect();
    cases.push((Method::Lse, &plane_views));
    for anchors in [vec![], end(&mesh, 0)] {
        for &(method, frames) in &cases {
            // The same points, in the coordinates of each view.
            let [base, turned_view, moved] = frames.each_ref().map(|f| {
                let c = sketched(f, sketch(f, &shape, &vertices, 1.5), &anchors);
                solve(&mesh, method, ARAP_ITERATIONS, None, &c)
            });
            let [u0, v0] = frames[0].project(shape[vertices[0] as usize]);
            let [u1, v1] = frames[1].project(shape[vertices[0] as usize]);
            let (c, s) = if method == Method::Lse {
                (0.0, 1.0)
            } else {
                (theta.cos(), theta.sin())
            };
            assert!((u1 - (c * u0 + s * v0)).abs() < 1e-12);
            assert!((v1 - (-s * u0 + c * v0)).abs() < 1e-12);
            let [u2, v2] = frames[2].project(shape[vertices[0] as usize]);
            assert!((u2 - (u0 - row(&frames[0], 0).dot(&delta))).abs() < 1e-12);
            assert!((v2 - (v0 - row(&frames[0], 1).dot(&delta))).abs() < 1e-12);
            let case = format!("{method:?}, {} anchors", anchors.len());
            let e = max_err(positions(&base), positions(&turned_view));
            assert!(e <= tol, "{case}: turned camera {e}");
            let e = max_err(positions(&base), positions(&moved));
            assert!(e <= tol, "{case}: moved origin {e}");
            assert!(max_err(positions(&base), &mesh.positions) > 0.05);
        }
    }
}

// Translating every target of a part that nothing else holds by (du, dv)
// translates the part by du r1 + dv r2 exactly, depth unchanged: each
// method's energy is translation invariant, and its depth system does not see
// the targets. ARAP's iterates translate too (its rotations do not see
// translations), so this holds after any number of iterations.
#[test]
fn translating_the_sketch_translates_a_free_part_in_the_view_plane() {
    let mesh = strip();
    let rest = &mesh.positions;
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    let vertices = every(&mesh, 0, 3);
    let tol = 1e-9 * diag(rest);
    let (du, dv) = (0.8, -0.35);
    let mut cases: Vec<(Method, usize, Frame)> = Vec::new();
    for frame in [oblique(), plane(Plane::Yz)] {
        cases.extend([
            (Method::Laplacian, 1, frame),
            (Method::Gradient, 1, frame),
            (Method::Arap, 1, frame),
            (Method::Arap, 6, frame),
        ]);
    }
    cases.push((Method::Lse, 1, plane(Plane::Yz)));
    for (method, iterations, frame) in cases {
        let points = sketch(&frame, &shape, &vertices, 1.0);
        let moved_points = points
            .iter()
            .map(|&(v, [u, w], k)| (v, [u + du, w + dv], k))
            .collect();
        let a = solve(
            &mesh,
            method,
            iterations,
            None,
            &sketched(&frame, points, &[]),
        );
        let b = solve(
            &mesh,
            method,
            iterations,
            None,
            &sketched(&frame, moved_points, &[]),
        );
        let (a, b) = (positions(&a), positions(&b));
        let shift = du * row(&frame, 0) + dv * row(&frame, 1);
        let expected: Vec<[f64; 3]> = a.iter().map(|&p| add(p, 1.0, shift)).collect();
        let case = format!("{method:?} ({iterations} iterations)");
        let e = max_err(b, &expected);
        assert!(e <= tol, "{case}: {e}");
        let ed = a
            .iter()
            .zip(b)
            .map(|(&p, &q)| (frame.depth(p) - frame.depth(q)).abs())
            .fold(0.0, f64::max);
        assert!(ed <= tol, "{case}: depth moved by {ed}");
        // The gauged vertex keeps its starting (rest) depth.
        let l = layout(
            &mesh,
            &sketched(&frame, sketch(&frame, &shape, &vertices, 1.0), &[]),
        );
        let g = l.projection().unwrap().gauge();
        assert_eq!(g, &[vertices[0] as usize]);
        for x in [a, b] {
            let e = (frame.depth(x[g[0]]) - frame.depth(rest[g[0]])).abs();
            assert!(e <= 1e-12 * diag(rest), "{case}: gauged depth moved by {e}");
        }
    }
}

// Factorize once: new targets for the same points and weights neither need
// nor make a factorization and solve as a fresh deformer does; a projected
// layout of a per-coordinate method makes two factorizations (in-view and
// depth) on one symbolic analysis, LSE's coupled system one.
#[test]
fn new_targets_for_the_same_points_reuse_the_factorization() {
    let mesh = strip();
    let rest = &mesh.positions;
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    let other: Vec<[f64; 3]> = rest.iter().map(|&p| nudge(warp(p))).collect();
    let vertices = every(&mesh, 1, 2);
    let tol = 1e-12 * diag(rest);
    let mut cases: Vec<(Method, Frame)> = PER_COORDINATE.iter().map(|&m| (m, oblique())).collect();
    cases.push((Method::Lse, plane(Plane::Xz)));
    for anchors in [vec![], end(&mesh, 0)] {
        for &(method, frame) in &cases {
            let case = format!("{method:?}, {} anchors", anchors.len());
            let c1 = sketched(&frame, sketch(&frame, &shape, &vertices, 2.0), &anchors);
            let c2 = sketched(&frame, sketch(&frame, &other, &vertices, 2.0), &anchors);
            let mut d = deformer(&mesh, method, ARAP_ITERATIONS);
            assert!(d.deform(&c1).unwrap().refactorized, "{case}");
            let l2 = d.layout(&c2).unwrap();
            assert!(!d.needs_factorization(&l2), "{case}");
            let start = d.positions().to_vec();
            let second = d.deform_layout(&l2).unwrap();
            assert!(!second.refactorized, "{case}");
            let fresh = solve(&mesh, method, ARAP_ITERATIONS, Some(&start), &c2);
            assert!(fresh.refactorized);
            let e = max_err(positions(&second), positions(&fresh));
            assert!(e <= tol, "{case}: {e}");

            // The counts, on the method itself.
            let topo = Topology::build(&mesh);
            let params = Params {
                method,
                ..Default::default()
            };
            let mut m = build_method(&mesh, &topo, &params);
            let per_layout = if method == Method::Lse { 1 } else { 2 };
            let counts =
                |m: &dyn PreparedMethod| (m.system().analyses(), m.system().factorizations());
            let resolve = |c: &Constraints| Layout::resolve(rest, &topo, c).unwrap();
            assert!(m.prepare(&resolve(&c1)).unwrap());
            assert_eq!(counts(&*m), (1, per_layout), "{case}");
            assert!(!m.prepare(&resolve(&c2)).unwrap(), "{case}");
            // A moved origin only changes the right-hand side.
            let mut c3 = c2.clone();
            let pr = c3.projection.as_mut().unwrap();
            pr.origin = [pr.origin[0] + 1.0, pr.origin[1], pr.origin[2] - 2.0];
            assert!(!m.prepare(&resolve(&c3)).unwrap(), "{case}");
            assert_eq!(counts(&*m), (1, per_layout), "{case}");
            // A new weight refactorizes numerically on the same analysis.
            let c4 = sketched(&frame, sketch(&frame, &other, &vertices, 5.0), &anchors);
            assert!(m.prepare(&resolve(&c4)).unwrap(), "{case}");
            assert_eq!(counts(&*m), (1, 2 * per_layout), "{case}");
        }
    }
}

// A part that only sketch points hold is not put at rest: it moves, and its
// gauged vertex keeps the depth the solve starts from (a start lifted in
// depth lifts the part by as much). A part with nothing stays at rest with
// `free_parts: rest` (it follows by default, tests/engine_free_parts.rs).
#[test]
fn a_part_held_only_by_sketch_points_moves_and_keeps_its_gauged_depth() {
    let mesh = two_strips();
    let rest = &mesh.positions;
    let n = rest.len() / 2;
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    // The first strip anchored at one end (two columns: LSE needs its
    // anchors not collinear), the second sketched only.
    let anchors: Vec<u32> = (0..n as u32)
        .filter(|&v| rest[v as usize][0] < 0.6)
        .collect();
    let vertices: Vec<u32> = (n as u32 + 1..2 * n as u32).step_by(2).collect();
    let tol = 1e-9 * diag(rest);
    for (method, frame) in [
        (Method::Laplacian, oblique()),
        (Method::Arap, oblique()),
        (Method::Gradient, oblique()),
        (Method::Lse, plane(Plane::Xz)),
    ] {
        let c = sketched(&frame, sketch(&frame, &shape, &vertices, 1.0), &anchors);
        let l = layout(&mesh, &c);
        assert_eq!(l.components_at_rest(), 0);
        let g = l.projection().unwrap().gauge().to_vec();
        assert_eq!(g, vec![vertices[0] as usize]);
        let out = solve(&mesh, method, ARAP_ITERATIONS, None, &c);
        let x = positions(&out);
        let case = format!("{method:?}");
        assert!(
            max_err(&x[n..], &rest[n..]) > 0.1,
            "{case}: the part did not move"
        );
        assert!(
            max_err(&x[..n], &rest[..n]) <= tol,
            "{case}: the held part moved"
        );
        let e = (frame.depth(x[g[0]]) - frame.depth(rest[g[0]])).abs();
        assert!(e <= 1e-12 * diag(rest), "{case}: gauged depth moved by {e}");

        // From a start with the second part lifted in depth by 2, the answer
        // is lifted by 2 there.
        let r3 = row(&frame, 2);
        let lifted: Vec<[f64; 3]> = rest
            .iter()
            .enumerate()
            .map(|(v, &p)| if v >= n { add(p, 2.0, r3) } else { p })
            .collect();
        let y = solve(&mesh, method, ARAP_ITERATIONS, Some(&lifted), &c);
        let expected: Vec<[f64; 3]> = x
            .iter()
            .enumerate()
            .map(|(v, &p)| if v >= n { add(p, 2.0, r3) } else { p })
            .collect();
        let e = max_err(positions(&y), &expected);
        assert!(e <= tol, "{case}: lifted start {e}");

        // Without the sketch, the second part has nothing and stays at rest.
        let bare = Constraints {
            anchors: anchors.clone(),
            free_parts: FreeParts::Rest,
            ..Default::default()
        };
        assert_eq!(layout(&mesh, &bare).components_at_rest(), 1);
        let z = solve(&mesh, method, ARAP_ITERATIONS, None, &bare);
        assert!(max_err(positions(&z), rest) <= tol, "{case}");
    }
}

// A point on a held vertex (anchor, hard handle, outside the ROI) has no
// effect, and a vertex listed twice takes its last point: the layouts are
// equal to those without, so are the solutions.
#[test]
fn points_on_held_vertices_have_no_effect_and_the_last_point_counts() {
    let mesh = strip();
    let rest = &mesh.positions;
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    let anchors = end(&mesh, 0);
    let vertices = every(&mesh, 1, 4);
    let handle = 64u32;
    let outside = 63u32;
    let roi: Vec<u32> = (0..rest.len() as u32).filter(|&v| v != outside).collect();
    for (frame, methods) in [
        (oblique(), &PER_COORDINATE[..]),
        (plane(Plane::Xz), &[Method::Lse][..]),
    ] {
        let plain = Constraints {
            anchors: anchors.clone(),
            handles: vec![(handle, add(rest[handle as usize], 0.3, Vector3::z()))],
            roi: Some(roi.clone()),
            projection: Some(projection(&frame, sketch(&frame, &shape, &vertices, 1.0))),
            ..Default::default()
        };
        let mut noisy = plain.clone();
        let pr = noisy.projection.as_mut().unwrap();
        // Far targets on an anchor, the hard handle and the vertex outside
        // the ROI, and an earlier point on vertices[2] that its later one
        // overrides.
        pr.points.insert(0, (anchors[0], [40.0, -9.0], weight(7.0)));
        pr.points.insert(1, (vertices[2], [3.0, 3.0], weight(9.0)));
        pr.points.push((handle, [-5.0, 11.0], weight(2.0)));
        pr.points.push((outside, [8.0, 8.0], weight(2.0)));
        let (lp, ln) = (layout(&mesh, &plain), layout(&mesh, &noisy));
        assert_eq!(lp, ln);
        assert_eq!(lp.key(), ln.key());
        let kept: Vec<usize> = lp
            .projection()
            .unwrap()
            .points()
            .iter()
            .map(|p| p.0)
            .collect();
        let expected: Vec<usize> = vertices
            .iter()
            .map(|&v| v as usize)
            .filter(|&v| v != handle as usize && v != outside as usize)
            .filter(|v| !anchors.contains(&(*v as u32)))
            .collect();
        assert_eq!(kept, expected);
        for &method in methods {
            let a = solve(&mesh, method, ARAP_ITERATIONS, None, &plain);
            let b = solve(&mesh, method, ARAP_ITERATIONS, None, &noisy);
            assert_eq!(positions(&a), positions(&b), "{method:?}");
            assert!(max_err(positions(&a), rest) > 0.05);
        }
    }
}

// Out-of-range vertices, non-finite targets and axes that are not a rotation
// (or a non-finite origin) are refused, naming the entry.
#[test]
fn bad_sketch_points_and_views_are_refused_naming_the_entry() {
    let mesh = strip();
    let n = mesh.positions.len();
    let frame = oblique();
    let points = sketch(&frame, &mesh.positions, &[0, 5, 9], 1.0);
    let d = deformer(&mesh, Method::Laplacian, 1);
    let refusal = |p: Projection| match d.layout(&Constraints {
        projection: Some(p),
        ..Default::default()
    }) {
        Err(DeformError::Constraint(e)) => e,
        other => panic!("not refused: {other:?}"),
    };
    let with = |f: &dyn Fn(&mut Projection)| {
        let mut p = projection(&frame, points.clone());
        f(&mut p);
        refusal(p)
    };

    let e = with(&|p| p.points[1].0 = n as u32);
    assert_eq!(
        e,
        ConstraintError::IndexOutOfRange {
            part: ConstraintPart::Projected(1),
            index: n as u32,
            count: n,
        }
    );
    assert!(
        e.to_string()
            .starts_with("projected point 1: vertex index 65"),
        "{e}"
    );
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(
            with(&|p| p.points[2].1[1] = bad),
            ConstraintError::NonFiniteProjection { point: 2 }
        );
        assert_eq!(
            with(&|p| p.points[0].1[0] = bad),
            ConstraintError::NonFiniteProjection { point: 0 }
        );
        assert_eq!(with(&|p| p.origin[1] = bad), ConstraintError::NotAView);
        assert_eq!(with(&|p| p.axes[2][0] = bad), ConstraintError::NotAView);
    }
    // A reflection (r1 and r2 swapped), a scaled frame, a shear, a zero row.
    assert_eq!(with(&|p| p.axes.swap(0, 1)), ConstraintError::NotAView);
    assert_eq!(
        with(&|p| p.axes = p.axes.map(|r| r.map(|x| 2.0 * x))),
        ConstraintError::NotAView
    );
    assert_eq!(
        with(&|p| {
            for c in 0..3 {
                p.axes[1][c] += 0.1 * p.axes[0][c];
            }
        }),
        ConstraintError::NotAView
    );
    assert_eq!(with(&|p| p.axes[2] = [0.0; 3]), ConstraintError::NotAView);
    assert!(ConstraintError::NonFiniteProjection { point: 2 }
        .to_string()
        .starts_with("projected point 2"));
    // The frame itself is accepted, with or without points.
    assert!(d
        .layout(&Constraints {
            projection: Some(projection(&frame, vec![])),
            ..Default::default()
        })
        .is_ok());
}

// LSE's coupled system has no per-coordinate frame: an oblique view is
// refused (and nothing moves); a plane view, signs included, gives §8 test
// 1's answer (soft handles at the in-view targets and the solution's depth).
#[test]
fn lse_takes_plane_views_only() {
    let mesh = strip();
    let rest = &mesh.positions;
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    let vertices = every(&mesh, 0, 2);
    let frame = oblique();
    let mut d = deformer(&mesh, Method::Lse, 1);
    let c = sketched(&frame, sketch(&frame, &shape, &vertices, 1.0), &[]);
    match d.deform(&c) {
        Err(DeformError::Solver(SolverError::Unsupported(msg))) => {
            assert!(msg.contains("plane view"), "{msg}")
        }
        other => panic!("an oblique view for lse: {other:?}"),
    }
    assert_eq!(d.positions(), &rest[..]);

    // The xz view turned by a half turn about its axis: u = −x, v = −z.
    let half = turned(&plane(Plane::Xz), -1.0, 0.0);
    let tol = 1e-9 * diag(rest);
    for (name, frame) in views().into_iter().take(3).chain([("-xz", half)]) {
        for anchors in [vec![], end(&mesh, 0)] {
            let points = sketch(&frame, &shape, &vertices, 4.0);
            let x = solve(
                &mesh,
                Method::Lse,
                1,
                None,
                &sketched(&frame, points.clone(), &anchors),
            );
            let x = positions(&x);
            let handles = Constraints {
                anchors: anchors.clone(),
                handles: points
                    .iter()
                    .filter(|p| !anchors.contains(&p.0))
                    .map(|&(v, [u, w], _)| {
                        (v, frame.from_camera([u, w, frame.depth(x[v as usize])]))
                    })
                    .collect(),
                handle_weight: Weight::new(4.0),
                ..Default::default()
            };
            let y = solve(&mesh, Method::Lse, 1, None, &handles);
            let e = max_err(x, positions(&y));
            assert!(e <= tol, "{name}, {} anchors: {e}", anchors.len());
            assert!(max_err(x, rest) > 0.05);
        }
    }
}

/// `Σ_d ‖P_f (∇x_d − e_d)‖²` weighted by face area: the gradient method's
/// shape energy with identity targets (docs/algorithms.md §5.3), `P_f` the
/// projection on the rest face's plane; `x` is #V by 3.
fn gradient_shape_energy(mesh: &TriMesh, x: &[[f64; 3]]) -> f64 {
    let g = gradient_operator(mesh);
    let area = face_areas(mesh);
    let m = mesh.triangles.len();
    let mut gx = vec![[0.0; 3]; 3 * m];
    for (v, xv) in x.iter().enumerate() {
        for (&r, &gv) in g.row_idx_of_col_raw(v).iter().zip(g.val_of_col(v)) {
            for (acc, xd) in gx[r].iter_mut().zip(xv) {
                *acc += gv * xd;
            }
        }
    }
    let mut e = 0.0;
    for (f, t) in mesh.triangles.iter().enumerate() {
        let p = t.map(|i| Vector3::from(mesh.positions[i as usize]));
        let nf = (p[1] - p[0]).cross(&(p[2] - p[0])).normalize();
        // Row d: the gradient of coordinate d on face f.
        let grad = Matrix3::from_fn(|d, c| gx[c * m + f][d]);
        let tangent = Matrix3::identity() - nf * nf.transpose();
        e += area[f] * ((grad - Matrix3::identity()) * tangent).norm_squared();
    }
    e
}

/// `‖L x − L x_rest‖²` with the cotangent Laplacian of the method.
fn laplacian_distortion(mesh: &TriMesh, x: &[[f64; 3]]) -> f64 {
    let lap = Laplacian::new(mesh, &Topology::build(mesh), Weights::Cotangent);
    let l = lap.operator();
    let mut r = vec![[0.0; 3]; x.len()];
    for (c, (xc, rc)) in x.iter().zip(&mesh.positions).enumerate() {
        for (&i, &w) in l.row_idx_of_col_raw(c).iter().zip(l.val_of_col(c)) {
            for ((acc, a), b) in r[i].iter_mut().zip(xc).zip(rc) {
                *acc += w * (a - b);
            }
        }
    }
    r.iter().flatten().map(|v| v * v).sum()
}

// The energy and the constraint error include the sketch term: the reported
// energy is the method's distortion plus `Σ w |p − t|²` over the soft
// handles plus `Σ w |π(p) − (u, v)|²` over the points that apply, computed
// here directly in the view; `max_constraint_error` is the largest handle
// distance or in-view distance (sketch units). For the quadratic methods the
// reported energy is also minimal: a perturbation of the free vertices
// raises it by a second-order amount only.
#[test]
fn energy_and_constraint_error_count_the_sketch_term() {
    let mesh = strip();
    let rest = &mesh.positions;
    let topo = Topology::build(&mesh);
    let shape: Vec<[f64; 3]> = rest.iter().map(|&p| warp(p)).collect();
    let anchors = end(&mesh, 0);
    // Soft handles on the far end; sketch points pulling elsewhere, with
    // varied weights.
    let handles: Vec<(u32, [f64; 3])> = (0..rest.len() as u32)
        .filter(|&v| rest[v as usize][0] > 5.9)
        .map(|v| (v, add(rest[v as usize], 0.4, Vector3::new(0.2, 1.0, 0.5))))
        .collect();
    for (method, frame) in [
        (Method::Laplacian, oblique()),
        (Method::Arap, oblique()),
        (Method::Gradient, oblique()),
        (Method::Lse, plane(Plane::Yz)),
    ] {
        let mut points = sketch(&frame, &shape, &every(&mesh, 1, 3), 1.0);
        for (k, p) in points.iter_mut().enumerate() {
            p.2 = weight(0.5 + 0.25 * (k % 4) as f64);
        }
        // A point on an anchor does not count; one on a soft handle adds
        // to the handle's in-view pull.
        points.push((anchors[1], [9.0, 9.0], weight(3.0)));
        let [u, v] = frame.project(rest[handles[0].0 as usize]);
        points.push((handles[0].0, [u + 0.3, v - 0.2], weight(1.5)));
        let c = Constraints {
            anchors: anchors.clone(),
            handles: handles.clone(),
            handle_weight: Weight::new(2.5),
            projection: Some(projection(&frame, points.clone())),
            ..Default::default()
        };
        let out = solve(&mesh, method, 30, None, &c);
        let x = positions(&out);
        let applies = |v: u32| !anchors.contains(&v);
        let handle_term = |x: &[[f64; 3]]| -> f64 {
            handles
                .iter()
                .map(|&(v, t)| {
                    let p = x[v as usize];
                    2.5 * (0..3).map(|d| (p[d] - t[d]).powi(2)).sum::<f64>()
                })
                .sum()
        };
        let sketch_term = |x: &[[f64; 3]]| -> f64 {
            points
                .iter()
                .filter(|p| applies(p.0))
                .map(|&(v, t, w)| {
                    let [u, s] = frame.project(x[v as usize]);
                    w.get() * ((u - t[0]).powi(2) + (s - t[1]).powi(2))
                })
                .sum()
        };
        let distortion = |x: &[[f64; 3]]| match method {
            Method::Laplacian => laplacian_distortion(&mesh, x),
            Method::Arap => Arap::new(&mesh, &topo).energy(x),
            Method::Gradient => gradient_shape_energy(&mesh, x),
            Method::Lse => Lse::new(&mesh, &topo, Weights::Cotangent).distortion(x),
        };
        let energy = |x: &[[f64; 3]]| distortion(x) + handle_term(x) + sketch_term(x);
        let case = format!("{method:?}");
        let reported = out.solution.energy.unwrap();
        let direct = energy(x);
        assert!(
            sketch_term(x) > 1e-3 * direct,
            "{case}: the sketch term is negligible"
        );
        assert!(
            (reported - direct).abs() <= 1e-9 * direct,
            "{case}: energy {reported} against {direct}"
        );
        let l = layout(&mesh, &c);
        let soft = l.soft_energy(x);
        let direct_soft = handle_term(x) + sketch_term(x);
        assert!((soft - direct_soft).abs() <= 1e-12 * direct_soft, "{case}");

        let handle_error = handles
            .iter()
            .map(|&(v, t)| {
                let p = x[v as usize];
                (0..3).map(|d| (p[d] - t[d]).powi(2)).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max);
        let sketch_error = points
            .iter()
            .filter(|p| applies(p.0))
            .map(|&(v, t, _)| {
                let [u, s] = frame.project(x[v as usize]);
                ((u - t[0]).powi(2) + (s - t[1]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        let anchor_error = anchors
            .iter()
            .map(|&v| max_err(&x[v as usize..=v as usize], &rest[v as usize..=v as usize]))
            .fold(0.0, f64::max);
        assert!(
            anchor_error == 0.0,
            "{case}: an anchor moved by {anchor_error}"
        );
        let direct_max = handle_error.max(sketch_error);
        assert!(sketch_error > 1e-3, "{case}: the sketch is met exactly");
        for (what, e) in [
            ("outcome", out.max_constraint_error),
            ("layout", l.max_error(x)),
        ] {
            assert!(
                (e - direct_max).abs() <= 1e-12 * direct_max,
                "{case}: {what} max error {e} against {direct_max}"
            );
        }

        if method == Method::Arap {
            continue;
        }
        // Minimality: E(x ± ε d) − E(x) is second order in ε.
        let dir: Vec<[f64; 3]> = (0..rest.len())
            .map(|v| {
                if anchors.contains(&(v as u32)) {
                    [0.0; 3]
                } else {
                    let s = v as f64;
                    [(1.3 * s).sin(), (0.7 * s).cos(), (2.1 * s).sin()]
                }
            })
            .collect();
        let eps = 1e-3;
        let at = |s: f64| -> f64 {
            let y: Vec<[f64; 3]> = x
                .iter()
                .zip(&dir)
                .map(|(&p, d)| add(p, s, Vector3::from(*d)))
                .collect();
            energy(&y)
        };
        let (plus, minus) = (at(eps), at(-eps));
        let second = plus + minus - 2.0 * direct;
        assert!(second > 0.0, "{case}");
        assert!(
            (plus - minus).abs() <= 1e-4 * second,
            "{case}: first-order change {} against second-order {second}",
            plus - minus
        );
    }
}

// A vertex only in a degenerate face has no energy for laplacian and
// gradient, which eliminate it; as the first sketched vertex of a part held
// by its sketch alone, the depth gauge passes to the next sketched vertex:
// the answer is the one without the point on it, and that vertex keeps its
// depth.
#[test]
fn a_sketch_point_on_a_vertex_without_energy_does_not_free_the_depth() {
    let s = strip();
    let (a, b) = (s.positions[0], s.positions[1]);
    let mut p = vec![[
        0.5 * (a[0] + b[0]),
        0.5 * (a[1] + b[1]),
        0.5 * (a[2] + b[2]),
    ]];
    p.extend(s.positions.iter().copied());
    let mut t: Vec<[u32; 3]> = s.triangles.iter().map(|t| t.map(|i| i + 1)).collect();
    t.push([1, 2, 0]);
    let mesh = TriMesh::new(p, t).unwrap();
    let shape: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| warp(p)).collect();
    let others = every(&mesh, 3, 3);
    let with: Vec<u32> = [0].into_iter().chain(others.iter().copied()).collect();
    let frame = oblique();
    let tol = 1e-9 * diag(&mesh.positions);
    for method in [Method::Laplacian, Method::Gradient] {
        let c = sketched(&frame, sketch(&frame, &shape, &with, 1.0), &[]);
        assert_eq!(layout(&mesh, &c).projection().unwrap().gauge(), &[0]);
        let x = solve(&mesh, method, 1, None, &c);
        let y = solve(
            &mesh,
            method,
            1,
            None,
            &sketched(&frame, sketch(&frame, &shape, &others, 1.0), &[]),
        );
        let e = max_err(positions(&x), positions(&y));
        assert!(e <= tol, "{method:?}: {e}");
        let g = others[0] as usize;
        let e = (frame.depth(positions(&x)[g]) - frame.depth(mesh.positions[g])).abs();
        assert!(e <= tol, "{method:?}: the gauged depth moved by {e}");
        assert!(max_err(positions(&x), &mesh.positions) > 0.05);
    }
}
