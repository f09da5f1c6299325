//! Fitting a template to a sketch (docs/algorithms.md §6–8, §10–12): the
//! strokes are processed and the user's correspondences snapped onto them
//! ([`Sketch::new`]); a similarity aligns the template to the
//! correspondences ([`Sketch::align`]); then [`fit`] deforms it with
//! projection constraints — the user's pairs, and with automatic
//! correspondences the stroke samples matched to the template's outline,
//! alternating matching and deformation (Kraevoy, Sheffer & van de Panne 2009;
//! §11.3) until the matched set stops changing or the fit stalls. For the
//! deformation-gradient method, each user pair also anchors a rotation: the
//! one taking its facet's normal to the stroke's normal (the sketch-fitting
//! thesis §4.1; §5.4).
//!
//! The deformation itself is the caller's: [`fit`] builds [`Constraints`] on
//! top of the caller's own (anchors, handles) and hands them to a solve
//! function, so a service can factorize within its memory budget and reuse
//! its factorizations. Plain library code: no tokio, no HTTP.

use nalgebra::Vector3;
use thiserror::Error;

use crate::deform::anchor_rotation::{sketch_anchor, AnchorError};
use crate::deform::{Constraints, Projection, RotationGroup, Weight};
use crate::mesh::{Topology, TriMesh};
use crate::sketch::align::{align, AlignError, Alignment, Pair};
use crate::sketch::contour::{outline_rms, ContourError, ContourExtractor};
use crate::sketch::correspond::{correspond, CorrespondError, CorrespondParams, StrokeSamples};
use crate::sketch::stroke::{
    default_spacing, nearest_on_polyline, ProcessedStroke, Smoothing, Stroke, StrokeError,
};
use crate::sketch::view::{Frame, View, ViewError};

/// Weight of an automatic correspondence relative to a user's (β_auto < β_user, §11.2).
pub const AUTO_WEIGHT: f64 = 0.5;
/// Most correspond–deform rounds of an automatic fit (the first deformation,
/// with the user's pairs only, included).
pub const MAX_ROUNDS: usize = 8;
/// Per round, the matching radius and σ shrink by this factor (§11.3).
pub const SHRINK: f64 = 0.7;
/// The first matching round's σ is at least this multiple of the fit RMS it
/// starts from (the radius grows with it), so that parts of the outline left
/// several RMS away by the user's pairs alone are still within reach; the
/// rounds then shrink it by [`SHRINK`]. A sketch already close to the
/// template keeps the sketch-size default of [`CorrespondParams`].
pub const START_SIGMA: f64 = 1.5;
/// Largest anchor-region radius of the gradient fit, relative to the rest
/// mesh's bounding-box diagonal (see [`Sketch::rotation_anchors`]).
pub const ANCHOR_RADIUS: f64 = 0.1;
/// A round that improves the fit RMS by less than this fraction stalls the loop (§10).
pub const STALL: f64 = 1e-3;

/// A user's correspondence snapped onto its stroke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pin {
    pub vertex: u32,
    /// The nearest point of the processed stroke to the click.
    pub point: [f64; 2],
    /// The stroke's outward normal there.
    pub normal: [f64; 2],
    pub stroke: usize,
}

/// Why a sketch was refused; each names the stroke or correspondence at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SketchError {
    #[error("the view: {0}")]
    View(#[from] ViewError),
    #[error("stroke {stroke}: {error}")]
    Stroke { stroke: usize, error: StrokeError },
    #[error("correspondence {correspondence}: stroke {stroke} does not exist")]
    NoStroke {
        correspondence: usize,
        stroke: usize,
    },
    #[error("correspondence {correspondence}: vertex {vertex} is out of range (the mesh has {count} vertices)")]
    Vertex {
        correspondence: usize,
        vertex: u32,
        count: usize,
    },
    #[error("correspondence {correspondence}: {error}")]
    Snap {
        correspondence: usize,
        error: StrokeError,
    },
    #[error("the alignment: {0}")]
    Align(#[from] AlignError),
    #[error("the rotation anchor of correspondence {correspondence}: {error}")]
    Anchor {
        correspondence: usize,
        error: AnchorError,
    },
    #[error("the template's outline: {0}")]
    Contour(#[from] ContourError),
    #[error("automatic correspondences: {0}")]
    Correspond(#[from] CorrespondError),
}

/// A processed sketch: the view, the strokes ready for fitting and the
/// user's correspondences snapped onto them.
#[derive(Debug, Clone, PartialEq)]
pub struct Sketch {
    pub frame: Frame,
    pub strokes: Vec<ProcessedStroke>,
    pub pins: Vec<Pin>,
}

impl Sketch {
    /// Process `strokes` (resampled at the default spacing, then smoothed)
    /// and snap `correspondences` (stroke, click, vertex), on a mesh of
    /// `vertex_count` vertices.
    pub fn new(
        view: &View,
        strokes: &[Stroke],
        smoothing: &Smoothing,
        correspondences: &[(usize, [f64; 2], u32)],
        vertex_count: usize,
    ) -> Result<Sketch, SketchError> {
        let frame = Frame::new(view)?;
        for (i, s) in strokes.iter().enumerate() {
            s.validate()
                .map_err(|error| SketchError::Stroke { stroke: i, error })?;
        }
        let processed = match default_spacing(strokes) {
            Some(h) => strokes
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    ProcessedStroke::new(s, h, smoothing)
                        .map_err(|error| SketchError::Stroke { stroke: i, error })
                })
                .collect::<Result<Vec<_>, _>>()?,
            None => Vec::new(),
        };
        let mut pins = Vec::with_capacity(correspondences.len());
        for (k, &(stroke, click, vertex)) in correspondences.iter().enumerate() {
            let Some(s) = processed.get(stroke) else {
                return Err(SketchError::NoStroke {
                    correspondence: k,
                    stroke,
                });
            };
            if vertex as usize >= vertex_count {
                return Err(SketchError::Vertex {
                    correspondence: k,
                    vertex,
                    count: vertex_count,
                });
            }
            // The point lands on the stroke as drawn (exact for a clean
            // sketch); the normal is the processed stroke's there.
            let raw = &strokes[stroke];
            let point = if click.iter().all(|c| c.is_finite()) {
                nearest_on_polyline(&raw.points, raw.closed, click).map_or(click, |b| b.3)
            } else {
                click
            };
            let snap = s.snap(point).map_err(|error| SketchError::Snap {
                correspondence: k,
                error,
            })?;
            pins.push(Pin {
                vertex,
                point,
                normal: snap.normal,
                stroke,
            });
        }
        Ok(Sketch {
            frame,
            strokes: processed,
            pins,
        })
    }

    /// Every stroke sample, #S by 2.
    pub fn samples(&self) -> Vec<[f64; 2]> {
        self.strokes
            .iter()
            .flat_map(|s| s.points().iter().copied())
            .collect()
    }

    /// Length of the diagonal of the samples' bounding box (the sketch size).
    pub fn diagonal(&self) -> f64 {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in self.strokes.iter().flat_map(|s| s.points()) {
            for d in 0..2 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let d = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt();
        if d.is_finite() {
            d
        } else {
            0.0
        }
    }

    /// The similarity that puts the pins' vertices at `positions` (#V by 3)
    /// onto their sketch points (§6.4), keeping the depth of `keep_depth_of`.
    pub fn align(
        &self,
        positions: &[[f64; 3]],
        keep_depth_of: [f64; 3],
    ) -> Result<Alignment, SketchError> {
        let pairs: Vec<Pair> = self
            .pins
            .iter()
            .map(|p| Pair::new(positions[p.vertex as usize], p.point))
            .collect();
        Ok(align(&pairs, &self.frame, keep_depth_of)?)
    }

    /// The projection constraints of `points` (vertex, target, weight) in this view.
    pub fn projection(&self, points: Vec<(u32, [f64; 2], Weight)>) -> Projection {
        let r = self.frame.rotation;
        Projection {
            axes: std::array::from_fn(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
            origin: [
                self.frame.origin.x,
                self.frame.origin.y,
                self.frame.origin.z,
            ],
            points,
        }
    }

    /// The rotation anchors of the pins for the gradient method (§5.4.1–3):
    /// per pin, the rotation taking its anchor facet's normal on the rest
    /// mesh `rest` to the augmented stroke normal, for the rest vertices
    /// nearer to that pin than to any other and within [`anchor_radius`]
    /// of it. An anchor region rather than a single vertex: harmonic weights
    /// pinned at isolated vertices have log-shaped spikes there and are
    /// nearly flat elsewhere, which would average the rotations away.
    pub fn rotation_anchors(
        &self,
        rest: &TriMesh,
        topology: &Topology,
    ) -> Result<Vec<RotationGroup>, SketchError> {
        let centres: Vec<Vector3<f64>> = self
            .pins
            .iter()
            .map(|p| Vector3::from(rest.positions[p.vertex as usize]))
            .collect();
        let radius = anchor_radius(rest, &centres);
        let mut groups: Vec<Vec<u32>> = self.pins.iter().map(|p| vec![p.vertex]).collect();
        let pinned: std::collections::HashSet<u32> = self.pins.iter().map(|p| p.vertex).collect();
        for (v, p) in rest.positions.iter().enumerate() {
            if pinned.contains(&(v as u32)) {
                continue;
            }
            let p = Vector3::from(*p);
            let nearest = centres
                .iter()
                .enumerate()
                .map(|(k, c)| (k, (p - c).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, d)) = nearest {
                if d <= radius {
                    groups[k].push(v as u32);
                }
            }
        }
        self.pins
            .iter()
            .zip(groups)
            .enumerate()
            .map(|(k, (p, group))| {
                sketch_anchor(rest, topology, p.vertex, &self.frame.rotation, p.normal)
                    .map(|a| (group, a.rotation))
                    .map_err(|error| SketchError::Anchor {
                        correspondence: k,
                        error,
                    })
            })
            .collect()
    }
}

/// Radius of a pin's anchor region: half the distance between the two
/// nearest pins, at most [`ANCHOR_RADIUS`] of the rest mesh's bounding-box
/// diagonal.
pub fn anchor_radius(rest: &TriMesh, centres: &[Vector3<f64>]) -> f64 {
    let (lo, hi) = rest.bbox();
    let diag = Vector3::from(hi) - Vector3::from(lo);
    let mut nearest = f64::INFINITY;
    for (i, a) in centres.iter().enumerate() {
        for b in &centres[i + 1..] {
            let d = (a - b).norm();
            if d > 0.0 {
                nearest = nearest.min(d);
            }
        }
    }
    (0.5 * nearest).min(ANCHOR_RADIUS * diag.norm())
}

/// How [`fit`] deforms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Weight of a user's pair, β/α of the thesis' eq. 4.4.
    pub weight: Weight,
    /// Match the strokes to the template's outline automatically (§11).
    pub auto_correspond: bool,
    /// Anchor rotations at the pins (the gradient method, §5.4).
    pub rotations: bool,
}

/// What [`fit`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted<O> {
    /// The last solve's answer, and its #V by 3 positions.
    pub outcome: O,
    pub positions: Vec<[f64; 3]>,
    /// The constraints of the last solve (the caller's plus the sketch's).
    pub constraints: Constraints,
    /// RMS over the stroke samples of the distance to the answer's projected
    /// outline (sketch units).
    pub rms: f64,
    /// Vertices the sketch constrains (user and automatic pairs).
    pub matched: usize,
    /// Correspond–deform rounds (1 without automatic correspondences).
    pub rounds: usize,
}

/// Why a fit failed: the sketch, or the caller's solve.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FitError<E> {
    #[error(transparent)]
    Sketch(#[from] SketchError),
    #[error("the solve failed")]
    Solve(E),
}

/// Fit the template (rest mesh `rest`, its `topology`, the caller's `base`
/// constraints) to `sketch`. `solve` deforms for a set of constraints and
/// returns its answer and #V by 3 positions; iterative methods continue from
/// the previous solve's positions, as a `Deformer` does. Each round's
/// constraints keep the vertex set of the user's pairs, so a session that
/// fits again with the same pairs reuses its factorization.
pub fn fit<O, E>(
    sketch: &Sketch,
    rest: &TriMesh,
    topology: &Topology,
    base: &Constraints,
    options: &FitOptions,
    mut solve: impl FnMut(&Constraints) -> Result<(O, Vec<[f64; 3]>), E>,
) -> Result<Fitted<O>, FitError<E>> {
    let user: Vec<(u32, [f64; 2], Weight)> = sketch
        .pins
        .iter()
        .map(|p| (p.vertex, p.point, options.weight))
        .collect();
    let mut constraints = base.clone();
    if options.rotations {
        constraints
            .rotations
            .extend(sketch.rotation_anchors(rest, topology)?);
    }
    let with_points = |c: &Constraints, points: Vec<(u32, [f64; 2], Weight)>| Constraints {
        projection: Some(sketch.projection(points)),
        ..c.clone()
    };
    let extractor = ContourExtractor::with_topology(rest, topology);
    let samples = sketch.samples();
    let rms_of = |positions: &[[f64; 3]]| -> Result<f64, SketchError> {
        let outline = extractor.extract(positions, &sketch.frame)?.outline;
        Ok(outline_rms(&samples, &outline)?)
    };

    let mut current = with_points(&constraints, user.clone());
    let (mut outcome, mut positions) = solve(&current).map_err(FitError::Solve)?;
    let mut rounds = 1;
    let mut matched = distinct(&user);
    if options.auto_correspond && !samples.is_empty() {
        let auto_weight = Weight::new(AUTO_WEIGHT * options.weight.get()).unwrap_or(options.weight);
        let stroke_samples: Vec<StrokeSamples<'_>> = sketch
            .strokes
            .iter()
            .map(|s| StrokeSamples {
                points: s.points(),
                normals: s.normals(),
            })
            .collect();
        let pinned: std::collections::HashSet<u32> = user.iter().map(|p| p.0).collect();
        let mut previous: Option<Vec<u32>> = None;
        let mut rms = rms_of(&positions)?;
        let mut params =
            CorrespondParams::for_sketch_size(sketch.diagonal()).widened(START_SIGMA * rms);
        while rounds < MAX_ROUNDS {
            let outline = extractor
                .extract(&positions, &sketch.frame)
                .map_err(SketchError::from)?
                .outline;
            if outline.is_empty() {
                break;
            }
            let pairs = correspond(&stroke_samples, &outline, params).map_err(SketchError::from)?;
            let mut points = user.clone();
            points.extend(
                pairs
                    .iter()
                    .filter(|p| !pinned.contains(&p.vertex))
                    .map(|p| (p.vertex, p.point, auto_weight)),
            );
            let mut set: Vec<u32> = points.iter().map(|p| p.0).collect();
            set.sort_unstable();
            if previous.as_ref() == Some(&set) {
                break;
            }
            let next = with_points(&constraints, points);
            let (o, p) = solve(&next).map_err(FitError::Solve)?;
            rounds += 1;
            let next_rms = rms_of(&p)?;
            let improved = next_rms < rms * (1.0 - STALL);
            if next_rms <= rms {
                (outcome, positions, current, rms) = (o, p, next, next_rms);
                matched = set.len();
            }
            if !improved {
                break;
            }
            previous = Some(set);
            params = params.shrunk(SHRINK);
        }
    }
    let rms = if samples.is_empty() {
        0.0
    } else {
        rms_of(&positions)?
    };
    Ok(Fitted {
        outcome,
        positions,
        constraints: current,
        rms,
        matched,
        rounds,
    })
}

/// Number of distinct vertices among `points`.
fn distinct(points: &[(u32, [f64; 2], Weight)]) -> usize {
    let mut v: Vec<u32> = points.iter().map(|p| p.0).collect();
    v.sort_unstable();
    v.dedup();
    v.len()
}
