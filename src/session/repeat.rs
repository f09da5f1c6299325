//! `PUT /handles` is idempotent: a handle set that resolves to the
//! constraints the current positions were solved for changes nothing. The
//! comparison is of resolved constraints, not request bytes: the handles as
//! the record keeps them (vertices, absolute targets, rotation, name and
//! target form) and the weight, on a record whose positions are the answer
//! of exactly those with its stored sketch constraints, anchors, ROI and
//! method parameters ([`SessionRecord::solved_revision`]). The record is
//! the stored one, so a repeat right after a restart is recognised too.

use super::change::{Job, Step};
use super::encode::{encode_session, SolveFigures};
use super::record::SessionRecord;
use super::spec::ResolvedHandle;
use super::Error;
use crate::deform::Weight;

/// Whether `handles` with `weight` (resolved on the record's rest pose)
/// repeat what produced the record's positions. The record's sketch
/// constraints, anchors, ROI and parameters are its own, so they are the
/// same by construction; any change of them is a new revision, which a
/// repeat needs to be solved again first.
pub(super) fn is_repeat(
    record: &SessionRecord,
    handles: &[ResolvedHandle],
    weight: Option<Weight>,
) -> bool {
    record.solved_revision == Some(record.revision)
        && record.weight == weight.map(Weight::get)
        && record.handles == handles
}

/// The answer to a repeat: the acknowledged mesh with the figures of the
/// solve that produced it, and nothing to store.
pub(super) fn unchanged(job: &Job<'_>) -> Result<Step, Error> {
    let (body, encode_s) = encode_session(
        job.template,
        &job.snap.record.id,
        &job.snap.positions,
        &SolveFigures::acknowledged(&job.snap.record),
        &[],
        job.enc,
    )
    .map_err(|e| Error::Internal(e.to_string()))?;
    Ok(Step::Unchanged { body, encode_s })
}
