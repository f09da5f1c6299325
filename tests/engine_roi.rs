//! Region of interest, for every method: vertices outside the ROI are fixed at
//! rest and drop out of the system; inside it the method deforms as usual.

use std::sync::Arc;

use deformd::deform::{Constraints, Deformer, Method, Params, Weights};
use deformd::mesh::{templates, Topology};

fn bar_deformer(method: Method) -> Deformer {
    let mesh = Arc::new(templates::builtin("bar").expect("built-in bar"));
    let topology = Arc::new(Topology::build(&mesh));
    let params = Params {
        method,
        weights: Weights::Cotangent,
        iterations: 10,
        tolerance: 0.0,
    };
    Deformer::new(mesh, topology, params)
}

/// The bar's top end moved along +x, with only the upper half free to follow.
fn roi_case(d: &Deformer) -> Constraints {
    let p = &d.mesh().positions;
    let roi = (0..p.len() as u32)
        .filter(|&v| p[v as usize][1] > 0.5)
        .collect();
    let handles = (0..p.len() as u32)
        .filter(|&v| p[v as usize][1] > 0.98)
        .map(|v| {
            let q = p[v as usize];
            (v, [q[0] + 0.2, q[1], q[2]])
        })
        .collect();
    Constraints {
        handles,
        roi: Some(roi),
        ..Default::default()
    }
}

#[test]
fn outside_the_roi_nothing_moves_inside_it_the_method_deforms() {
    for method in [Method::Laplacian, Method::Lse, Method::Arap] {
        let mut d = bar_deformer(method);
        let c = roi_case(&d);
        let rest = d.mesh().positions.clone();
        let out = d.deform(&c).expect("solvable");
        let x = &out.solution.positions;
        assert!(x.iter().flatten().all(|v| v.is_finite()), "{method:?}");
        assert!(out.max_constraint_error < 1e-9, "{method:?}");
        let roi = c.roi.as_ref().unwrap();
        let mut inside = vec![false; rest.len()];
        for &v in roi {
            inside[v as usize] = true;
        }
        for v in 0..rest.len() {
            if !inside[v] {
                assert_eq!(
                    x[v], rest[v],
                    "{method:?}: vertex {v} outside the ROI moved"
                );
            }
        }
        // Free vertices between the ROI border (y = 0.5) and the handles follow.
        let middle: Vec<usize> = (0..rest.len())
            .filter(|&v| rest[v][1] > 0.7 && rest[v][1] < 0.9)
            .collect();
        let moved = middle
            .iter()
            .map(|&v| x[v][0] - rest[v][0])
            .fold(f64::INFINITY, f64::min);
        assert!(
            moved > 0.01,
            "{method:?}: the ROI interior did not follow ({moved})"
        );
    }
}

#[test]
fn a_smaller_roi_means_a_smaller_system() {
    let mut whole = bar_deformer(Method::Arap);
    let mut part = bar_deformer(Method::Arap);
    let c = roi_case(&part);
    let mut anchored = c.clone();
    anchored.roi = None;
    let p = whole.mesh().positions.clone();
    anchored.anchors = (0..p.len() as u32)
        .filter(|&v| p[v as usize][1] <= 0.5)
        .collect();
    part.deform(&c).unwrap();
    whole.deform(&anchored).unwrap();
    // Same fixed set either way: anchoring the complement equals the ROI.
    assert_eq!(part.positions(), whole.positions());
    assert_eq!(part.factor_len(), whole.factor_len());

    let mut free = bar_deformer(Method::Arap);
    let mut bottom = anchored.clone();
    bottom.anchors = (0..p.len() as u32)
        .filter(|&v| p[v as usize][1] < 0.02)
        .collect();
    free.deform(&bottom).unwrap();
    assert!(part.factor_len() < free.factor_len() / 2 + 1);
}

#[test]
fn a_handle_outside_the_roi_is_an_error() {
    let mut d = bar_deformer(Method::Laplacian);
    let mut c = roi_case(&d);
    let p = d.mesh().positions.clone();
    let low = (0..p.len()).find(|&v| p[v][1] < 0.1).unwrap() as u32;
    c.handles.push((low, [0.0, 0.0, 0.0]));
    let e = d.deform(&c).unwrap_err();
    assert_eq!(
        e,
        deformd::deform::DeformError::Constraint(
            deformd::deform::ConstraintError::HandleOutsideRoi {
                handle: c.handles.len() - 1,
                index: low
            }
        )
    );
    assert_eq!(d.positions(), &p[..], "nothing moved");
}
