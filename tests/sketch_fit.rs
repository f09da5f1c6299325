//! Sketch fitting end to end in the library, on sketches generated from known
//! truth: a built-in template moved by a known similarity (and bent by a known
//! smooth bend), its outline projected into the view as strokes, and
//! correspondences at known vertices (docs/algorithms.md §6, §10–11).

use std::sync::Arc;

use deformd::deform::{Constraints, Deformer, Method, Params, Weight};
use deformd::mesh::io::{Asset, Format};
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

/// An outline vertex: its index, its projection and the stroke it is on.
type OutlineVertex = (u32, [f64; 2], usize);

/// The outline of `positions` under `frame` as strokes in the outline's own
/// direction (outward normals on the right: counter-clockwise), and the
/// outline's vertices with their projections and strokes.
fn outline_strokes(
    mesh: &TriMesh,
    positions: &[[f64; 3]],
    frame: &Frame,
) -> (Vec<Stroke>, Vec<OutlineVertex>) {
    let x = ContourExtractor::new(mesh);
    let outline = x.extract(positions, frame).unwrap().outline;
    let mut strokes = Vec::new();
    let mut points = Vec::new();
    for c in 0..outline.chains.len() {
        let chain = outline.chain_points(c);
        let pts: Vec<[f64; 2]> = chain.iter().map(|p| p.position).collect();
        if outline.chains[c].closed {
            let area: f64 = (0..pts.len())
                .map(|i| {
                    let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                    a[0] * b[1] - b[0] * a[1]
                })
                .sum();
            assert!(area > 0.0, "a closed outline runs counter-clockwise");
        }
        points.extend(chain.iter().map(|p| (p.vertex, p.position, c)));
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

/// `k` outline vertices spread along the outline (every len/k-th), on their strokes.
fn spread(points: &[OutlineVertex], k: usize) -> Vec<(usize, [f64; 2], u32)> {
    (0..k)
        .map(|i| {
            let (v, p, s) = points[i * points.len() / k];
            (s, p, v)
        })
        .collect()
}

/// Six outline vertices of a cylinder seen in the xy plane: on both sides
/// (rest x = ±radius, z = 0) near the ends and in the middle of the axis.
fn sides(mesh: &TriMesh, outline: &[OutlineVertex]) -> Vec<(usize, [f64; 2], u32)> {
    let mut out = Vec::new();
    for side in [-1.0, 1.0] {
        for y in [0.05, 0.5, 0.95] {
            let &(v, p, s) = outline
                .iter()
                .filter(|(v, _, _)| mesh.positions[*v as usize][0] * side > 0.0)
                .min_by(|a, b| {
                    let d = |v: u32| {
                        let q = mesh.positions[v as usize];
                        (q[1] - y).abs() + q[2].abs()
                    };
                    d(a.0).total_cmp(&d(b.0))
                })
                .unwrap();
            out.push((s, p, v));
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

/// Bend spot's long axis (+z) onto an arc of radius `radius` in the yz plane.
fn bend_z(p: [f64; 3], radius: f64) -> [f64; 3] {
    let theta = p[2] / radius;
    let r = radius - p[1];
    [p[0], radius - r * theta.cos(), r * theta.sin()]
}

/// Automatic correspondences (§11.3) on spot, bent along its length, moved by
/// a similarity and seen from the side, with only 4 user pairs: every method
/// ends below 2% of the sketch diagonal, well below the fit with the 4 pairs
/// alone.
#[test]
fn automatic_correspondences_fit_a_bent_spot_from_four_pairs() {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/meshes/spot.obj"
    ))
    .unwrap();
    let mesh = Asset::import(&bytes, Format::Obj, 1 << 20)
        .unwrap()
        .mesh()
        .clone();
    let view = View::Plane(Plane::Yz);
    let frame = Frame::new(&view).unwrap();
    let truth = Similarity {
        s: 1.2,
        r: *Rotation3::from_euler_angles(0.1, 0.2, -0.15).matrix(),
        t: Vector3::new(0.1, -0.2, 0.3),
    };
    let bent: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|&p| truth.apply(bend_z(p, 1.75)))
        .collect();
    let (strokes, points) = outline_strokes(&mesh, &bent, &frame);
    let pairs = spread(&points, 4);
    let sketch = Sketch::new(
        &view,
        &strokes,
        &Smoothing::NONE,
        &pairs,
        mesh.vertex_count(),
    )
    .unwrap();
    let diag = sketch.diagonal();
    let n = mesh.vertex_count() as f64;
    let centroid = mesh.positions.iter().fold([0.0; 3], |c, p| {
        [c[0] + p[0] / n, c[1] + p[1] / n, c[2] + p[2] / n]
    });
    let a = sketch.align(&mesh.positions, centroid).unwrap();
    let aligned = Arc::new(
        TriMesh::new(
            mesh.positions.iter().map(|&p| a.apply(p)).collect(),
            mesh.triangles.clone(),
        )
        .unwrap(),
    );
    let topology = Arc::new(Topology::build(&aligned));
    let aligned_rms = rms_of(&mesh, &aligned.positions, &sketch);
    for method in [Method::Gradient, Method::Lse, Method::Arap] {
        let mut rms = [0.0; 2];
        for (k, auto_correspond) in [false, true].into_iter().enumerate() {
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
                auto_correspond,
                rotations: method == Method::Gradient,
            };
            let out = fit(
                &sketch,
                &aligned,
                &topology,
                &Constraints::default(),
                &options,
                |c| d.deform(c).map(|o| ((), o.solution.positions)),
            )
            .unwrap();
            assert_eq!(out.rounds == 1, !auto_correspond, "{method:?}");
            rms[k] = out.rms;
            println!(
                "{method:?} auto {auto_correspond}: fit RMS {:.3}% of the diagonal (aligned {:.3}%), rounds {}, matched {}",
                100.0 * out.rms / diag,
                100.0 * aligned_rms / diag,
                out.rounds,
                out.matched
            );
        }
        assert!(rms[1] < 0.02 * diag, "{method:?}: RMS {}", rms[1]);
        assert!(rms[1] * 2.0 < rms[0], "{method:?}: {rms:?}");
    }
}
