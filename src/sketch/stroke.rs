//! Sketch strokes: validation, arc-length resampling, smoothing, tangents,
//! outward normals and snapping a click to a stroke (docs/algorithms.md §7).
//!
//! A [`Stroke`] is a polyline in sketch coordinates `(u, v)` of its view
//! ([`super::view`]), **v up**. A front end with y-down screen coordinates
//! flips y before sending; otherwise the counter-clockwise rule below gives
//! inward normals.
//!
//! [`ProcessedStroke::new`] runs the pipeline in the order the sketch-fitting
//! thesis needs (§3.1: normals drive the deformation, so they are computed
//! from the smoothed curve):
//!
//! 1. validate ([`Stroke::validate`]): finite coordinates, at least two
//!    distinct points;
//! 2. resample by arc length ([`Stroke::resample`], §7 item 2) with the
//!    spacing [`default_spacing`] unless the caller picks one;
//! 3. smooth ([`smooth`], the thesis' eq. 3.1 or Taubin's λ|μ, §7 item 3);
//! 4. tangents by central differences and normals `n = (t_y, −t_x)`
//!    ([`tangents`], [`normals`], §7 items 4–5).
//!
//! [`ProcessedStroke::snap`] projects a click onto the stroke (thesis
//! Fig. 3.2, §7 item 6). Every failure is a [`StrokeError`] naming the point
//! at fault where there is one; nothing here panics or returns NaN.

use thiserror::Error;

/// Largest accepted coordinate magnitude: far beyond any screen or world
/// unit, and small enough that every sum and difference of points stays finite.
pub const MAX_COORDINATE: f64 = 1e12;
/// Samples per diagonal of the sketch's bounding box in [`default_spacing`].
pub const SAMPLES_PER_DIAGONAL: f64 = 200.0;
/// Most samples one stroke is resampled to, whatever the spacing asked for.
pub const MAX_SAMPLES: usize = 4096;
/// Most smoothing iterations accepted.
pub const MAX_ITERATIONS: usize = 1000;
/// Widest smoothing window (samples on each side) accepted.
pub const MAX_WINDOW: usize = 16;
/// Largest per-iteration gain of any frequency accepted for Taubin smoothing.
pub const MAX_PASSBAND_GAIN: f64 = 1.01;
/// Smoothing that leaves less than this fraction of the length has collapsed.
const COLLAPSE_FRACTION: f64 = 1e-6;

/// One stroke as drawn: a polyline in sketch coordinates (v up).
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    /// Points in drawing order, `(u, v)`.
    pub points: Vec<[f64; 2]>,
    /// Whether the last point joins the first (a contour).
    pub closed: bool,
}

/// Why a stroke (or its processing parameters, or a click) is refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum StrokeError {
    #[error("point {index} has a non-finite coordinate")]
    NonFinite { index: usize },
    #[error("point {index} has a coordinate beyond ±1e12")]
    OutOfRange { index: usize },
    #[error("a stroke needs at least 2 points, this one has {count}")]
    TooFewPoints { count: usize },
    #[error("all points of the stroke coincide, so it has zero length")]
    ZeroLength,
    #[error("the resampling spacing must be finite and positive")]
    BadSpacing,
    #[error("smoothing {field}: {reason}")]
    BadSmoothing {
        field: &'static str,
        reason: &'static str,
    },
    #[error("smoothing left the stroke degenerate (shrunk to a point); use fewer iterations or a finer spacing")]
    Collapsed,
    #[error("the click has a non-finite coordinate")]
    NonFiniteClick,
}

impl StrokeError {
    /// Index of the input point at fault, if one is.
    pub fn point(&self) -> Option<usize> {
        match *self {
            StrokeError::NonFinite { index } | StrokeError::OutOfRange { index } => Some(index),
            _ => None,
        }
    }
}

impl Stroke {
    /// Checks coordinates (finite, within [`MAX_COORDINATE`]) and that the
    /// stroke has at least two distinct points.
    pub fn validate(&self) -> Result<(), StrokeError> {
        for (index, p) in self.points.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(StrokeError::NonFinite { index });
            }
            if p.iter().any(|c| c.abs() > MAX_COORDINATE) {
                return Err(StrokeError::OutOfRange { index });
            }
        }
        if self.points.len() < 2 {
            return Err(StrokeError::TooFewPoints {
                count: self.points.len(),
            });
        }
        let first = self.points[0];
        if self.points.iter().all(|&p| p == first) {
            return Err(StrokeError::ZeroLength);
        }
        Ok(())
    }

    /// Polyline length, with the closing segment for a closed stroke.
    pub fn length(&self) -> f64 {
        polyline_length(&self.points, self.closed)
    }

    /// Resampling by arc length with spacing at most `h` (§7 item 2).
    ///
    /// Zero-length segments are removed first. With `L` the length and
    /// `m = ⌈L/h⌉` intervals, the samples sit at arc lengths `jL/m`, so they
    /// are equally spaced and an open stroke keeps both endpoints (`m + 1`
    /// samples); a closed stroke includes the closing segment and drops the
    /// duplicate end point (`m ≥ 3` samples). The count never exceeds
    /// [`MAX_SAMPLES`]: past it the spacing grows instead.
    pub fn resample(&self, h: f64) -> Result<Vec<[f64; 2]>, StrokeError> {
        self.validate()?;
        if !(h.is_finite() && h > 0.0) {
            return Err(StrokeError::BadSpacing);
        }
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(self.points.len() + 1);
        for &p in &self.points {
            if pts.last() != Some(&p) {
                pts.push(p);
            }
        }
        if self.closed {
            while pts.len() > 2 && pts.last() == pts.first() {
                pts.pop();
            }
            let first = pts[0];
            pts.push(first);
        }
        // Segment k runs from pts[k] to pts[k + 1]; cum[k] is the arc length at pts[k].
        let mut cum = Vec::with_capacity(pts.len());
        cum.push(0.0);
        for w in pts.windows(2) {
            cum.push(cum[cum.len() - 1] + dist(w[0], w[1]));
        }
        let total = cum[cum.len() - 1];
        // ⌈L/h⌉ with a little slack so L = 10, h = 1 gives 10 intervals, not 11.
        let wanted = (total / h * (1.0 - 1e-12)).ceil();
        let (lo, hi) = if self.closed {
            (3.0, MAX_SAMPLES as f64)
        } else {
            (1.0, (MAX_SAMPLES - 1) as f64)
        };
        let m = wanted.clamp(lo, hi) as usize;
        let count = if self.closed { m } else { m + 1 };
        let mut out = Vec::with_capacity(count);
        let mut k = 0;
        for j in 0..count {
            if !self.closed && j == m {
                out.push(pts[pts.len() - 1]);
                break;
            }
            let s = total * j as f64 / m as f64;
            while k + 2 < pts.len() && s > cum[k + 1] {
                k += 1;
            }
            let len = cum[k + 1] - cum[k];
            let t = ((s - cum[k]) / len).clamp(0.0, 1.0);
            out.push(lerp(pts[k], pts[k + 1], t));
        }
        Ok(out)
    }
}

/// The default resampling spacing of a sketch: its bounding-box diagonal over
/// [`SAMPLES_PER_DIAGONAL`] (§7 item 2). `None` when the sketch has no
/// finite extent (no finite point, or all points equal).
///
/// Tying the spacing to the whole sketch (not to each stroke) keeps the
/// sample density equal across strokes, so smoothing with a window of `k`
/// samples means the same length everywhere; 200 per diagonal puts about 450
/// samples on a circle filling the sketch, fine enough for the template's
/// silhouette detail, while [`MAX_SAMPLES`] bounds what a long scribble costs.
pub fn default_spacing(strokes: &[Stroke]) -> Option<f64> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in strokes.iter().flat_map(|s| &s.points) {
        if p.iter().all(|c| c.is_finite() && c.abs() <= MAX_COORDINATE) {
            for d in 0..2 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
    }
    let h = (hi[0] - lo[0]).hypot(hi[1] - lo[1]) / SAMPLES_PER_DIAGONAL;
    (h.is_finite() && h > 0.0).then_some(h)
}

/// Stroke smoothing parameters (§7 item 3).
///
/// One iteration of the thesis' eq. 3.1 moves every sample towards the mean
/// of its `window` neighbours on each side:
/// `p'_i = λ · mean(p_{i−k} … p_{i−1}, p_{i+1} … p_{i+k}) + (1 − λ) p_i`.
/// Closed strokes wrap (the window is capped at `(n − 1)/2`); the endpoints of
/// open strokes stay fixed and the window shrinks symmetrically near them, so
/// a uniformly sampled straight line is a fixed point. With `mu = Some(μ)` an
/// iteration is Taubin's λ|μ pair (Taubin 1995): the step with `λ`, then the
/// same step with `μ < −λ`, which undoes the shrinkage of the low frequencies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothing {
    /// λ in (0, 1].
    pub lambda: f64,
    /// Iterations, at most [`MAX_ITERATIONS`]; 0 disables smoothing.
    pub iterations: usize,
    /// Neighbours `k` on each side, 1 to [`MAX_WINDOW`].
    pub window: usize,
    /// Taubin's μ: `None` is plain eq. 3.1.
    pub mu: Option<f64>,
}

impl Smoothing {
    /// No smoothing.
    pub const NONE: Smoothing = Smoothing {
        lambda: 0.5,
        iterations: 0,
        window: 1,
        mu: None,
    };

    /// The API's default "light smoothing": eq. 3.1 with λ = 0.5, k = 1, five
    /// iterations. λ = 0.5 with k = 1 cancels the sample-to-sample zigzag (the
    /// gain at the highest frequency is `1 − 2λ = 0`) and damps a ripple of
    /// wavelength `w` samples by `(1 − λ(1 − cos 2π/w))⁵` (one half at
    /// w ≈ 8.5, about 4% of the sketch diagonal at the default spacing),
    /// while a closed contour of `n` samples shrinks only by about
    /// `5 λ 2π²/n²` (2.5e-4 at the ~450 default samples of a circle filling
    /// the sketch), so plain eq. 3.1 needs no Taubin correction here.
    pub const LIGHT: Smoothing = Smoothing {
        lambda: 0.5,
        iterations: 5,
        window: 1,
        mu: None,
    };

    /// Taubin's λ|μ smoothing with `k` = 1 and its common `λ = 0.5, μ = −0.53`.
    pub fn taubin(iterations: usize) -> Smoothing {
        Smoothing {
            lambda: 0.5,
            iterations,
            window: 1,
            mu: Some(-0.53),
        }
    }

    /// Checks the ranges documented on the fields. For Taubin, additionally
    /// `−1 ≤ μ < −λ`, the highest frequency must not grow
    /// (`|(1 − 2λ)(1 − 2μ)| ≤ 1`) and the pass-band peak gain
    /// `1 + (λ + μ)²/(4|λμ|)` must stay below [`MAX_PASSBAND_GAIN`], so no
    /// accepted setting amplifies the stroke without bound.
    pub fn validate(&self) -> Result<(), StrokeError> {
        let bad = |field, reason| Err(StrokeError::BadSmoothing { field, reason });
        let l = self.lambda;
        if !(l.is_finite() && l > 0.0 && l <= 1.0) {
            return bad("lambda", "must be in (0, 1]");
        }
        if self.iterations > MAX_ITERATIONS {
            return bad("iterations", "must be at most 1000");
        }
        if self.window == 0 || self.window > MAX_WINDOW {
            return bad("window", "must be 1 to 16 samples");
        }
        if let Some(mu) = self.mu {
            if !(mu.is_finite() && (-1.0..-l).contains(&mu)) {
                return bad("mu", "must satisfy -1 <= mu < -lambda");
            }
            if ((1.0 - 2.0 * l) * (1.0 - 2.0 * mu)).abs() > 1.0 {
                return bad("mu", "amplifies the highest frequency with this lambda");
            }
            if 1.0 + (l + mu).powi(2) / (4.0 * (l * mu).abs()) > MAX_PASSBAND_GAIN {
                return bad("mu", "amplifies the pass band by more than 1%");
            }
        }
        Ok(())
    }
}

impl Default for Smoothing {
    fn default() -> Self {
        Smoothing::LIGHT
    }
}

/// Smooths the `n` samples of a stroke in place (§7 item 3, the thesis'
/// eq. 3.1, or Taubin's λ|μ; see [`Smoothing`]). Fails on invalid parameters
/// or when the result has collapsed (less than 1e-6 of the length left).
pub fn smooth(points: &mut [[f64; 2]], closed: bool, s: &Smoothing) -> Result<(), StrokeError> {
    s.validate()?;
    if s.iterations == 0 || points.len() < 3 {
        return Ok(());
    }
    let before = polyline_length(points, closed);
    let mut scratch = points.to_vec();
    for _ in 0..s.iterations {
        smooth_step(points, &mut scratch, closed, s.window, s.lambda);
        points.copy_from_slice(&scratch);
        if let Some(mu) = s.mu {
            smooth_step(points, &mut scratch, closed, s.window, mu);
            points.copy_from_slice(&scratch);
        }
    }
    let after = polyline_length(points, closed);
    let finite = points.iter().flatten().all(|c| c.is_finite());
    if !(finite && after.is_finite() && after > COLLAPSE_FRACTION * before) {
        return Err(StrokeError::Collapsed);
    }
    Ok(())
}

/// One Jacobi step `dst_i = src_i + f (mean of the window − src_i)`.
fn smooth_step(src: &[[f64; 2]], dst: &mut [[f64; 2]], closed: bool, window: usize, f: f64) {
    let n = src.len();
    for i in 0..n {
        let k = if closed {
            window.min((n - 1) / 2)
        } else {
            window.min(i).min(n - 1 - i)
        };
        if k == 0 {
            dst[i] = src[i];
            continue;
        }
        let mut sum = [0.0; 2];
        for j in 1..=k {
            let (a, b) = if closed {
                ((i + n - j) % n, (i + j) % n)
            } else {
                (i - j, i + j)
            };
            sum[0] += src[a][0] + src[b][0];
            sum[1] += src[a][1] + src[b][1];
        }
        let c = 1.0 / (2 * k) as f64;
        dst[i] = [
            src[i][0] + f * (c * sum[0] - src[i][0]),
            src[i][1] + f * (c * sum[1] - src[i][1]),
        ];
    }
}

/// Unit tangents of `n` samples (§7 item 4): central differences
/// `normalize(p_{i+1} − p_{i−1})`, one-sided at the ends of an open stroke,
/// wrapping for a closed one. Where that difference vanishes (a stroke
/// turning back on itself) the forward, then the backward difference is
/// used; a sample that coincides with both neighbours takes the tangent of
/// the nearest sample that has one, and `(1, 0)` if none has.
pub fn tangents(points: &[[f64; 2]], closed: bool) -> Vec<[f64; 2]> {
    let n = points.len();
    let mut t: Vec<Option<[f64; 2]>> = (0..n)
        .map(|i| {
            let (prev, next) = if closed {
                ((i + n - 1) % n, (i + 1) % n)
            } else {
                (i.saturating_sub(1), (i + 1).min(n - 1))
            };
            let (p, c, q) = (points[prev], points[i], points[next]);
            unit(sub(q, p))
                .or_else(|| unit(sub(q, c)))
                .or_else(|| unit(sub(c, p)))
        })
        .collect();
    for i in 1..n {
        if t[i].is_none() {
            t[i] = t[i - 1];
        }
    }
    for i in (0..n.saturating_sub(1)).rev() {
        if t[i].is_none() {
            t[i] = t[i + 1];
        }
    }
    t.into_iter().map(|d| d.unwrap_or([1.0, 0.0])).collect()
}

/// Outward normals of unit tangents by the counter-clockwise convention
/// (§7 item 5, thesis §1.2.1): `n = (t_y, −t_x)`, the tangent turned by −90°.
/// For a contour drawn counter-clockwise in v-up coordinates this points out
/// of the enclosed region; drawn clockwise, into it.
pub fn normals(tangents: &[[f64; 2]]) -> Vec<[f64; 2]> {
    tangents.iter().map(|t| [t[1], -t[0]]).collect()
}

/// Signed area of the polygon through `points` (closed by the chord from the
/// last point to the first): `½ Σ (x_i y_{i+1} − x_{i+1} y_i)`, positive when
/// the points run counter-clockwise (§7 item 5). Computed relative to the
/// first point, which leaves the value unchanged and keeps it accurate far
/// from the origin.
pub fn signed_area(points: &[[f64; 2]]) -> f64 {
    let Some(&o) = points.first() else {
        return 0.0;
    };
    let n = points.len();
    let mut twice = 0.0;
    for i in 0..n {
        let a = sub(points[i], o);
        let b = sub(points[(i + 1) % n], o);
        twice += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * twice
}

/// A stroke ready for fitting: resampled, smoothed, with unit tangents and
/// outward normals per sample (at least two samples).
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessedStroke {
    points: Vec<[f64; 2]>,
    tangents: Vec<[f64; 2]>,
    normals: Vec<[f64; 2]>,
    closed: bool,
}

/// The nearest point of a processed stroke to a click.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snap {
    /// The nearest point on the stroke.
    pub point: [f64; 2],
    /// Segment from sample `segment` to sample `segment + 1` (for a closed
    /// stroke, the last segment returns to sample 0).
    pub segment: usize,
    /// Position on the segment, in [0, 1].
    pub t: f64,
    /// The samples' normals interpolated with `t`, normalised.
    pub normal: [f64; 2],
    /// Distance from the click to `point`.
    pub distance: f64,
}

impl ProcessedStroke {
    /// Validates, resamples with spacing `spacing` (see [`default_spacing`]),
    /// smooths, and computes tangents and normals, in that order.
    pub fn new(
        stroke: &Stroke,
        spacing: f64,
        smoothing: &Smoothing,
    ) -> Result<ProcessedStroke, StrokeError> {
        smoothing.validate()?;
        let mut points = stroke.resample(spacing)?;
        smooth(&mut points, stroke.closed, smoothing)?;
        let tangents = tangents(&points, stroke.closed);
        let normals = normals(&tangents);
        Ok(ProcessedStroke {
            points,
            tangents,
            normals,
            closed: stroke.closed,
        })
    }

    /// #S samples `(u, v)`.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// #S unit tangents (the drawing direction).
    pub fn tangents(&self) -> &[[f64; 2]] {
        &self.tangents
    }

    /// #S unit outward normals `(t_y, −t_x)`.
    pub fn normals(&self) -> &[[f64; 2]] {
        &self.normals
    }

    /// Whether the last sample joins the first.
    pub fn closed(&self) -> bool {
        self.closed
    }

    /// Polyline length of the samples (with the closing segment if closed).
    pub fn length(&self) -> f64 {
        polyline_length(&self.points, self.closed)
    }

    /// Signed area of the samples' polygon; positive when drawn counter-clockwise.
    pub fn signed_area(&self) -> f64 {
        signed_area(&self.points)
    }

    /// The nearest point to `click` (§7 item 6, thesis Fig. 3.2): every
    /// segment `(a, b)` is tried with `t = clamp((q − a)·(b − a)/|b − a|², 0, 1)`,
    /// `p = a + t (b − a)`; the first closest wins. The normal is
    /// `normalize((1 − t) n_a + t n_b)`, or the segment's own normal where
    /// those cancel.
    pub fn snap(&self, click: [f64; 2]) -> Result<Snap, StrokeError> {
        if !click.iter().all(|c| c.is_finite()) {
            return Err(StrokeError::NonFiniteClick);
        }
        let n = self.points.len();
        let best = nearest_on_polyline(&self.points, self.closed, click);
        // A processed stroke has at least two samples, so there is a segment.
        let (d2, segment, t, point) = best.unwrap_or((0.0, 0, 0.0, self.points[0]));

        let (na, nb) = (self.normals[segment], self.normals[(segment + 1) % n]);
        let d = sub(self.points[(segment + 1) % n], self.points[segment]);
        let normal = unit(lerp(na, nb, t))
            .or_else(|| unit([d[1], -d[0]]))
            .unwrap_or(na);
        Ok(Snap {
            point,
            segment,
            t,
            normal,
            distance: d2.sqrt(),
        })
    }
}

/// The nearest point of the polyline `points` (closed: with the segment back
/// to the first point) to `q`: (squared distance, segment, t, point), the
/// first closest on ties; `None` without a segment.
pub fn nearest_on_polyline(
    points: &[[f64; 2]],
    closed: bool,
    q: [f64; 2],
) -> Option<(f64, usize, f64, [f64; 2])> {
    let n = points.len();
    let segments = match (closed, n) {
        (_, 0 | 1) => 0,
        (true, _) => n,
        (false, _) => n - 1,
    };
    let mut best: Option<(f64, usize, f64, [f64; 2])> = None;
    for k in 0..segments {
        let a = points[k];
        let b = points[(k + 1) % n];
        let d = sub(b, a);
        let dd = d[0] * d[0] + d[1] * d[1];
        let t = if dd > 0.0 {
            let w = sub(q, a);
            ((w[0] * d[0] + w[1] * d[1]) / dd).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = lerp(a, b, t);
        let e = sub(q, p);
        let d2 = e[0] * e[0] + e[1] * e[1];
        if best.is_none_or(|(bd, ..)| d2 < bd) {
            best = Some((d2, k, t, p));
        }
    }
    best
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

fn polyline_length(points: &[[f64; 2]], closed: bool) -> f64 {
    let open: f64 = points.windows(2).map(|w| dist(w[0], w[1])).sum();
    match (closed, points.first(), points.last()) {
        (true, Some(&a), Some(&b)) => open + dist(b, a),
        _ => open,
    }
}

/// `d / |d|`, or `None` for a zero (or non-finite) vector; scaled first so
/// tiny vectors still give unit results.
fn unit(d: [f64; 2]) -> Option<[f64; 2]> {
    let m = d[0].abs().max(d[1].abs());
    if !(m > 0.0 && m.is_finite()) {
        return None;
    }
    let (x, y) = (d[0] / m, d[1] / m);
    let r = x.hypot(y);
    Some([x / r, y / r])
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn open(points: &[[f64; 2]]) -> Stroke {
        Stroke {
            points: points.to_vec(),
            closed: false,
        }
    }

    /// `n` samples of a circle of radius `r`, counter-clockwise from angle 0.
    fn circle(n: usize, r: f64) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let a = 2.0 * PI * i as f64 / n as f64;
                [r * a.cos(), r * a.sin()]
            })
            .collect()
    }

    fn mean_radius(p: &[[f64; 2]]) -> f64 {
        p.iter().map(|q| q[0].hypot(q[1])).sum::<f64>() / p.len() as f64
    }

    fn close(a: [f64; 2], b: [f64; 2], tol: f64) -> bool {
        (a[0] - b[0]).abs() <= tol && (a[1] - b[1]).abs() <= tol
    }

    /// Variance of the discrete curvature (turning angle over the mean
    /// length of the two adjacent edges) around a closed polygon.
    fn curvature_variance(p: &[[f64; 2]]) -> f64 {
        let n = p.len();
        let k: Vec<f64> = (0..n)
            .map(|i| {
                let a = sub(p[i], p[(i + n - 1) % n]);
                let b = sub(p[(i + 1) % n], p[i]);
                let turn = (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1]);
                turn / (0.5 * (a[0].hypot(a[1]) + b[0].hypot(b[1])))
            })
            .collect();
        let m = k.iter().sum::<f64>() / n as f64;
        k.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64
    }

    #[test]
    fn straight_segment_resamples_to_equal_steps_and_keeps_its_length() {
        let s = open(&[[0.0, 0.0], [10.0, 0.0]]);
        let r = s.resample(1.0).unwrap();
        assert_eq!(r.len(), 11);
        for (i, p) in r.iter().enumerate() {
            assert!(close(*p, [i as f64, 0.0], 1e-12), "{i}: {p:?}");
        }
        assert!((polyline_length(&r, false) - 10.0).abs() < 1e-12);

        // A slanted segment through interior points (some repeated) keeps its
        // length too, and both endpoints.
        let s = open(&[[1.0, 2.0], [2.5, 4.0], [2.5, 4.0], [4.0, 6.0]]);
        let r = s.resample(0.3).unwrap();
        assert!((polyline_length(&r, false) - s.length()).abs() < 1e-12);
        assert_eq!(r[0], [1.0, 2.0]);
        assert_eq!(*r.last().unwrap(), [4.0, 6.0]);
        let step = s.length() / (r.len() - 1) as f64;
        assert!(step <= 0.3);
        for w in r.windows(2) {
            assert!((dist(w[0], w[1]) - step).abs() < 1e-12);
        }
    }

    #[test]
    fn closed_square_keeps_its_perimeter_and_drops_the_duplicate_end() {
        let sq = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]];
        let s = Stroke {
            points: sq.to_vec(),
            closed: true,
        };
        assert!((s.length() - 4.0).abs() < 1e-15);
        let r = s.resample(0.25).unwrap();
        assert_eq!(r.len(), 16);
        assert!((polyline_length(&r, true) - 4.0).abs() < 1e-12);
        assert!(r.iter().skip(1).all(|p| !close(*p, r[0], 1e-12)));
        // Spacing that misses the corners cuts them: never longer, and each
        // corner loses at most h (1 − 1/√2).
        let r = s.resample(0.3).unwrap();
        let h = 4.0 / r.len() as f64;
        let l = polyline_length(&r, true);
        assert!(l <= 4.0 + 1e-12, "{l}");
        assert!(l >= 4.0 - 4.0 * h * (1.0 - 0.5f64.sqrt()), "{l}");
        // Counter-clockwise square: area +1, less at most h²/8 per cut corner.
        assert!((signed_area(&sq) - 1.0).abs() < 1e-15);
        let a = signed_area(&r);
        assert!(a <= 1.0 && a >= 1.0 - h * h / 2.0, "{a}");
    }

    #[test]
    fn sample_count_is_capped() {
        let s = open(&[[0.0, 0.0], [1.0, 0.0]]);
        assert_eq!(s.resample(1e-9).unwrap().len(), MAX_SAMPLES);
        assert_eq!(s.resample(f64::MIN_POSITIVE).unwrap().len(), MAX_SAMPLES);
        let c = Stroke {
            points: circle(10, 1.0),
            closed: true,
        };
        assert_eq!(c.resample(1e-9).unwrap().len(), MAX_SAMPLES);
        // A huge spacing still leaves a segment (open) or a triangle (closed).
        assert_eq!(s.resample(1e9).unwrap().len(), 2);
        assert_eq!(c.resample(1e9).unwrap().len(), 3);
    }

    #[test]
    fn default_spacing_is_a_fraction_of_the_sketch_diagonal() {
        let a = open(&[[0.0, 0.0], [3.0, 0.0]]);
        let b = open(&[[0.0, 4.0], [f64::NAN, 1.0]]);
        assert_eq!(default_spacing(&[a.clone(), b]), Some(5.0 / 200.0));
        assert_eq!(default_spacing(&[]), None);
        assert_eq!(default_spacing(&[open(&[[1.0, 1.0], [1.0, 1.0]])]), None);
        // A circle filling the sketch gets about 444 samples.
        let c = Stroke {
            points: circle(360, 1.0),
            closed: true,
        };
        let h = default_spacing(std::slice::from_ref(&c)).unwrap();
        let n = c.resample(h).unwrap().len();
        assert!((440..=446).contains(&n), "{n}");
    }

    #[test]
    fn straight_line_is_a_fixed_point_of_smoothing() {
        let line = open(&[[0.0, 1.0], [7.0, 4.5]]).resample(0.25).unwrap();
        for s in [
            Smoothing {
                lambda: 0.3,
                iterations: 20,
                window: 1,
                mu: None,
            },
            Smoothing {
                lambda: 1.0,
                iterations: 7,
                window: 4,
                mu: None,
            },
            Smoothing::taubin(30),
        ] {
            let mut p = line.clone();
            smooth(&mut p, false, &s).unwrap();
            for (a, b) in p.iter().zip(&line) {
                assert!(close(*a, *b, 1e-12), "{s:?}: {a:?} vs {b:?}");
            }
        }
        // Unevenly sampled, points slide along the line but stay on it.
        let mut p = vec![[0.0, 0.0], [0.1, 0.2], [1.0, 2.0], [1.2, 2.4], [3.0, 6.0]];
        smooth(
            &mut p,
            false,
            &Smoothing {
                lambda: 0.5,
                iterations: 10,
                window: 2,
                mu: None,
            },
        )
        .unwrap();
        assert!(p.iter().all(|q| (q[1] - 2.0 * q[0]).abs() < 1e-12));
        assert_eq!((p[0], p[4]), ([0.0, 0.0], [3.0, 6.0]));
    }

    #[test]
    fn plain_smoothing_shrinks_a_circle_and_taubin_does_not() {
        let plain = Smoothing {
            lambda: 0.5,
            iterations: 50,
            window: 1,
            mu: None,
        };
        let mut p = circle(64, 1.0);
        smooth(&mut p, true, &plain).unwrap();
        let r = mean_radius(&p);
        assert!(r < 0.95, "{r}");
        assert!((r - 0.886).abs() < 1e-3, "{r}");

        let mut p = circle(64, 1.0);
        smooth(&mut p, true, &Smoothing::taubin(50)).unwrap();
        let r = mean_radius(&p);
        assert!((r - 1.0).abs() < 0.02, "{r}");
        assert!((r - 1.007).abs() < 1e-3, "{r}");
    }

    #[test]
    fn smoothing_lowers_the_curvature_variance_of_a_noisy_circle() {
        // Deterministic radial noise of amplitude 3%.
        let noisy: Vec<[f64; 2]> = circle(64, 1.0)
            .into_iter()
            .enumerate()
            .map(|(i, p)| {
                let r = 1.0 + 0.03 * (12.9898 * i as f64).sin().mul_add(43758.5453, 0.0).fract();
                [p[0] * r, p[1] * r]
            })
            .collect();
        let before = curvature_variance(&noisy);
        for s in [Smoothing::LIGHT, Smoothing::taubin(10)] {
            let mut p = noisy.clone();
            smooth(&mut p, true, &s).unwrap();
            let after = curvature_variance(&p);
            assert!(after < 0.2 * before, "{s:?}: {before} -> {after}");
        }
    }

    #[test]
    fn light_smoothing_keeps_a_resampled_circle_and_cancels_zigzag() {
        let c = Stroke {
            points: circle(360, 1.0),
            closed: true,
        };
        let h = default_spacing(std::slice::from_ref(&c)).unwrap();
        let p = ProcessedStroke::new(&c, h, &Smoothing::LIGHT).unwrap();
        let r = mean_radius(p.points());
        assert!(1.0 - r < 1e-3, "{r}");
        // Alternating ±e offsets are the highest frequency: one λ = 0.5 step
        // removes them exactly from every interior sample.
        let zig: Vec<[f64; 2]> = (0..30)
            .map(|i| [i as f64, if i % 2 == 0 { 0.01 } else { -0.01 }])
            .collect();
        let mut z = zig.clone();
        let once = Smoothing {
            iterations: 1,
            ..Smoothing::LIGHT
        };
        smooth(&mut z, false, &once).unwrap();
        assert!(z[1..29].iter().all(|q| q[1].abs() < 1e-17));
        assert!(z.iter().zip(&zig).all(|(a, b)| (a[0] - b[0]).abs() < 1e-12));
    }

    #[test]
    fn normals_point_out_of_a_ccw_contour_and_into_a_cw_one() {
        let ccw = circle(50, 2.0);
        let n = normals(&tangents(&ccw, true));
        for (p, q) in ccw.iter().zip(&n) {
            assert!((p[0] * q[0] + p[1] * q[1]) / 2.0 > 0.999);
            assert!((q[0].hypot(q[1]) - 1.0).abs() < 1e-15);
        }
        assert!(signed_area(&ccw) > 0.0);
        let cw: Vec<[f64; 2]> = ccw.iter().rev().cloned().collect();
        let n = normals(&tangents(&cw, true));
        for (p, q) in cw.iter().zip(&n) {
            assert!((p[0] * q[0] + p[1] * q[1]) / 2.0 < -0.999);
        }
        assert!(signed_area(&cw) < 0.0);

        let s = open(&[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]);
        let p = ProcessedStroke::new(&s, 0.5, &Smoothing::LIGHT).unwrap();
        assert!(p.normals().iter().all(|q| close(*q, [0.0, -1.0], 1e-15)));
        assert!(p.tangents().iter().all(|q| close(*q, [1.0, 0.0], 1e-15)));
    }

    #[test]
    fn tangents_survive_strokes_that_turn_back() {
        // Out and back: the central difference at the turning sample vanishes.
        let p = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.0], [0.0, 0.0]];
        let t = tangents(&p, false);
        assert!(t.iter().all(|q| (q[0].hypot(q[1]) - 1.0).abs() < 1e-15));
        assert_eq!(t[2], [-1.0, 0.0]);
        // Two samples closed, and all-equal samples: still unit, no NaN.
        let t = tangents(&[[0.0, 0.0], [1e-310, 0.0]], true);
        assert_eq!(t, vec![[1.0, 0.0], [-1.0, 0.0]]);
        assert_eq!(tangents(&[[2.0, 2.0]; 3], false), vec![[1.0, 0.0]; 3]);
    }

    #[test]
    fn snap_finds_vertices_endpoints_and_perpendicular_feet() {
        let s = open(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);
        let p = ProcessedStroke::new(&s, 1.0, &Smoothing::NONE).unwrap();
        assert_eq!(p.points(), &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);

        let on = p.snap([1.0, 0.0]).unwrap();
        assert_eq!((on.point, on.distance), ([1.0, 0.0], 0.0));
        assert_eq!((on.segment, on.t), (0, 1.0));
        // The normal at the corner is the samples' own (the mean direction).
        assert!(close(on.normal, p.normals()[1], 1e-15));

        let beyond = p.snap([-2.0, -0.5]).unwrap();
        assert_eq!(
            (beyond.point, beyond.segment, beyond.t),
            ([0.0, 0.0], 0, 0.0)
        );
        assert!(close(beyond.normal, p.normals()[0], 1e-15));

        let foot = p.snap([0.5, 0.3]).unwrap();
        assert!(close(foot.point, [0.5, 0.0], 1e-15));
        assert!((foot.t - 0.5).abs() < 1e-15 && (foot.distance - 0.3).abs() < 1e-15);
        // Interpolated between (0, −1) and the corner's normal, normalised.
        let [na, nb] = [p.normals()[0], p.normals()[1]];
        let m = lerp(na, nb, 0.5);
        let r = m[0].hypot(m[1]);
        assert!(close(foot.normal, [m[0] / r, m[1] / r], 1e-15));

        let end = p.snap([2.0, 2.0]).unwrap();
        assert_eq!((end.point, end.segment, end.t), ([1.0, 1.0], 1, 1.0));
        assert!(close(end.normal, [1.0, 0.0], 1e-15));

        // A closed stroke snaps onto its closing segment too.
        let sq = Stroke {
            points: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            closed: true,
        };
        let p = ProcessedStroke::new(&sq, 1.0, &Smoothing::NONE).unwrap();
        let left = p.snap([-0.5, 0.5]).unwrap();
        assert_eq!((left.segment, left.t), (3, 0.5));
        assert!(close(left.point, [0.0, 0.5], 1e-15));
        assert!(close(left.normal, [-1.0, 0.0], 1e-15));
    }

    #[test]
    fn degenerate_input_is_a_typed_error() {
        let e = |pts: &[[f64; 2]]| ProcessedStroke::new(&open(pts), 0.1, &Smoothing::LIGHT);
        assert_eq!(e(&[]), Err(StrokeError::TooFewPoints { count: 0 }));
        assert_eq!(
            e(&[[1.0, 2.0]]),
            Err(StrokeError::TooFewPoints { count: 1 })
        );
        assert_eq!(e(&[[1.0, 2.0]; 4]), Err(StrokeError::ZeroLength));
        let nan = e(&[[0.0, 0.0], [1.0, 0.0], [f64::NAN, 1.0]]);
        assert_eq!(nan, Err(StrokeError::NonFinite { index: 2 }));
        assert_eq!(nan.unwrap_err().point(), Some(2));
        assert_eq!(
            e(&[[0.0, f64::INFINITY], [1.0, 0.0]]),
            Err(StrokeError::NonFinite { index: 0 })
        );
        assert_eq!(
            e(&[[0.0, 0.0], [1e13, 0.0]]),
            Err(StrokeError::OutOfRange { index: 1 })
        );
        let s = open(&[[0.0, 0.0], [1.0, 0.0]]);
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(s.resample(h), Err(StrokeError::BadSpacing));
        }
        let p = ProcessedStroke::new(&s, 0.1, &Smoothing::LIGHT).unwrap();
        assert_eq!(p.snap([f64::NAN, 0.0]), Err(StrokeError::NonFiniteClick));
        // The extreme but valid coordinates give finite samples.
        let big = open(&[[-1e12, -1e12], [1e12, 1e12]]);
        let p = ProcessedStroke::new(&big, 1e9, &Smoothing::LIGHT).unwrap();
        assert!(p
            .points()
            .iter()
            .chain(p.normals())
            .flatten()
            .all(|c| c.is_finite()));
    }

    #[test]
    fn bad_smoothing_parameters_are_refused() {
        let field = |s: Smoothing| match s.validate() {
            Err(StrokeError::BadSmoothing { field, .. }) => field,
            other => panic!("{s:?}: {other:?}"),
        };
        let l = Smoothing::LIGHT;
        assert_eq!(field(Smoothing { lambda: 0.0, ..l }), "lambda");
        assert_eq!(field(Smoothing { lambda: 1.5, ..l }), "lambda");
        assert_eq!(
            field(Smoothing {
                lambda: f64::NAN,
                ..l
            }),
            "lambda"
        );
        assert_eq!(
            field(Smoothing {
                iterations: 1001,
                ..l
            }),
            "iterations"
        );
        assert_eq!(field(Smoothing { window: 0, ..l }), "window");
        assert_eq!(field(Smoothing { window: 17, ..l }), "window");
        // μ must undo λ: −1 ≤ μ < −λ, no growing sawtooth, a flat pass band.
        assert_eq!(
            field(Smoothing {
                mu: Some(-0.4),
                ..l
            }),
            "mu"
        );
        assert_eq!(
            field(Smoothing {
                mu: Some(-1.5),
                ..l
            }),
            "mu"
        );
        assert_eq!(
            field(Smoothing {
                lambda: 1.0,
                mu: Some(-1.0),
                ..l
            }),
            "mu"
        );
        assert_eq!(
            field(Smoothing {
                lambda: 0.1,
                mu: Some(-1.0),
                ..l
            }),
            "mu"
        );
        assert_eq!(
            field(Smoothing {
                lambda: 0.5,
                mu: Some(-1.0),
                ..l
            }),
            "mu"
        );
        assert!(Smoothing::taubin(10).validate().is_ok());
        // Taubin's own example (pass band 0.1) is accepted.
        let t = Smoothing {
            lambda: 0.6307,
            mu: Some(-0.6732),
            ..l
        };
        assert!(t.validate().is_ok());
    }

    #[test]
    fn smoothing_that_collapses_a_stroke_is_an_error() {
        // Three samples of a closed stroke with λ = 1 halve towards their
        // centroid every iteration.
        let tri = Stroke {
            points: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            closed: true,
        };
        let s = Smoothing {
            lambda: 1.0,
            iterations: 60,
            window: 1,
            mu: None,
        };
        assert_eq!(
            ProcessedStroke::new(&tri, 10.0, &s),
            Err(StrokeError::Collapsed)
        );
        let s = Smoothing { iterations: 3, ..s };
        let p = ProcessedStroke::new(&tri, 10.0, &s).unwrap();
        let samples = tri.resample(10.0).unwrap();
        assert_eq!(samples.len(), 3);
        assert!((p.length() - polyline_length(&samples, true) / 8.0).abs() < 1e-12);
    }
}
