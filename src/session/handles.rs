//! `PUT /v1/sessions/{id}/handles`: the hot path. A change of the session
//! ([`super::change`]) whose blocking job resolves the handle set, answers a
//! repeat of the current set unchanged ([`super::repeat`]) and otherwise
//! runs [`super::solve`]'s `HandleUpdate`; the new record keeps the
//! resolved handles.

use std::sync::Arc;
use std::time::Instant;

use super::change::{Change, Job, Step};
use super::encode::Encoding;
use super::queue::ChangeKind;
use super::record::{now_rfc3339, LastSolve, SessionRecord};
use super::repeat;
use super::service::Service;
use super::solve::{Computed, HandleUpdate};
use super::spec::{resolve_handles, HandlesSpec};
use super::tenant::Tenant;
use super::{Answer, Error};
use crate::deform::Weight;

impl Service {
    /// Replace the handle set and deform; a repeat of the current set
    /// changes nothing and answers the current mesh.
    pub async fn set_handles(
        self: &Arc<Self>,
        id: &str,
        tenant: &Tenant,
        spec: HandlesSpec,
        if_match: Option<Vec<u64>>,
        enc: Encoding,
        deadline: Instant,
    ) -> Result<Answer, Error> {
        let compute = Box::new(move |job: &Job<'_>, live| {
            let record = &job.snap.record;
            let handles = match resolve_handles(&job.snap.rest.positions, &record.anchors, &spec) {
                Ok(h) => h,
                Err(e) => return (live, Err(e)),
            };
            if repeat::is_repeat(record, &handles, spec.weight) {
                return (live, repeat::unchanged(job));
            }
            let (live, result) = HandleUpdate { job, spec: &spec }.run(live, handles);
            let change = result.map(|mut c| {
                Step::Commit(Box::new(Change {
                    record: next_record(record, &mut c, spec.weight),
                    positions: c.positions,
                    rest: job.snap.rest.clone(),
                    refactorized: c.figures.refactorized,
                    factorize_s: c.factorize_s,
                    solve_s: c.solve_s,
                    encode_s: c.encode_s,
                    body: c.body,
                    sketch: None,
                }))
            });
            (live, change)
        });
        self.change(
            id,
            tenant,
            ChangeKind::Move,
            if_match,
            enc,
            deadline,
            compute,
        )
        .await
    }
}

/// The record after a computed handle update (the one copy of the record
/// an update makes): its positions are the solve of its own constraints.
fn next_record(prev: &SessionRecord, c: &mut Computed, weight: Option<Weight>) -> SessionRecord {
    let mut record = prev.clone();
    record.revision += 1;
    record.solved_revision = Some(record.revision);
    record.handles = std::mem::take(&mut c.handles);
    record.weight = weight.map(Weight::get);
    record.updated_at = now_rfc3339();
    record.last = LastSolve::from(&c.figures);
    record
}
