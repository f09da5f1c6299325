//! `PUT /v1/sessions/{id}/handles`: the hot path. The session's critical
//! section (its FIFO mutex, the `If-Match` check, a CPU slot), the blocking
//! job of [`super::solve`], and the commit: the new record and positions are
//! stored before the answer is published.

use std::sync::Arc;
use std::time::Instant;

use tokio::sync::OwnedMutexGuard;

use super::budget::FactorBudget;
use super::encode::Encoding;
use super::record::{now_rfc3339, LastSolve, SessionRecord};
use super::service::Service;
use super::slot::{Guarded, Live, Slot, Snapshot};
use super::solve::{Computed, HandleUpdate};
use super::spec::HandlesSpec;
use super::{blocking, Answer, Error};
use crate::deform::Weight;
use crate::mesh::TriMesh;

/// Milliseconds since `t`.
pub(super) fn elapsed_ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Service {
    /// Replace the handle set and deform. The critical section runs in its own
    /// task, so a request dropped midway (client gone, timeout) cannot leave a
    /// change half-applied: it either commits (stored, then published) or
    /// changes nothing.
    pub async fn set_handles(
        self: &Arc<Self>,
        id: &str,
        spec: HandlesSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let slot = self.slot(id)?;
        let svc = self.clone();
        tokio::spawn(async move {
            svc.set_handles_locked(slot, spec, if_match, enc, deadline)
                .await
        })
        .await
        .map_err(|e| Error::Internal(format!("update task failed: {e}")))?
    }

    async fn set_handles_locked(
        self: Arc<Self>,
        slot: Arc<Slot>,
        spec: HandlesSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let t0 = Instant::now();
        let (mut guard, snap) = lock_for_change(&slot, if_match.as_deref(), deadline).await?;
        let permit = self.cpu.acquire(deadline).await?;
        let wait_ms = elapsed_ms(t0);
        let live = guard.live.take();
        let (svc, job_slot, job_snap) = (self.clone(), slot.clone(), snap.clone());
        let weight = spec.weight;
        let job = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let update = HandleUpdate {
                template: &job_slot.template,
                record: &job_snap.record,
                current: &job_snap.positions,
                rest: &job_snap.rest,
                spec: &spec,
                budget: FactorBudget {
                    total: svc.config.sessions.max_factor_bytes,
                    used: &svc.factor_total,
                    mine: &job_slot.factor_bytes,
                    gate: &svc.factor_gate,
                },
                enc,
            };
            update.run(live)
        })
        .await;
        let (live, result) = match job {
            Ok(x) => x,
            Err(e) => {
                self.account(&slot, 0);
                return Err(Error::Internal(format!("the solver task failed: {e}")));
            }
        };
        let bytes = live.as_ref().map_or(0, Live::factor_bytes);
        let mut computed = match result {
            Ok(c) => c,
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
        let record = next_record(&snap.record, &mut computed, weight);
        let revision = record.revision;
        let positions = Arc::new(std::mem::take(&mut computed.positions));
        if let Err(e) = self
            .commit(&slot, record, positions, snap.rest.clone())
            .await
        {
            self.account(&slot, 0);
            return Err(e);
        }
        let persist_ms = elapsed_ms(tp);
        guard.live = live;
        self.account(&slot, bytes);
        let f = &computed.figures;
        if f.refactorized {
            metrics::counter!("deformd_factorizations_total").increment(1);
        }
        metrics::histogram!("deformd_solve_seconds", "method" => snap.record.method.name())
            .record(computed.solve_s);
        let mut timings = vec![("wait", wait_ms)];
        if f.refactorized {
            timings.push(("factorize", computed.factorize_s * 1e3));
        }
        timings.push(("solve", computed.solve_s * 1e3));
        timings.push(("encode", computed.encode_s * 1e3));
        timings.push(("persist", persist_ms));
        Ok(Answer {
            body: computed.body,
            content_type: enc.media_type(),
            revision,
            refactorized: Some(f.refactorized),
            timings_ms: timings,
            sketch: None,
        })
    }

    /// Store the new state, then publish it: an acknowledged change is durable.
    pub(super) async fn commit(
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
pub(super) async fn lock_for_change(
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

/// The record after a computed handle update (the one copy of the record
/// an update makes).
fn next_record(prev: &SessionRecord, c: &mut Computed, weight: Option<Weight>) -> SessionRecord {
    let mut record = prev.clone();
    record.revision += 1;
    record.handles = std::mem::take(&mut c.handles);
    record.weight = weight.map(Weight::get);
    record.updated_at = now_rfc3339();
    record.last = LastSolve::from(&c.figures);
    record
}
