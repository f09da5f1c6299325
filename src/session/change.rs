//! The critical section every change of a session runs (`PUT /handles`,
//! `POST /align`, `POST /strokes`): admission, the session's FIFO mutex and
//! the `If-Match` check, a CPU slot, the change's blocking job, and the
//! commit — the new record and positions are stored before the answer is
//! published.
//!
//! Admission sheds load before anything waits ([`super::queue`]): a change
//! whose expected wait is too long, or that finds its session's queue full,
//! is refused at once; a handle move waiting for its session is superseded
//! by the next move of the same session (answered `superseded`, not
//! applied), so at most one move waits per session and the latest wins.
//! A job may also find nothing to change (a repeat of the current handle
//! set): then nothing is stored and the answer is the acknowledged state.
//! The section runs in its own task, so a request dropped midway (client
//! gone, timeout) cannot leave a change half-applied: it either commits or
//! changes nothing.

use std::sync::Arc;
use std::time::Instant;

use tokio::sync::OwnedMutexGuard;

use super::budget::MemoryBudget;
use super::encode::{Encoding, SketchFigures};
use super::queue::{Admission, ChangeKind};
use super::record::SessionRecord;
use super::service::Service;
use super::slot::{Guarded, Live, Slot, Snapshot};
use super::template::Template;
use super::tenant::Tenant;
use super::{blocking, Answer, Error};
use crate::mesh::TriMesh;

/// What a change's blocking job computed: the next acknowledged state and
/// its encoded answer.
pub(super) struct Change {
    pub record: SessionRecord,
    pub positions: Vec<[f64; 3]>,
    pub rest: Arc<TriMesh>,
    pub refactorized: bool,
    pub factorize_s: f64,
    pub solve_s: f64,
    pub encode_s: f64,
    pub body: Vec<u8>,
    pub sketch: Option<SketchFigures>,
}

/// What a change's blocking job decided.
pub(super) enum Step {
    /// A new state: stored, then published, under the next revision.
    Commit(Box<Change>),
    /// Nothing to change (a `PUT /handles` repeating the current set): no
    /// store write, no new revision; the answer is the acknowledged mesh.
    Unchanged { body: Vec<u8>, encode_s: f64 },
}

/// What a change's blocking job works on.
pub(super) struct Job<'a> {
    pub template: &'a Template,
    /// The acknowledged state the change starts from.
    pub snap: &'a Snapshot,
    pub budget: MemoryBudget<'a>,
    pub enc: Encoding,
}

/// A change's blocking part: given the session's engine state (`None` when
/// it must be rebuilt), the engine state to keep and the computed step.
pub(super) type Compute =
    Box<dyn FnOnce(&Job<'_>, Option<Live>) -> (Option<Live>, Result<Step, Error>) + Send>;

/// Milliseconds since `t`.
fn elapsed_ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Service {
    /// Run `compute` as a change of session `id`, if `tenant` sees it (see
    /// the module documentation).
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn change(
        self: &Arc<Self>,
        id: &str,
        tenant: &Tenant,
        kind: ChangeKind,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
        compute: Compute,
    ) -> Result<Answer, Error> {
        let slot = self.slot(id, tenant)?;
        let admission = Admission::enter(self, &slot, kind)?;
        let svc = self.clone();
        tokio::spawn(async move {
            svc.change_locked(slot, admission, if_match, enc, deadline, compute)
                .await
        })
        .await
        .map_err(|e| Error::Internal(format!("update task failed: {e}")))?
    }

    async fn change_locked(
        self: Arc<Self>,
        slot: Arc<Slot>,
        admission: Admission,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
        compute: Compute,
    ) -> Result<Answer, Error> {
        let t0 = Instant::now();
        let (mut guard, snap) = admission
            .wait(lock_for_change(&slot, if_match.as_deref(), deadline))
            .await?;
        let permit = self.cpu.acquire_admitted(deadline).await?;
        let wait_ms = elapsed_ms(t0);
        let live = guard.live.take();
        let (svc, job_slot, job_snap) = (self.clone(), slot.clone(), snap.clone());
        let job = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let evict = || svc.evict_idle(&job_slot.id);
            let job = Job {
                template: &job_slot.template,
                snap: &job_snap,
                budget: MemoryBudget {
                    total: svc.config.sessions.memory_budget,
                    used: &svc.engine_total,
                    mine: &job_slot.engine_bytes,
                    gate: &svc.factor_gate,
                    evict: &evict,
                },
                enc,
            };
            compute(&job, live)
        })
        .await;
        let (live, result) = match job {
            Ok(x) => x,
            Err(e) => {
                self.account(&slot, 0);
                return Err(Error::Internal(format!("the solver task failed: {e}")));
            }
        };
        let bytes = live.as_ref().map_or(0, Live::bytes);
        let change = match result {
            Ok(Step::Commit(c)) => *c,
            Ok(Step::Unchanged { body, encode_s }) => {
                // Nothing solved, nothing stored: the engine state is as it was.
                guard.live = live;
                self.account(&slot, bytes);
                metrics::counter!("deformd_unchanged_updates_total").increment(1);
                return Ok(Answer {
                    body,
                    content_type: enc.media_type(),
                    revision: snap.record.revision,
                    refactorized: Some(false),
                    timings_ms: vec![("wait", wait_ms), ("encode", encode_s * 1e3)],
                    sketch: None,
                });
            }
            Err(e @ (Error::FactorBudget | Error::FactorTooLarge { .. })) => {
                // Refused for memory: hold none (it is rebuilt on the next try).
                self.account(&slot, 0);
                return Err(e);
            }
            Err(e) => {
                guard.live = live;
                self.account(&slot, bytes);
                return Err(e);
            }
        };
        if Instant::now() > deadline {
            // Too late to acknowledge; the engine moved on, so drop its state.
            self.account(&slot, 0);
            return Err(Error::Timeout);
        }
        let tp = Instant::now();
        let revision = change.record.revision;
        if let Err(e) = self
            .commit(
                &slot,
                change.record,
                Arc::new(change.positions),
                change.rest,
            )
            .await
        {
            self.account(&slot, 0);
            return Err(e);
        }
        let persist_ms = elapsed_ms(tp);
        guard.live = live;
        self.account(&slot, bytes);
        if change.refactorized {
            metrics::counter!("deformd_factorizations_total").increment(1);
        }
        metrics::histogram!("deformd_solve_seconds", "method" => snap.record.method.name())
            .record(change.solve_s);
        let mut timings = vec![("wait", wait_ms)];
        if change.refactorized {
            timings.push(("factorize", change.factorize_s * 1e3));
        }
        timings.push(("solve", change.solve_s * 1e3));
        timings.push(("encode", change.encode_s * 1e3));
        timings.push(("persist", persist_ms));
        Ok(Answer {
            body: change.body,
            content_type: enc.media_type(),
            revision,
            refactorized: Some(change.refactorized),
            timings_ms: timings,
            sketch: change.sketch,
        })
    }

    /// Store the new state, then publish it: an acknowledged change is durable.
    async fn commit(
        self: &Arc<Self>,
        slot: &Slot,
        record: SessionRecord,
        positions: Arc<Vec<[f64; 3]>>,
        rest: Arc<TriMesh>,
    ) -> Result<(), Error> {
        let svc = self.clone();
        let (record, stored) = blocking(move || {
            let r = svc.store.put_session(&record, Some(&positions));
            (record, r.map(|()| positions))
        })
        .await?;
        let positions = stored?;
        slot.publish(Snapshot {
            record,
            positions,
            rest,
        });
        Ok(())
    }
}

/// Take the session's mutex (in arrival order, within the deadline) and
/// check that the session still exists and that `If-Match`, if given, names
/// its current revision.
async fn lock_for_change(
    slot: &Slot,
    if_match: Option<&[u64]>,
    deadline: Instant,
) -> Result<(OwnedMutexGuard<Guarded>, Arc<Snapshot>), Error> {
    let guard = tokio::time::timeout_at(deadline.into(), slot.guarded.clone().lock_owned())
        .await
        .map_err(|_| Error::Timeout)?;
    if guard.deleted {
        return Err(Error::SessionNotFound {
            id: slot.id.clone(),
        });
    }
    let snap = slot.snapshot();
    if let Some(given) = if_match {
        if !given.contains(&snap.record.revision) {
            return Err(Error::StaleRevision {
                current: snap.record.revision,
                given: given.to_vec(),
            });
        }
    }
    Ok((guard, snap))
}
