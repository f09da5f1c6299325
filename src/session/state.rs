//! One session in memory: its acknowledged snapshot (record + positions,
//! readable without waiting), its FIFO mutex (one change at a time, in
//! arrival order), and the live engine state (a [`Deformer`] holding the
//! factorization: a cache, rebuilt from the record when missing).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

use crate::deform::{DeformError, Deformer, Method, Params, SolverError};
use crate::mesh::trimesh::storable;

use super::encode::{encode_session, Encoding, SolveFigures};
use super::record::{LastSolve, SessionRecord};
use super::spec::{constraints, resolve_handles, HandlesSpec, ResolvedHandle};
use super::template::Template;
use super::Error;

/// What a session has acknowledged: the durable record and its positions.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub record: SessionRecord,
    /// #V by 3 current positions.
    pub positions: Arc<Vec<[f64; 3]>>,
}

/// The engine side of a session: the deformer, which knows *before* solving
/// whether a factorization is coming ([`Deformer::needs_factorization`]).
pub struct Live {
    pub deformer: Deformer,
}

impl Live {
    pub fn new(template: &Template, params: Params) -> Live {
        Live {
            deformer: Deformer::new(template.mesh.clone(), template.topology.clone(), params),
        }
    }
}

/// State guarded by the session's FIFO mutex.
#[derive(Default)]
pub struct Guarded {
    pub live: Option<Live>,
    /// Set once the session is deleted or expired: queued requests see 404.
    pub deleted: bool,
}

/// A session slot in the store.
pub struct Slot {
    pub id: String,
    pub template: Arc<Template>,
    /// tokio's mutex is fair: waiters are served in arrival order.
    pub guarded: Arc<tokio::sync::Mutex<Guarded>>,
    snapshot: RwLock<Arc<Snapshot>>,
    /// Milliseconds since the service epoch of the last request.
    last_access_ms: AtomicU64,
    /// Bytes of the live factorization, as accounted in the global total.
    pub factor_bytes: AtomicUsize,
}

impl Slot {
    pub fn new(template: Arc<Template>, snapshot: Snapshot, last_access_ms: u64) -> Slot {
        Slot {
            id: snapshot.record.id.clone(),
            template,
            guarded: Arc::new(tokio::sync::Mutex::new(Guarded::default())),
            snapshot: RwLock::new(Arc::new(snapshot)),
            last_access_ms: AtomicU64::new(last_access_ms),
            factor_bytes: AtomicUsize::new(0),
        }
    }

    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.snapshot
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Replace the acknowledged state (only under the session mutex).
    pub fn publish(&self, s: Snapshot) {
        *self.snapshot.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(s);
    }

    pub fn touch(&self, now_ms: u64) {
        self.last_access_ms.fetch_max(now_ms, Ordering::Relaxed);
    }

    pub fn last_access_ms(&self) -> u64 {
        self.last_access_ms.load(Ordering::Relaxed)
    }
}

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

/// The factorization memory budget as one handle update sees it.
///
/// A request that may factorize holds `gate` from reading what is left until
/// its new factor is accounted, so concurrent first solves of different
/// sessions cannot each spend the same free budget.
pub struct FactorBudget<'a> {
    /// The whole budget (`sessions.max_factor_bytes`).
    pub total: u64,
    /// Sum of every session's accounted factor bytes.
    pub used: &'a AtomicU64,
    /// This session's share of `used`.
    pub mine: &'a AtomicUsize,
    pub gate: &'a Mutex<()>,
}

impl FactorBudget<'_> {
    /// What the other sessions leave.
    fn available(&self) -> u64 {
        let mine = self.mine.load(Ordering::SeqCst) as u64;
        let others = self.used.load(Ordering::SeqCst).saturating_sub(mine);
        self.total.saturating_sub(others)
    }

    /// Account this session at `bytes`.
    pub fn account(&self, bytes: usize) {
        account(self.used, self.mine, bytes);
    }
}

/// Set a session's accounted factor bytes (`mine`), keeping the total (`used`) in step.
pub fn account(used: &AtomicU64, mine: &AtomicUsize, bytes: usize) {
    let old = mine.swap(bytes, Ordering::SeqCst) as u64;
    let new = bytes as u64;
    if new >= old {
        used.fetch_add(new - old, Ordering::SeqCst);
    } else {
        used.fetch_sub(old - new, Ordering::SeqCst);
    }
}

/// Prepare and solve `layout`; a new factorization happens under the
/// budget's gate, sized to what the other sessions leave, and is accounted
/// before the gate opens.
fn solve_within_budget(
    live: &mut Live,
    layout: &crate::deform::Layout,
    budget: &FactorBudget,
    method: Method,
) -> Result<crate::deform::Outcome, Error> {
    if !live.deformer.needs_factorization(layout) {
        return live
            .deformer
            .deform_layout(layout)
            .map_err(|e| deform_error(e, method));
    }
    let _gate = budget.gate.lock().unwrap_or_else(|p| p.into_inner());
    let available = budget.available();
    if available == 0 {
        return Err(Error::FactorBudget);
    }
    // Checked after the symbolic analysis, before the factor is allocated.
    live.deformer
        .set_factor_limit(usize::try_from(available).unwrap_or(usize::MAX));
    let outcome = live.deformer.deform_layout(layout);
    budget.account(live.deformer.factor_bytes());
    match outcome {
        Ok(o) => Ok(o),
        Err(DeformError::Solver(SolverError::TooLarge { needed, .. })) => {
            Err(if needed as u64 <= budget.total {
                Error::FactorBudget
            } else {
                Error::FactorTooLarge {
                    needed: needed as u64,
                    limit: budget.total,
                }
            })
        }
        Err(e) => Err(deform_error(e, method)),
    }
}

/// Resolve, solve and encode a handle update: the blocking part of
/// `PUT /handles`. `live` is the session's engine state (built here when
/// `None`, continuing from the acknowledged `current` positions so a rebuilt
/// session — after a restart or eviction — answers as the original would);
/// it is handed back in every case but a panic. `budget` bounds a new
/// factorization: the bytes left by the other sessions, and the total.
pub fn compute_handles(
    template: &Template,
    record: &SessionRecord,
    current: &[[f64; 3]],
    live: Option<Live>,
    spec: &HandlesSpec,
    budget: &FactorBudget,
    enc: Encoding,
) -> (Option<Live>, Result<Computed, Error>) {
    let rest = &template.mesh.positions;
    let handles = match resolve_handles(rest, &record.anchors, record.roi.as_deref(), spec) {
        Ok(h) => h,
        Err(e) => return (live, Err(e)),
    };
    let Some(params) = record.params() else {
        return (
            live,
            Err(Error::Internal(format!(
                "record has unknown method {:?}",
                record.method
            ))),
        );
    };
    let mut live = live.unwrap_or_else(|| {
        let mut l = Live::new(template, params);
        l.deformer.set_positions(current);
        l
    });
    let c = constraints(
        &record.anchors,
        record.roi.as_deref(),
        &handles,
        spec.weight,
    );
    let layout = match live.deformer.layout(&c) {
        Ok(l) => l,
        Err(e) => return (Some(live), Err(deform_error(e, params.method))),
    };
    let outcome = match solve_within_budget(&mut live, &layout, budget, params.method) {
        Ok(o) => o,
        Err(e) => return (Some(live), Err(e)),
    };
    let positions = outcome.solution.positions;
    if positions.len() != rest.len() || positions.iter().flatten().any(|c| !c.is_finite()) {
        // Never answer NaN; the engine state is suspect, so drop it.
        return (
            None,
            Err(Error::Internal(
                "the solver produced non-finite positions".into(),
            )),
        );
    }
    if !positions.iter().all(storable) {
        // Nothing acknowledged: the next solve must start where this one did.
        live.deformer.set_positions(current);
        return (
            Some(live),
            Err(Error::Invalid {
                kind: "out-of-range",
                detail: "the deformed mesh leaves the f32 range glTF stores".into(),
                field: Some("/handles".into()),
            }),
        );
    }
    let figures = SolveFigures {
        revision: record.revision + 1,
        refactorized: outcome.refactorized,
        energy: outcome.solution.energy.filter(|e| e.is_finite()),
        max_constraint_error: outcome.max_constraint_error,
        iterations: outcome.solution.iterations,
    };
    let mut timings = vec![("solve", outcome.solve_s * 1e3)];
    if outcome.refactorized {
        timings.push(("factorize", outcome.factorize_s * 1e3));
    }
    let (body, encode_s) =
        match encode_session(template, &record.id, &positions, &figures, &timings, enc) {
            Ok(b) => b,
            Err(e) => {
                live.deformer.set_positions(current);
                return (Some(live), Err(Error::Internal(e.to_string())));
            }
        };
    (
        Some(live),
        Ok(Computed {
            handles,
            positions,
            figures,
            factorize_s: outcome.factorize_s,
            solve_s: outcome.solve_s,
            encode_s,
            body,
        }),
    )
}

fn deform_error(e: DeformError, method: Method) -> Error {
    match e {
        DeformError::Constraint(c) => Error::Invalid {
            kind: "invalid-constraints",
            detail: c.to_string(),
            field: Some("/handles".into()),
        },
        DeformError::Solver(s) => Error::Invalid {
            kind: "unsolvable",
            detail: match method {
                Method::Lse => format!(
                    "the system cannot be solved for these constraints: {s}; \
                     lse reproduces similarities exactly, so each moving part needs \
                     at least three non-collinear anchored or handled vertices"
                ),
                _ => format!("the system cannot be solved for these constraints: {s}"),
            },
            field: Some("/handles".into()),
        },
    }
}

/// The figures of the last acknowledged solve.
pub fn last_solve(f: &SolveFigures) -> LastSolve {
    LastSolve {
        energy: f.energy,
        max_constraint_error: f.max_constraint_error,
        iterations: f.iterations,
    }
}

/// Start instant of a request, for timing the whole critical section.
pub fn elapsed_ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
