//! The blocking part of `PUT /handles` once the handle set is resolved and
//! is not a repeat: add the stored sketch constraints, factorize within the
//! memory budget when the constrained set changed, solve, check and encode
//! the answer. Runs on the CPU pool; the
//! critical section around it is [`super::handles`].

use crate::deform::{DeformError, Deformer, Layout, Method, Outcome, SolverError};
use crate::mesh::trimesh::storable;

use super::budget::MemoryBudget;
use super::change::Job;
use super::encode::{encode_session, SolveFigures};
use super::error::Location;
use super::slot::Live;
use super::spec::{constraint_error, constraints, HandlesSpec, ResolvedHandle};
use super::Error;

/// The result of a computed (not yet acknowledged) update.
pub struct Computed {
    pub handles: Vec<ResolvedHandle>,
    pub positions: Vec<[f64; 3]>,
    pub figures: SolveFigures,
    pub factorize_s: f64,
    pub solve_s: f64,
    pub encode_s: f64,
    pub body: Vec<u8>,
}

/// One handle update, as the blocking job sees it.
pub(super) struct HandleUpdate<'a> {
    pub job: &'a Job<'a>,
    pub spec: &'a HandlesSpec,
}

/// How a failed update leaves the engine state.
pub(super) enum Failure {
    /// Keep it (it is consistent with the acknowledged state).
    Keep(Error),
    /// Drop it: it may be corrupt (a non-finite solution).
    Drop(Error),
}

impl HandleUpdate<'_> {
    /// Compute the update of the `handles` resolved from the spec (by
    /// [`super::spec::resolve_handles`]). `live` is the session's engine state (built here
    /// when `None`); it is handed back in every case but a corrupt solve, with
    /// its positions at the acknowledged ones whenever the update fails.
    pub fn run(
        &self,
        live: Option<Live>,
        handles: Vec<ResolvedHandle>,
    ) -> (Option<Live>, Result<Computed, Error>) {
        let mut live = live.unwrap_or_else(|| {
            Live::new(
                self.job.template,
                &self.job.snap.rest,
                &self.job.snap.record,
                &self.job.snap.positions,
            )
        });
        match self.solve_and_encode(&mut live, handles) {
            Ok(c) => (Some(live), Ok(c)),
            Err(Failure::Keep(e)) => {
                // Nothing acknowledged: the next solve starts where this one did.
                live.set_positions(&self.job.snap.positions);
                (Some(live), Err(e))
            }
            Err(Failure::Drop(e)) => (None, Err(e)),
        }
    }

    fn solve_and_encode(
        &self,
        live: &mut Live,
        handles: Vec<ResolvedHandle>,
    ) -> Result<Computed, Failure> {
        let method = self.job.snap.record.method;
        let mut c = constraints(
            &self.job.snap.record.anchors,
            self.job.snap.record.roi.as_deref(),
            &handles,
            self.spec.weight,
            method == Method::Gradient,
        );
        c.free_parts = self.job.snap.record.free_parts;
        if let Some(sketch) = &self.job.snap.record.sketch {
            sketch.apply_to(&mut c, method == Method::Gradient);
        }
        let layout = live.deformer.layout(&c).map_err(|e| {
            Failure::Keep(match e {
                DeformError::Constraint(c) => constraint_error(c, &handles, self.spec),
                e => deform_error(e, method),
            })
        })?;
        let held = live.fit.as_ref().map_or(0, Deformer::bytes);
        let outcome =
            solve_within_budget(&mut live.deformer, held, &layout, &self.job.budget, method)
                .map_err(Failure::Keep)?;
        check_positions(&outcome.solution.positions, self.job.snap.positions.len())?;
        let figures = SolveFigures {
            revision: self.job.snap.record.revision + 1,
            refactorized: outcome.refactorized,
            energy: outcome.solution.energy.filter(|e| e.is_finite()),
            max_constraint_error: outcome.max_constraint_error,
            iterations: outcome.solution.iterations,
            sketch: None,
        };
        let mut timings = vec![("solve", outcome.solve_s * 1e3)];
        if outcome.refactorized {
            timings.push(("factorize", outcome.factorize_s * 1e3));
        }
        let positions = outcome.solution.positions;
        let (body, encode_s) = encode_session(
            self.job.template,
            &self.job.snap.record.id,
            &positions,
            &figures,
            &timings,
            self.job.enc,
        )
        .map_err(|e| Failure::Keep(Error::Internal(e.to_string())))?;
        Ok(Computed {
            handles,
            positions,
            figures,
            factorize_s: outcome.factorize_s,
            solve_s: outcome.solve_s,
            encode_s,
            body,
        })
    }
}

/// Refuse an answer that glTF cannot carry: never NaN (the engine state is
/// then suspect and dropped), never a coordinate outside the f32 range.
pub(super) fn check_positions(positions: &[[f64; 3]], count: usize) -> Result<(), Failure> {
    if positions.len() != count || positions.iter().flatten().any(|c| !c.is_finite()) {
        return Err(Failure::Drop(Error::Internal(
            "the solver produced non-finite positions".into(),
        )));
    }
    if !positions.iter().all(storable) {
        return Err(Failure::Keep(Error::Invalid {
            kind: "out-of-range",
            detail: "the deformed mesh leaves the f32 range glTF stores".into(),
            at: Some(Location::Handles),
        }));
    }
    Ok(())
}

/// Prepare and solve `layout`; a new factorization happens under the
/// budget's gate, sized to what the other sessions leave, and is accounted
/// before the gate opens. When it does not fit, idle sessions are evicted,
/// least recently used first, and it is tried once more; only when that
/// cannot make room is it refused ([`Error::FactorBudget`], or
/// [`Error::FactorTooLarge`] beyond the whole budget).
/// `held` is what the session's other deformers hold, accounted with this one.
pub(super) fn solve_within_budget(
    deformer: &mut Deformer,
    held: usize,
    layout: &Layout,
    budget: &MemoryBudget,
    method: Method,
) -> Result<Outcome, Error> {
    if !deformer.needs_factorization(layout) {
        return deformer
            .deform_layout(layout)
            .map_err(|e| deform_error(e, method));
    }
    let _gate = budget.gate.lock().unwrap_or_else(|p| p.into_inner());
    // The session's own engine state stays; its old factor is replaced.
    let own = (held + deformer.state_bytes()) as u64;
    let mut evicted = false;
    loop {
        let room = budget.available().saturating_sub(own);
        // Checked after the symbolic analysis, before the factor is allocated.
        deformer.set_factor_limit(usize::try_from(room).unwrap_or(usize::MAX));
        let outcome = deformer.deform_layout(layout);
        budget.account(held + deformer.bytes());
        return match outcome {
            Ok(o) => Ok(o),
            Err(DeformError::Solver(SolverError::TooLarge { needed, .. })) => {
                let needed = needed as u64;
                if needed + own > budget.total {
                    Err(Error::FactorTooLarge {
                        needed,
                        limit: budget.total,
                        at: Location::Handles,
                    })
                } else if !evicted && budget.make_room(needed + own) {
                    evicted = true;
                    continue;
                } else {
                    Err(Error::FactorBudget)
                }
            }
            Err(e) => Err(deform_error(e, method)),
        };
    }
}

/// A refusal of the engine, as the service reports it.
pub(super) fn deform_error(e: DeformError, method: Method) -> Error {
    match e {
        DeformError::Constraint(c) => Error::Invalid {
            kind: "invalid-constraints",
            detail: c.to_string(),
            at: Some(Location::Handles),
        },
        // A sketch the method cannot take (lse: an oblique view).
        DeformError::Solver(SolverError::Unsupported(detail)) => Error::Invalid {
            kind: "unsupported-view",
            detail,
            at: Some(Location::View),
        },
        DeformError::Solver(s) => Error::Invalid {
            kind: "unsolvable",
            detail: match method {
                Method::Lse => format!(
                    "the system cannot be solved for these constraints: {s}; \
                     lse reproduces similarities exactly, so each moving part needs \
                     at least three non-collinear anchored or handled vertices, and a \
                     piece that touches the rest of the mesh at a single vertex only \
                     (such as parts welded where they share one position) is a part \
                     of its own"
                ),
                _ => format!("the system cannot be solved for these constraints: {s}"),
            },
            at: Some(Location::Handles),
        },
    }
}
