//! `POST /v1/sessions/{id}/align` and `/strokes`: fitting the session's mesh
//! to a sketch. The critical section and the commit are those of
//! [`super::handles`]; the blocking job here runs the library's pipeline
//! ([`crate::sketch::fit`]):
//!
//! 1. process the strokes and snap the correspondences ([`Sketch::new`]);
//! 2. align (always for `/align`, unless `align: false` for `/strokes`): the
//!    similarity moves the session's rest pose, its current positions and its
//!    handle targets, and composes with earlier alignments, so selectors,
//!    translation targets and anchors refer to the aligned rest from then on;
//! 3. `/strokes` only: replace the session's sketch constraints and fit with
//!    the requested method, the session's handles holding in the same solve
//!    (an empty stroke list clears the sketch constraints and solves the
//!    handles alone).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Matrix3, Matrix4};

use super::change::{Change, Job, Step};
use super::encode::{
    encode_session, AlignmentFigures, Encoding, FitFigures, SketchFigures, SolveFigures,
};
use super::error::{CorrespondencePart, Location};
use super::queue::ChangeKind;
use super::record::{now_rfc3339, LastSolve, SessionRecord, SketchRecord};
use super::service::Service;
use super::sketch_spec::{Fit, SketchSpec};
use super::slot::{apply_affine, Live};
use super::solve::{check_positions, deform_error, solve_within_budget, Failure};
use super::spec::constraints;
use super::template::Template;
use super::tenant::Tenant;
use super::{Answer, Error};
use crate::deform::{Constraints, DeformError, Deformer, Method, Weight};
use crate::mesh::TriMesh;
use crate::sketch::fit::{fit, FitError, FitOptions, Sketch, SketchError};
use crate::sketch::stroke::Stroke;

/// Which sketch operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SketchKind {
    /// `POST /align`: similarity alignment only.
    Align,
    /// `POST /strokes`: alignment (unless `align: false`), then the fit.
    Strokes,
}

impl Service {
    /// Align the session to a sketch (`/align`) or fit it (`/strokes`): a
    /// change of the session ([`super::change`]).
    #[allow(clippy::too_many_arguments)] // the session, its tenant, the command and the request's options
    pub async fn sketch(
        self: &Arc<Self>,
        id: &str,
        tenant: &Tenant,
        kind: SketchKind,
        spec: SketchSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let compute = Box::new(move |job: &Job<'_>, live| {
            let (live, change) = SketchUpdate {
                job,
                spec: &spec,
                kind,
            }
            .run(live);
            (live, change.map(|c| Step::Commit(Box::new(c))))
        });
        self.change(
            id,
            tenant,
            ChangeKind::Other,
            if_match,
            enc,
            deadline,
            compute,
        )
        .await
    }
}

/// One sketch update, as the blocking job sees it.
struct SketchUpdate<'a> {
    job: &'a Job<'a>,
    spec: &'a SketchSpec,
    kind: SketchKind,
}

/// The session state a sketch update works on: rest pose, positions and
/// record, aligned when the update aligned them.
struct State {
    rest: Arc<TriMesh>,
    positions: Vec<[f64; 3]>,
    record: SessionRecord,
    alignment: Option<AlignmentFigures>,
}

impl SketchUpdate<'_> {
    fn run(&self, live: Option<Live>) -> (Option<Live>, Result<Change, Error>) {
        let sketch = match self.sketch() {
            Ok(s) => s,
            Err(e) => return (live, Err(e)),
        };
        let mut state = State {
            rest: self.job.snap.rest.clone(),
            positions: self.job.snap.positions.to_vec(),
            record: self.job.snap.record.clone(),
            alignment: None,
        };
        let mut live = live;
        if self.kind == SketchKind::Align || self.spec.align {
            if let Err(e) = self.align(&sketch, &mut state) {
                return (live, Err(e));
            }
            // The rest pose moved: the engine state is rebuilt on it.
            live = None;
        }
        let mut live = live.unwrap_or_else(|| {
            Live::new(
                self.job.template,
                &state.rest,
                &state.record,
                &state.positions,
            )
        });
        match self.finish(&sketch, state, &mut live) {
            Ok(c) => (Some(live), Ok(c)),
            Err(Failure::Keep(e)) => {
                live.set_positions(&self.job.snap.positions);
                let keep = self.kind == SketchKind::Strokes && !self.spec.align;
                (keep.then_some(live), Err(e))
            }
            Err(Failure::Drop(e)) => (None, Err(e)),
        }
    }

    /// The processed sketch, its refusals located in the request.
    fn sketch(&self) -> Result<Sketch, Error> {
        process_sketch(self.spec, self.job.snap.rest.positions.len())
    }

    /// Align the state to the pins: rest pose, positions and handle targets
    /// move by the similarity, which composes with the earlier ones.
    fn align(&self, sketch: &Sketch, state: &mut State) -> Result<(), Error> {
        let n = state.positions.len() as f64;
        let mut centroid = [0.0; 3];
        for p in &state.positions {
            for d in 0..3 {
                centroid[d] += p[d] / n;
            }
        }
        let a = sketch
            .align(&state.positions, centroid)
            .map_err(sketch_error)?;
        let m = a.matrix();
        let moved =
            |p: &[[f64; 3]]| -> Vec<[f64; 3]> { p.iter().map(|&q| apply_affine(&m, q)).collect() };
        state.rest = Arc::new(TriMesh {
            positions: moved(&state.rest.positions),
            triangles: state.rest.triangles.clone(),
        });
        state.positions = moved(&state.positions);
        let r = a.similarity.rotation;
        for h in &mut state.record.handles {
            h.targets = moved(&h.targets);
            h.rotation = h
                .rotation
                .map(|hr| rows(&(r * Matrix3::from_fn(|i, j| hr[i][j]) * r.transpose())));
        }
        let total = match state.record.alignment {
            Some(old) => Matrix4::from_column_slice(&m) * Matrix4::from_column_slice(&old),
            None => Matrix4::from_column_slice(&m),
        };
        state.record.alignment = Some(std::array::from_fn(|k| total[k]));
        state.alignment = Some(AlignmentFigures {
            matrix: m,
            scale: a.similarity.scale,
            rms: a.rms,
            coplanar: a.coplanar,
        });
        Ok(())
    }

    /// Fit (for `/strokes`), then the new record and the encoded answer.
    fn finish(
        &self,
        sketch: &Sketch,
        mut state: State,
        live: &mut Live,
    ) -> Result<Change, Failure> {
        let (mut factorize_s, mut solve_s, mut refactorized) = (0.0, 0.0, false);
        let mut energy = None;
        let mut max_error = 0.0;
        let mut iterations = 0;
        let mut fit_figures = None;
        if self.kind == SketchKind::Strokes {
            let method = match self.spec.fit {
                Fit::Gradient => Some(Method::Gradient),
                Fit::Lse => Some(Method::Lse),
                Fit::Arap => Some(Method::Arap),
                Fit::None => None,
            };
            let clearing = self.spec.strokes.is_empty();
            state.record.sketch = None;
            let solve_method = if clearing {
                Some(state.record.method)
            } else {
                method
            };
            if let Some(method) = solve_method {
                let rotations = method == Method::Gradient;
                let base = Constraints {
                    free_parts: state.record.free_parts,
                    ..constraints(
                        &state.record.anchors,
                        state.record.roi.as_deref(),
                        &state.record.handles,
                        state.record.weight.and_then(Weight::new),
                        rotations,
                    )
                };
                let held = if method == state.record.method {
                    live.fit.as_ref().map_or(0, Deformer::bytes)
                } else {
                    live.deformer.bytes()
                };
                let deformer =
                    live.deformer_for(method, self.job.template, &state.rest, &state.positions);
                // What every solve of the request cost: an automatic fit
                // solves once per round, and a round it rejects still
                // factorized and took its time.
                let mut spent = (false, 0.0, 0.0);
                let mut solve = |c: &crate::deform::Constraints| -> Result<_, Error> {
                    let layout = deformer.layout(c).map_err(|e| match e {
                        DeformError::Constraint(ce) => stored_constraint_error(ce),
                        e => deform_error(e, method),
                    })?;
                    let o = solve_within_budget(deformer, held, &layout, &self.job.budget, method)?;
                    spent.0 |= o.refactorized;
                    spent.1 += o.factorize_s;
                    spent.2 += o.solve_s;
                    let p = o.solution.positions.clone();
                    Ok((o, p))
                };
                let (outcome, positions, record_sketch) = if clearing {
                    let (o, p) = solve(&base).map_err(Failure::Keep)?;
                    fit_figures = Some(FitFigures {
                        method: self.spec.fit,
                        rms: 0.0,
                        matched: 0,
                        rounds: 1,
                    });
                    (o, p, None)
                } else {
                    let weight = Weight::new(self.spec.weights.beta / self.spec.weights.alpha)
                        .ok_or_else(|| {
                            Failure::Keep(Error::Invalid {
                                kind: "invalid-value",
                                detail: "beta / alpha must be a finite number > 0".into(),
                                at: None,
                            })
                        })?;
                    let options = FitOptions {
                        weight,
                        auto_correspond: self.spec.auto_correspond,
                        rotations,
                    };
                    let fitted = fit(
                        sketch,
                        &state.rest,
                        &self.job.template.topology,
                        &base,
                        &options,
                        &mut solve,
                    )
                    .map_err(|e| match e {
                        FitError::Sketch(s) => Failure::Keep(sketch_error(s)),
                        FitError::Solve(e) => Failure::Keep(e),
                    })?;
                    fit_figures = Some(FitFigures {
                        method: self.spec.fit,
                        rms: fitted.rms,
                        matched: fitted.matched,
                        rounds: fitted.rounds,
                    });
                    let record =
                        self.sketch_record(sketch, &fitted.constraints, base.rotations.len());
                    (fitted.outcome, fitted.positions, Some(record))
                };
                check_positions(&positions, state.positions.len())?;
                (refactorized, factorize_s, solve_s) = spent;
                energy = outcome.solution.energy.filter(|e| e.is_finite());
                max_error = outcome.max_constraint_error;
                iterations = outcome.solution.iterations;
                live.set_positions(&positions);
                state.positions = positions;
                state.record.sketch = record_sketch;
            } else {
                // fit "none": align only; the sketch adds no constraint.
                fit_figures = Some(FitFigures {
                    method: Fit::None,
                    rms: fit_rms(sketch, &state.rest, self.job.template, &state.positions)
                        .map_err(Failure::Keep)?,
                    matched: 0,
                    rounds: 0,
                });
                state.record.sketch = Some(SketchRecord {
                    points: Vec::new(),
                    rotations: Vec::new(),
                    ..self.sketch_record(sketch, &Default::default(), 0)
                });
            }
        }
        let record = &mut state.record;
        record.revision += 1;
        record.updated_at = now_rfc3339();
        if self.kind == SketchKind::Strokes {
            record.last = LastSolve {
                energy,
                max_constraint_error: max_error,
                iterations,
            };
        }
        let figures = SolveFigures {
            revision: record.revision,
            refactorized,
            energy: record.last.energy,
            max_constraint_error: record.last.max_constraint_error,
            iterations: record.last.iterations,
            sketch: Some(SketchFigures {
                alignment: state.alignment.clone(),
                fit: fit_figures,
            }),
        };
        let mut timings = vec![("solve", solve_s * 1e3)];
        if refactorized {
            timings.push(("factorize", factorize_s * 1e3));
        }
        let (body, encode_s) = encode_session(
            self.job.template,
            &record.id,
            &state.positions,
            &figures,
            &timings,
            self.job.enc,
        )
        .map_err(|e| Failure::Keep(Error::Internal(e.to_string())))?;
        Ok(Change {
            record: state.record,
            positions: state.positions,
            rest: state.rest,
            refactorized,
            factorize_s,
            solve_s,
            encode_s,
            body,
            sketch: figures.sketch,
        })
    }

    /// What the session keeps of a fit: the projection points of its last
    /// solve and the rotation anchors it added after the `base` ones.
    fn sketch_record(
        &self,
        sketch: &Sketch,
        c: &crate::deform::Constraints,
        base_rotations: usize,
    ) -> SketchRecord {
        let r = sketch.frame.rotation;
        SketchRecord {
            axes: rows(&r),
            origin: [
                sketch.frame.origin.x,
                sketch.frame.origin.y,
                sketch.frame.origin.z,
            ],
            points: c.projection.as_ref().map_or_else(Vec::new, |p| {
                p.points.iter().map(|&(v, t, w)| (v, t, w.get())).collect()
            }),
            rotations: c
                .rotations
                .iter()
                .skip(base_rotations)
                .map(|(set, m)| (set.clone(), rows(m)))
                .collect(),
            fit: self.spec.fit,
            strokes: self.spec.strokes.len(),
            correspondences: self.spec.correspondences.len(),
        }
    }
}

/// Step 1 of a sketch update: the strokes of `spec` processed and its
/// correspondences snapped, on a mesh of `vertex_count` vertices; every
/// refusal located in the request.
pub(crate) fn process_sketch(spec: &SketchSpec, vertex_count: usize) -> Result<Sketch, Error> {
    let strokes: Vec<Stroke> = spec
        .strokes
        .iter()
        .map(|s| Stroke {
            points: s.points.clone(),
            closed: s.closed,
        })
        .collect();
    let pairs: Vec<(usize, [f64; 2], u32)> = spec
        .correspondences
        .iter()
        .map(|c| (c.stroke, c.point, c.vertex))
        .collect();
    Sketch::new(&spec.view, &strokes, &spec.smoothing, &pairs, vertex_count).map_err(sketch_error)
}

/// The fit RMS of `positions` without fitting (`fit: "none"`): 0 without strokes.
fn fit_rms(
    sketch: &Sketch,
    rest: &TriMesh,
    template: &Template,
    positions: &[[f64; 3]],
) -> Result<f64, Error> {
    let samples = sketch.samples();
    if samples.is_empty() {
        return Ok(0.0);
    }
    let extractor =
        crate::sketch::contour::ContourExtractor::with_topology(rest, &template.topology);
    extractor
        .extract(positions, &sketch.frame)
        .map_err(SketchError::from)
        .and_then(|v| {
            crate::sketch::contour::outline_rms(&samples, &v.outline).map_err(SketchError::from)
        })
        .map_err(sketch_error)
}

/// Rows of a 3×3 matrix.
fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

/// An engine refusal of a fit's constraints. The sketch's were checked when
/// the sketch was processed and the handles' when they were stored, so this
/// is a damaged record.
fn stored_constraint_error(e: crate::deform::ConstraintError) -> Error {
    Error::Internal(format!("the session's stored constraints are refused: {e}"))
}

/// A refusal of the sketch, located in the request.
pub(crate) fn sketch_error(e: SketchError) -> Error {
    let detail = e.to_string();
    let at_corr = |index, part| Location::Correspondence { index, part };
    match e {
        SketchError::View(_) => Error::invalid("invalid-view", detail, Location::View),
        SketchError::Stroke { stroke, error } => Error::invalid(
            "invalid-stroke",
            detail,
            Location::Stroke {
                stroke,
                point: error.point(),
            },
        ),
        SketchError::NoStroke { correspondence, .. } => Error::invalid(
            "index-out-of-range",
            detail,
            at_corr(correspondence, CorrespondencePart::Stroke),
        ),
        SketchError::Vertex {
            correspondence,
            vertex,
            count,
        } => Error::IndexOutOfRange {
            index: vertex as u64,
            count,
            at: at_corr(correspondence, CorrespondencePart::Vertex),
        },
        SketchError::Snap { correspondence, .. } => Error::invalid(
            "invalid-value",
            detail,
            at_corr(correspondence, CorrespondencePart::Point),
        ),
        SketchError::Align(_) => {
            Error::invalid("alignment-failed", detail, Location::Correspondences)
        }
        SketchError::Anchor { correspondence, .. } => Error::invalid(
            "invalid-correspondence",
            detail,
            at_corr(correspondence, CorrespondencePart::Whole),
        ),
        SketchError::Contour(_) | SketchError::Correspond(_) => {
            Error::invalid("invalid-sketch", detail, Location::Strokes)
        }
    }
}
