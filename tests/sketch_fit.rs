//! Sketch fitting end to end in the library, on sketches generated from known
//! truth: a built-in template moved by a known similarity (and bent by a known
//! smooth bend), its outline projected into the view as strokes, and
//! correspondences at known vertices (docs/algorithms.md §6, §10–11).

use std::sync::Arc;

use deformd::deform::{Constraints, Deformer, Method, Params, Weight};
use deformd::mesh::{templates, Topology, TriMesh};
use deformd::sketch::contour::ContourExtractor;
use deformd::sketch::fit::{fit, FitOptions, Sketch};
use deformd::sketch::stroke::{Smoothing, Stroke};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// `p ↦ s R p + t`.
struct Similarity {
    s: f64,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Similarity {
    fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.s * (self.r * Vector3::from(p)) + self.t;
        [q.x, q.y, q.z]
    }
}

/// Bend the cylinder's axis (+y, 0..1) onto an arc of radius `radius` in the xy plane.
fn bend(p: [f64; 3], radius: f64) -> [f64; 3] {
    let theta = p[1] / radius;
    let r = radius - p[0];
    [radius - r * theta.cos(), r * theta.sin(), p[2]]
}

/// The outline of `positions` under `frame` as counter-clockwise strokes,
/// and the outline's vertices with their projections.
fn outline_strokes(
    mesh: &TriMesh,
    positions: &[[f64; 3]],
    frame: &Frame,
) -> (Vec<Stroke>, Vec<(u32, [f64; 2])>) {
    let x = ContourExtractor::new(mesh);
    let outline = x.extract(positions, frame).unwrap().outline;
    let mut strokes = Vec::new();
    let mut points = Vec::new();
    for c in 0..outline.chains.len() {
        let chain = outline.chain_points(c);
        let mut pts: Vec<[f64; 2]> = chain.iter().map(|p| p.position).collect();
        let area: f64 = (0..pts.len())
            .map(|i| {
                let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        if area < 0.0 {
            pts.reverse();
        }
        points.extend(chain.iter().map(|p| (p.vertex, p.position)));
        strokes.push(Stroke {
            points: pts,
            closed: outline.chains[c].closed,
        });
    }
    (strokes, points)
}

fn rms_of(mesh: &TriMesh, positions: &[[f64; 3]], sketch: &Sketch) -> f64 {
    let outline = ContourExtractor::new(mesh)
        .extract(positions, &sketch.frame)
        .unwrap()
        .outline;
    deformd::sketch::contour::outline_rms(&sketch.samples(), &outline).unwrap()
}

/// `k` outline vertices spread along the outline (every len/k-th).
fn spread(points: &[(u32, [f64; 2])], k: usize) -> Vec<(usize, [f64; 2], u32)> {
    (0..k)
        .map(|i| {
            let (v, p) = points[i * points.len() / k];
            (0, p, v)
        })
        .collect()
}

/// Six outline vertices of a cylinder seen in the xy plane: on both sides
/// (rest x = ±radius, z = 0) near the ends and in the middle of the axis.
fn sides(mesh: &TriMesh, outline: &[(u32, [f64; 2])]) -> Vec<(usize, [f64; 2], u32)> {
    let mut out = Vec::new();
    for side in [-1.0, 1.0] {
        for y in [0.05, 0.5, 0.95] {
            let &(v, p) = outline
                .iter()
                .filter(|(v, _)| mesh.positions[*v as usize][0] * side > 0.0)
                .min_by(|a, b| {
                    let d = |v: u32| {
                        let q = mesh.positions[v as usize];
                        (q[1] - y).abs() + q[2].abs()
                    };
                    d(a.0).total_cmp(&d(b.0))
                })
                .unwrap();
            out.push((0, p, v));
        }
    }
    out
}

#[test]
fn alignment_recovers_a_known_similarity() {
    let mesh = templates::builtin("cylinder").unwrap();
    let frame_view = View::Plane(Plane::Xy);
    let frame = Frame::new(&frame_view).unwrap();
    let truth = Similarity {
        s: 1.3,
        r: *Rotation3::from_euler_angles(0.2, -0.3, 0.4).matrix(),
        t: Vector3::new(0.5, -0.2, 0.1),
    };
    let moved: Vec<[f64; 3]> = mesh.positions.iter().map(|&p| truth.apply(p)).collect();
    let (strokes, points) = outline_strokes(&mesh, &moved, &frame);
    let pairs = spread(&points, 6);
    let sketch = Sketch::new(
        &frame_view,
        &strokes,
        &Smoothing::NONE,
        &pairs,
        mesh.vertex_count(),
    )
    .unwrap();
    let centroid = [0.0, 0.5, 0.0];
    let a = sketch.align(&mesh.positions, centroid).unwrap();
    let diag = sketch.diagonal();
    for &(_, p, v) in &pairs {
        let q = frame.project(a.apply(mesh.positions[v as usize]));
        let e = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
        assert!(e <= 1e-6 * diag, "projected error {e}");
    }
    assert!((a.similarity.scale - truth.s).abs() < 0.01 * truth.s);
    let rel = a.similarity.rotation.transpose() * truth.r;
    let angle = Rotation3::from_matrix_unchecked(rel).angle().to_degrees();
    assert!(angle < 1.0, "rotation off by {angle} degrees");
}

#[test]
fn gradient_arap_and_lse_fit_a_bent_cylinder() {
    let mesh = templates::builtin("cylinder").unwrap();
    let topology = Topology::build(&mesh);
    let view = View::Plane(Plane::Xy);
    let frame = Frame::new(&view).unwrap();
    let truth = Similarity {
        s: 1.1,
        r: *Rotation3::from_euler_angles(0.0, 0.0, 0.3).matrix(),
        t: Vector3::new(0.2, 0.1, 0.0),
    };
    let bent: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|&p| truth.apply(bend(p, 1.5)))
        .collect();
    let (strokes, points) = outline_strokes(&mesh, &bent, &frame);
    let pairs = sides(&mesh, &points);
    let sketch = Sketch::new(
        &view,
        &strokes,
        &Smoothing::NONE,
        &pairs,
        mesh.vertex_count(),
    )
    .unwrap();
    let diag = sketch.diagonal();
    let before = rms_of(&mesh, &mesh.positions, &sketch);
    // Align first: the aligned rest becomes the deformers' rest.
    let a = sketch.align(&mesh.positions, [0.0, 0.5, 0.0]).unwrap();
    let aligned = TriMesh::new(
        mesh.positions.iter().map(|&p| a.apply(p)).collect(),
        mesh.triangles.clone(),
    )
    .unwrap();
    let aligned = Arc::new(aligned);
    let topology = Arc::new(topology);
    let mut results = Vec::new();
    for (method, bound) in [
        (Method::Gradient, 0.01),
        (Method::Arap, 0.02),
        (Method::Lse, 0.02),
    ] {
        let mut d = Deformer::new(
            aligned.clone(),
            topology.clone(),
            Params {
                method,
                ..Params::default()
            },
        );
        let options = FitOptions {
            weight: Weight::new(5.0).unwrap(),
            auto_correspond: false,
            rotations: method == Method::Gradient,
        };
        let out = fit(
            &sketch,
            &aligned,
            &topology,
            &Constraints::default(),
            &options,
            |c| {
                d.deform(c)
                    .map(|o| (o.max_constraint_error, o.solution.positions))
            },
        )
        .unwrap();
        println!(
            "{method:?}: fit RMS {:.3e} ({:.3}% of the diagonal), before {:.3e}, rounds {}, max pin error {:.3e}",
            out.rms,
            100.0 * out.rms / diag,
            before,
            out.rounds,
            out.outcome
        );
        results.push((method, out.rms, bound));
    }
    for (method, rms, bound) in results {
        assert!(rms < bound * diag, "{method:?}: RMS {rms}");
        assert!(rms * 5.0 < before, "{method:?}");
    }
}
