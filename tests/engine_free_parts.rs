//! Parts that nothing holds (docs/algorithms.md §1.5): on a bar with a small
//! separate "mirror" near its top, anchoring and dragging the bar moves the
//! mirror with the bar's nearest vertices, for every method; `rest` keeps the
//! old behaviour, the ROI wins, and collinear neighbours fall back to a
//! translation.

use std::sync::Arc;

use deformd::deform::follow::NEIGHBOURS;
use deformd::deform::{Constraints, Deformer, FreeParts, Method, Outcome, Params, Weights};
use deformd::mesh::{templates, Topology, TriMesh};
use nalgebra::{Rotation3, Vector3};

const METHODS: [Method; 4] = [
    Method::Laplacian,
    Method::Lse,
    Method::Arap,
    Method::Gradient,
];

/// The built-in bar (y from 0 to 1) and, beside its top, the built-in
/// sphere scaled to radius `r` around `centre`: two components, the bar's
/// vertices first.
fn bar_and_mirror(centre: [f64; 3], r: f64) -> TriMesh {
    let bar = templates::builtin("bar").unwrap();
    let sphere = templates::builtin("sphere").unwrap();
    merge(&bar, &sphere, |p| {
        [
            centre[0] + 2.0 * r * p[0],
            centre[1] + 2.0 * r * p[1],
            centre[2] + 2.0 * r * p[2],
        ]
    })
}

/// `a` and `b` (its positions mapped by `f`) as one mesh.
fn merge(a: &TriMesh, b: &TriMesh, f: impl Fn([f64; 3]) -> [f64; 3]) -> TriMesh {
    let o = a.positions.len() as u32;
    let mut p = a.positions.clone();
    p.extend(b.positions.iter().map(|&q| f(q)));
    let mut t = a.triangles.clone();
    t.extend(b.triangles.iter().map(|t| t.map(|i| i + o)));
    TriMesh::new(p, t).unwrap()
}

struct Case {
    mesh: Arc<TriMesh>,
    topology: Arc<Topology>,
    /// Vertices of the mirror.
    part: Vec<usize>,
}

impl Case {
    fn new(mesh: TriMesh) -> Case {
        let topology = Topology::build(&mesh);
        assert_eq!(topology.component_count(), 2);
        let part = (0..mesh.positions.len())
            .filter(|&v| topology.component_of(v) == Some(1))
            .collect();
        Case {
            mesh: Arc::new(mesh),
            topology: Arc::new(topology),
            part,
        }
    }

    fn mirror() -> Case {
        Case::new(bar_and_mirror([0.17, 0.88, 0.0], 0.05))
    }

    fn deformer(&self, method: Method) -> Deformer {
        let params = Params {
            method,
            weights: Weights::Cotangent,
            iterations: 30,
            tolerance: 0.0,
        };
        Deformer::new(self.mesh.clone(), self.topology.clone(), params)
    }

    fn rest(&self) -> &[[f64; 3]] {
        &self.mesh.positions
    }

    /// The bar's vertices with `y` in `range`.
    fn bar_where(&self, range: std::ops::RangeInclusive<f64>) -> Vec<u32> {
        (0..self.rest().len())
            .filter(|&v| self.topology.component_of(v) == Some(0))
            .filter(|&v| range.contains(&self.rest()[v][1]))
            .map(|v| v as u32)
            .collect()
    }

    /// The bar's bottom anchored and its top taken by `f`.
    fn drag(&self, f: impl Fn([f64; 3]) -> [f64; 3]) -> Constraints {
        Constraints {
            anchors: self.bar_where(-1.0..=0.02),
            handles: self
                .bar_where(0.98..=2.0)
                .into_iter()
                .map(|v| (v, f(self.rest()[v as usize])))
                .collect(),
            ..Default::default()
        }
    }

    /// The `NEIGHBOURS` bar vertices nearest to the mirror at rest, by brute force.
    fn nearest(&self) -> Vec<usize> {
        let dist = |h: usize| {
            self.part
                .iter()
                .map(|&c| (v3(self.rest()[h]) - v3(self.rest()[c])).norm())
                .fold(f64::INFINITY, f64::min)
        };
        let mut held: Vec<(f64, usize)> = (0..self.rest().len())
            .filter(|&v| self.topology.component_of(v) == Some(0))
            .map(|v| (dist(v), v))
            .collect();
        held.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        held.truncate(NEIGHBOURS);
        held.into_iter().map(|(_, v)| v).collect()
    }

    fn diagonal(&self) -> f64 {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in self.rest() {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        (v3(hi) - v3(lo)).norm()
    }

    /// Mean displacement of `set` in `x`.
    fn mean_disp(&self, x: &[[f64; 3]], set: &[usize]) -> Vector3<f64> {
        set.iter()
            .map(|&v| v3(x[v]) - v3(self.rest()[v]))
            .sum::<Vector3<f64>>()
            / set.len() as f64
    }
}

fn v3(p: [f64; 3]) -> Vector3<f64> {
    Vector3::from(p)
}

fn solve(d: &mut Deformer, c: &Constraints, what: &str) -> Outcome {
    let out = d.deform(c).unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.solution
            .positions
            .iter()
            .flatten()
            .all(|x| x.is_finite()),
        "{what}: not finite"
    );
    out
}

/// Where a handle goes from its rest position.
type Move = dyn Fn([f64; 3]) -> [f64; 3];

fn translate(t: [f64; 3]) -> impl Fn([f64; 3]) -> [f64; 3] {
    move |p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]]
}

/// A rotation by `angle` about z through (0, 1, 0), the bar's top.
fn bend(angle: f64) -> impl Fn([f64; 3]) -> [f64; 3] {
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), angle);
    move |p| {
        let pivot = Vector3::new(0.0, 1.0, 0.0);
        let q = r * (v3(p) - pivot) + pivot + Vector3::new(-0.3, -0.1, 0.0);
        [q.x, q.y, q.z]
    }
}

/// The acceptance criterion: when the mirror's nearest bar vertices move
/// by more than 1% of the diagonal, its mean displacement is within half of
/// theirs of it.
#[test]
fn the_mirror_moves_with_the_nearest_vertices_of_the_bar() {
    let case = Case::mirror();
    let near = case.nearest();
    let moves: [(&str, Box<Move>); 3] = [
        ("translate", Box::new(translate([0.3, 0.05, -0.2]))),
        ("bend", Box::new(bend(0.6))),
        ("bend back", Box::new(bend(-0.4))),
    ];
    for method in METHODS {
        for (name, f) in &moves {
            let what = format!("{method:?} {name}");
            let mut d = case.deformer(method);
            let c = case.drag(f);
            let out = solve(&mut d, &c, &what);
            let x = &out.solution.positions;
            let n = case.mean_disp(x, &near);
            let p = case.mean_disp(x, &case.part);
            assert!(
                n.norm() > 0.01 * case.diagonal(),
                "{what}: the neighbours moved by {}",
                n.norm()
            );
            assert!(
                (p - n).norm() <= 0.5 * n.norm(),
                "{what}: part {p:?}, neighbours {n:?}"
            );
            // The part moved rigidly: its edge lengths are kept.
            let t = &case.mesh.triangles[case.mesh.triangles.len() - 1];
            let (a, b) = (t[0] as usize, t[1] as usize);
            let rest_len = (v3(case.rest()[a]) - v3(case.rest()[b])).norm();
            let len = (v3(x[a]) - v3(x[b])).norm();
            assert!(
                (len - rest_len).abs() < 1e-12,
                "{what}: {len} vs {rest_len}"
            );
            // Handles are met: the part is not counted as a constraint.
            assert!(
                out.max_constraint_error < 1e-6,
                "{what}: {}",
                out.max_constraint_error
            );
        }
    }
}

/// When the whole bar translates, the mirror translates with it exactly.
#[test]
fn a_translated_bar_carries_the_mirror_exactly() {
    let case = Case::mirror();
    let t = [0.25, -0.4, 0.1];
    for method in METHODS {
        let mut d = case.deformer(method);
        let c = Constraints {
            handles: case
                .bar_where(-1.0..=2.0)
                .into_iter()
                .filter(|&v| case.rest()[v as usize][1] < 0.02 || case.rest()[v as usize][1] > 0.98)
                .map(|v| (v, translate(t)(case.rest()[v as usize])))
                .collect(),
            ..Default::default()
        };
        let x = solve(&mut d, &c, &format!("{method:?}")).solution.positions;
        let e = case
            .part
            .iter()
            .map(|&v| (v3(x[v]) - v3(translate(t)(case.rest()[v]))).norm())
            .fold(0.0, f64::max);
        assert!(e < 1e-9, "{method:?}: {e}");
    }
}

/// `rest` is the old behaviour: the mirror stays, and the bar's answer is
/// the same as with `follow` (following never changes the held solution).
#[test]
fn rest_keeps_the_mirror_where_it_was() {
    let case = Case::mirror();
    for method in METHODS {
        let follow = case.drag(bend(0.5));
        let rest = Constraints {
            free_parts: FreeParts::Rest,
            ..follow.clone()
        };
        let a = solve(&mut case.deformer(method), &follow, "follow");
        let b = solve(&mut case.deformer(method), &rest, "rest");
        let (x, y) = (&a.solution.positions, &b.solution.positions);
        for &v in &case.part {
            assert_eq!(y[v], case.rest()[v], "{method:?}: vertex {v} moved");
            assert_ne!(x[v], case.rest()[v], "{method:?}: vertex {v} stayed");
        }
        let bar = case.bar_where(-1.0..=2.0);
        assert!(
            bar.iter().all(|&v| x[v as usize] == y[v as usize]),
            "{method:?}"
        );
        assert_eq!(a.max_constraint_error, b.max_constraint_error, "{method:?}");
        assert_eq!(a.solution.energy, b.solution.energy, "{method:?}");
    }
}

/// The ROI wins: a free part entirely outside it stays at rest; inside it, it follows.
#[test]
fn a_free_part_outside_the_roi_stays() {
    let case = Case::mirror();
    let bar: Vec<u32> = case.bar_where(-1.0..=2.0);
    let all: Vec<u32> = (0..case.rest().len() as u32).collect();
    for method in [Method::Laplacian, Method::Arap] {
        let outside = Constraints {
            roi: Some(bar.clone()),
            ..case.drag(bend(0.5))
        };
        let x = solve(&mut case.deformer(method), &outside, "outside")
            .solution
            .positions;
        assert!(
            case.part.iter().all(|&v| x[v] == case.rest()[v]),
            "{method:?}"
        );
        let inside = Constraints {
            roi: Some(all.clone()),
            ..case.drag(bend(0.5))
        };
        let x = solve(&mut case.deformer(method), &inside, "inside")
            .solution
            .positions;
        assert!(
            case.part.iter().all(|&v| x[v] != case.rest()[v]),
            "{method:?}"
        );
    }
}

/// A part whose nearest held vertices lie on one line follows their mean
/// translation and stays finite, whatever the held line does.
#[test]
fn collinear_neighbours_give_a_finite_translation() {
    // Held: the bar (anchored) and a ribbon of zero-area triangles on a
    // line, all handled; free: a small sphere next to the ribbon.
    let bar = templates::builtin("bar").unwrap();
    let k = 60u32;
    let ribbon = TriMesh::new(
        (0..=k).map(|i| [2.0 + 0.01 * i as f64, 0.5, 0.0]).collect(),
        (0..k - 1).map(|i| [i, i + 1, i + 2]).collect(),
    )
    .unwrap();
    let held = merge(&bar, &ribbon, |p| p);
    let sphere = templates::builtin("sphere").unwrap();
    let mesh = merge(&held, &sphere, |p| {
        [2.3 + 0.04 * p[0], 0.56 + 0.04 * p[1], 0.04 * p[2]]
    });
    let topology = Topology::build(&mesh);
    assert_eq!(topology.component_count(), 3);
    let nb = bar.positions.len();
    let line: Vec<usize> = (nb..nb + ribbon.positions.len()).collect();
    let part: Vec<usize> = (nb + ribbon.positions.len()..mesh.positions.len()).collect();
    let rest = mesh.positions.clone();
    let (mesh, topology) = (Arc::new(mesh), Arc::new(topology));
    let shift = Vector3::new(0.1, 0.2, -0.3);
    for method in [Method::Laplacian, Method::Arap] {
        let params = Params {
            method,
            ..Default::default()
        };
        let mut d = Deformer::new(mesh.clone(), topology.clone(), params);
        // The line translates: a rotation about it would not be determined
        // by its vertices, so the part only translates, by as much.
        let c = Constraints {
            anchors: (0..nb as u32).collect(),
            handles: line
                .iter()
                .map(|&v| {
                    let q = v3(rest[v]) + shift;
                    (v as u32, [q.x, q.y, q.z])
                })
                .collect(),
            ..Default::default()
        };
        let x = solve(&mut d, &c, &format!("{method:?}")).solution.positions;
        let e = part
            .iter()
            .map(|&v| (v3(x[v]) - v3(rest[v]) - shift).norm())
            .fold(0.0, f64::max);
        assert!(e < 1e-12, "{method:?}: {e}");
    }
}

/// The neighbour sets are built once per free set: a second solve with new
/// targets reuses them, and a layout where the mirror is anchored does not
/// move it.
#[test]
fn neighbour_sets_follow_the_free_set() {
    let case = Case::mirror();
    let mut d = case.deformer(Method::Laplacian);
    let a = solve(&mut d, &case.drag(bend(0.3)), "first");
    let b = solve(&mut d, &case.drag(bend(-0.3)), "second");
    assert!(!b.refactorized);
    let (x, y) = (&a.solution.positions, &b.solution.positions);
    assert!(case.part.iter().all(|&v| x[v] != y[v]));
    let mut anchored = case.drag(bend(0.3));
    anchored.anchors.extend(case.part.iter().map(|&v| v as u32));
    let z = solve(&mut d, &anchored, "anchored").solution.positions;
    assert!(case.part.iter().all(|&v| z[v] == case.rest()[v]));
    let w = solve(&mut d, &case.drag(bend(0.3)), "again")
        .solution
        .positions;
    assert_eq!(&w, x);
}
