//! The staged `Deformer` API (precompute / preprocess / deform, as CGAL's
//! `Surface_mesh_deformation`): a factorization happens in `preprocess` only
//! when the constrained set or a weight changed, `needs_factorization` says so
//! in advance, iterations and tolerance are arguments of the solve, and a
//! solve for a layout that was not prepared is an error, not a panic.

use std::sync::Arc;

use deformd::deform::{
    Constraints, DeformError, Deformer, Layout, Method, Params, SolverError, Weights,
};
use deformd::mesh::{templates, Topology};

fn bar(method: Method) -> Deformer {
    let mesh = Arc::new(templates::builtin("bar").expect("built-in bar"));
    let topology = Arc::new(Topology::build(&mesh));
    let params = Params {
        method,
        weights: Weights::Cotangent,
        iterations: 7,
        tolerance: 0.0,
    };
    Deformer::new(mesh, topology, params)
}

/// The bottom of the bar anchored, its top moved by `dx` (or, with `more`,
/// also the vertices just below the top: another constrained set).
fn bend(d: &Deformer, dx: f64, more: bool) -> Constraints {
    let p = &d.mesh().positions;
    let top = if more { 0.9 } else { 0.98 };
    Constraints {
        anchors: (0..p.len() as u32)
            .filter(|&v| p[v as usize][1] < 0.02)
            .collect(),
        handles: (0..p.len() as u32)
            .filter(|&v| p[v as usize][1] > top)
            .map(|v| {
                let q = p[v as usize];
                (v, [q[0] + dx, q[1], q[2]])
            })
            .collect(),
        ..Default::default()
    }
}

fn not_prepared(r: Result<deformd::deform::Outcome, DeformError>) -> bool {
    r == Err(DeformError::Solver(SolverError::NotPrepared))
}

#[test]
fn preprocess_factorizes_once_and_the_next_deformation_reports_it() {
    let mut d = bar(Method::Arap);
    let rest = d.mesh().positions.clone();
    let l1 = d.layout(&bend(&d, 0.3, false)).unwrap();
    assert!(d.needs_factorization(&l1));
    assert!(not_prepared(d.deform_prepared(&l1, 5, 0.0)));
    assert_eq!(d.positions(), &rest[..], "a refused solve moves nothing");

    assert!(d.preprocess(&l1).unwrap());
    assert!(!d.needs_factorization(&l1));
    assert!(!d.preprocess(&l1).unwrap(), "same key: nothing to do");
    let first = d.deform_prepared(&l1, 5, 0.0).unwrap();
    assert!(first.refactorized && first.factorize_s > 0.0);
    assert_eq!(first.solution.iterations, 5);
    assert!(first.max_constraint_error < 1e-9);
    assert_eq!(d.positions(), &first.solution.positions[..]);

    // New targets for the same set: resolved by the deformer or on their own,
    // the layout fits the factorization and solves the same.
    let c2 = bend(&d, -0.2, false);
    let stamped = d.layout(&c2).unwrap();
    let plain = Layout::resolve(&rest, &Topology::build(d.mesh()), &c2).unwrap();
    assert_eq!(stamped, plain);
    assert!(!d.needs_factorization(&stamped) && !d.needs_factorization(&plain));
    d.reset();
    let a = d.deform_prepared(&stamped, 3, 0.0).unwrap();
    d.reset();
    let b = d.deform_prepared(&plain, 3, 0.0).unwrap();
    assert!(!a.refactorized && a.factorize_s == 0.0);
    assert_eq!(a.solution.iterations, 3);
    assert_eq!(a.solution, b.solution);

    // Another constrained set is not prepared until preprocessed; afterwards
    // the first layout no longer fits.
    let l3 = d.layout(&bend(&d, 0.3, true)).unwrap();
    assert!(d.needs_factorization(&l3));
    assert!(not_prepared(d.deform_prepared(&l3, 1, 0.0)));
    assert!(d.preprocess(&l3).unwrap());
    assert!(d.needs_factorization(&l1));
    assert!(not_prepared(d.deform_prepared(&l1, 1, 0.0)));
    assert!(d.deform_prepared(&l3, 1, 0.0).unwrap().refactorized);
}

#[test]
fn deform_is_the_three_stages_with_the_default_iterations() {
    for method in [Method::Laplacian, Method::Lse, Method::Arap] {
        let mut staged = bar(method);
        let mut whole = bar(method);
        let c = bend(&staged, 0.25, false);
        let layout = staged.layout(&c).unwrap();
        assert!(staged.preprocess(&layout).unwrap());
        let (it, tol) = (staged.params().iterations, staged.params().tolerance);
        let a = staged.deform_prepared(&layout, it, tol).unwrap();
        let b = whole.deform(&c).unwrap();
        assert_eq!(a.solution, b.solution, "{method:?}");
        assert!(a.refactorized && b.refactorized);
        let expected = if method == Method::Arap { 7 } else { 1 };
        assert_eq!(b.solution.iterations, expected, "{method:?}");
        assert!(!whole.deform(&c).unwrap().refactorized);
    }
}

#[test]
fn the_tolerance_of_the_solve_stops_arap_early() {
    let mut d = bar(Method::Arap);
    let layout = d.layout(&bend(&d, 0.4, false)).unwrap();
    d.preprocess(&layout).unwrap();
    let all = d.deform_prepared(&layout, 40, 0.0).unwrap();
    d.reset();
    let early = d.deform_prepared(&layout, 40, 1e-2).unwrap();
    assert_eq!(all.solution.iterations, 40);
    assert!(early.solution.iterations > 1 && early.solution.iterations < 40);
    // Iterations are clamped to at least one.
    d.reset();
    assert_eq!(
        d.deform_prepared(&layout, 0, 0.0)
            .unwrap()
            .solution
            .iterations,
        1
    );
}

#[test]
fn a_refused_factorization_leaves_nothing_prepared() {
    let mut d = bar(Method::Laplacian);
    let layout = d.layout(&bend(&d, 0.3, false)).unwrap();
    d.set_factor_limit(1);
    let e = d.preprocess(&layout).unwrap_err();
    assert!(matches!(
        e,
        DeformError::Solver(SolverError::TooLarge { limit: 1, .. })
    ));
    assert!(d.needs_factorization(&layout));
    assert_eq!(d.factor_bytes(), 0);
    assert!(not_prepared(d.deform_prepared(&layout, 1, 0.0)));
    d.set_factor_limit(usize::MAX);
    assert!(d.preprocess(&layout).unwrap());
    assert!(d.deform_prepared(&layout, 1, 0.0).unwrap().refactorized);
    assert!(d.factor_bytes() > 0 && d.factor_len() > 0);
}

#[test]
fn a_layout_of_another_mesh_is_refused() {
    let mut d = bar(Method::Arap);
    let other = templates::builtin("bar").unwrap();
    let small =
        deformd::mesh::TriMesh::new(other.positions[..3].to_vec(), vec![[0, 1, 2]]).unwrap();
    let layout = Layout::resolve(
        &small.positions,
        &Topology::build(&small),
        &Constraints {
            anchors: vec![0],
            ..Default::default()
        },
    )
    .unwrap();
    assert!(d.needs_factorization(&layout));
    assert!(matches!(
        d.preprocess(&layout),
        Err(DeformError::Solver(SolverError::Shape(_)))
    ));
    assert!(not_prepared(d.deform_prepared(&layout, 1, 0.0)));
}
