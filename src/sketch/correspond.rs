//! Automatic stroke-to-contour correspondences (docs/algorithms.md §11.2):
//! each stroke is matched to the template's contour vertices by a hidden
//! Markov model solved with Viterbi, after Kraevoy, Sheffer and van de Panne,
//! "Modeling from Contour Drawings" (SBIM 2009), which poses contour-point to
//! vertex correspondence as an HMM. The emission and transition terms below
//! are the reconstruction of docs/algorithms.md §11.2.
//!
//! Observations are the resampled stroke samples `s_1..s_T` with unit outward
//! normals `n_t`. Hidden states are, per sample, the K contour points nearest
//! to it within the radius r, plus a **null** state (no match):
//!
//! - emission `e_t(k) = |π_k − s_t|² / (2σ²) + κ (1 − m_k · n_t)`,
//!   `e_t(null) = τ_out`;
//! - transition `a(k → k')`: 0 for staying or advancing up to
//!   [`FREE_STEPS`] points along the same chain in its direction; a longer
//!   advance costs `ρ · arc / σ` for the contour arc length jumped; a step
//!   backwards costs `τ_rev` more; another chain costs `τ_null + ρ · |π_k − π_k'| / σ`;
//!   `τ_null` into or out of null, 0 from null to null;
//! - `D_t(k') = e_t(k') + min_k [D_{t−1}(k) + a(k → k')]`, backtracked.
//!
//! The null state remembers the last contour point `k` (and its sample `t₀`)
//! on its best path, and leaving it for `k'` at sample `t` costs
//! `τ_null + a(k → k')` with the free advance widened to
//! `FREE_STEPS · (t − t₀)`. Without that memory a path could step backwards
//! for `2τ_null + τ_out` through a single null sample, and a gap in the
//! stroke would let the match resume anywhere. This is the usual Viterbi
//! approximation of a state with memory: the memory is that of the best
//! path into null, so the cost stays O(T·K²).
//!
//! Chains of a [`Contour`] run with their outward normals on their right
//! (counter-clockwise around the shape), as strokes drawn with the
//! counter-clockwise convention do (docs/algorithms.md §7.5), so "the
//! stroke's direction" is increasing order along a chain.
//!
//! The cost is O(T·K²) plus the candidate search through a uniform grid over
//! the contour points. A [`Matcher`] is cheap to build, so a
//! correspond-and-deform loop makes one per round from the new contour and
//! [`CorrespondParams::shrunk`] parameters.

use thiserror::Error;

use crate::sketch::contour::Contour;
use crate::sketch::grid::{Box2, Grid};

/// Advances along a chain (in points per sample) that cost nothing.
pub const FREE_STEPS: u32 = 2;

/// Matching parameters. Lengths are in sketch units; costs are dimensionless.
/// [`CorrespondParams::for_sketch_size`] gives the documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrespondParams {
    /// σ, the position scale of the emission. Default: 0.02 × the sketch size.
    pub sigma: f64,
    /// r, the candidate radius. Default: 4σ (where the position cost alone
    /// reaches the default τ_out, so farther points would lose to null anyway).
    pub radius: f64,
    /// K, the candidates per sample (nearest first). Default: 16.
    pub candidates: usize,
    /// κ, the weight of normal disagreement `1 − m·n` (0 to 2). Default: 4,
    /// so a normal at right angles costs half of τ_out and an opposite one
    /// (a stroke drawn the other way) all of it: such samples go to null.
    pub kappa: f64,
    /// τ_out, the emission cost of the null state. Default: 8.
    pub tau_out: f64,
    /// τ_null, the cost of entering or leaving null. Default: 3.
    pub tau_null: f64,
    /// τ_rev, the extra cost of a step backwards along a chain (only with
    /// `direction_check`). Default: 30.
    pub tau_reverse: f64,
    /// ρ, the cost per σ of contour arc length jumped beyond [`FREE_STEPS`],
    /// and per σ of 2D distance when changing chains. Default: 1.
    pub jump: f64,
    /// Trust the drawing direction (default `true`): a backwards step costs
    /// τ_rev and normals must agree in sign. With `false`, a stroke may run
    /// either way along a chain and the normal term uses `|m·n|`.
    pub direction_check: bool,
}

impl CorrespondParams {
    /// Defaults for a sketch of the given size (e.g. the diagonal of the
    /// strokes' bounding box, in sketch units).
    pub fn for_sketch_size(size: f64) -> Self {
        let sigma = 0.02 * size;
        CorrespondParams {
            sigma,
            radius: 4.0 * sigma,
            candidates: 16,
            kappa: 4.0,
            tau_out: 8.0,
            tau_null: 3.0,
            tau_reverse: 30.0,
            jump: 1.0,
            direction_check: true,
        }
    }

    /// The same parameters with σ and r scaled by `factor` (a later round of
    /// a correspond-and-deform loop, e.g. `factor = 0.7`).
    pub fn shrunk(self, factor: f64) -> Self {
        CorrespondParams {
            sigma: self.sigma * factor,
            radius: self.radius * factor,
            ..self
        }
    }

    /// The same parameters with σ raised to at least `sigma` and the radius
    /// scaled with it (a coarser first round of a correspond-and-deform loop
    /// when the template starts far from the strokes). A `sigma` that is not
    /// finite (or parameters with σ = 0) change nothing.
    pub fn widened(self, sigma: f64) -> Self {
        if sigma.is_finite() && sigma > self.sigma && self.sigma > 0.0 {
            self.shrunk(sigma / self.sigma)
        } else {
            self
        }
    }

    fn check(&self) -> Result<(), CorrespondError> {
        let positive = [("sigma", self.sigma), ("radius", self.radius)];
        let non_negative = [
            ("kappa", self.kappa),
            ("tau_out", self.tau_out),
            ("tau_null", self.tau_null),
            ("tau_reverse", self.tau_reverse),
            ("jump", self.jump),
        ];
        for (name, v) in positive {
            // Squared, as the emission and the candidate test use them.
            let v2 = 2.0 * v * v;
            if !(v2.is_finite() && v2 > 0.0) {
                return Err(CorrespondError::InvalidParameter { name });
            }
        }
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CorrespondError::InvalidParameter { name });
            }
        }
        if self.candidates == 0 {
            return Err(CorrespondError::InvalidParameter { name: "candidates" });
        }
        Ok(())
    }
}

/// Why a stroke could not be matched.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum CorrespondError {
    #[error("parameter {name} is out of range")]
    InvalidParameter { name: &'static str },
    #[error("contour point {index} has a non-finite value or an inconsistent chain")]
    InvalidContour { index: usize },
    #[error("stroke {stroke} has no samples")]
    EmptyStroke { stroke: usize },
    #[error("stroke {stroke} has {samples} samples but {normals} normals")]
    NormalCount {
        stroke: usize,
        samples: usize,
        normals: usize,
    },
    #[error("stroke {stroke}, sample {index}: non-finite position or normal")]
    NonFinite { stroke: usize, index: usize },
}

/// One resampled stroke: #T by 2 sample positions and #T by 2 outward normals.
#[derive(Debug, Clone, Copy)]
pub struct StrokeSamples<'a> {
    pub points: &'a [[f64; 2]],
    pub normals: &'a [[f64; 2]],
}

/// The Viterbi path of one stroke.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Per sample (#T): the matched index into [`Contour::points`], or `None`
    /// for the null state.
    pub states: Vec<Option<usize>>,
    /// Per sample (#T): the emission cost of its state.
    pub emissions: Vec<f64>,
    /// Total cost of the path (emissions plus transitions).
    pub cost: f64,
}

/// A matched pair: a stroke sample and the contour vertex it lands on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// Index of the stroke in the input.
    pub stroke: usize,
    /// Index of the sample in its stroke.
    pub sample: usize,
    /// The sample's 2D position (the constraint's target).
    pub point: [f64; 2],
    /// Mesh vertex.
    pub vertex: u32,
    /// Index into [`Contour::points`].
    pub contour_point: usize,
    /// Emission cost of the match (lower is better).
    pub cost: f64,
}

/// HMM matching of strokes against one [`Contour`] with fixed parameters.
#[derive(Debug, Clone)]
pub struct Matcher<'a> {
    contour: &'a Contour,
    params: CorrespondParams,
    grid: Grid,
}

/// One Viterbi state: a contour point or null (`None`).
#[derive(Debug, Clone, Copy)]
struct State {
    point: Option<usize>,
    emission: f64,
}

/// The last contour point and its sample on the best path into null.
type Memory = Option<(usize, usize)>;

impl<'a> Matcher<'a> {
    /// A matcher for `contour` (e.g. the outline of the deformed template
    /// under the sketch's view). Errors: parameters out of range, or a contour
    /// whose points are not finite or disagree with its chains.
    pub fn new(contour: &'a Contour, params: CorrespondParams) -> Result<Self, CorrespondError> {
        params.check()?;
        for (i, p) in contour.points.iter().enumerate() {
            let chain = contour.chains.get(p.chain as usize);
            let consistent = chain.is_some_and(|c| {
                (p.order as usize) < c.len
                    && c.start + p.order as usize == i
                    && c.length.is_finite()
            });
            let finite =
                p.position.iter().chain(&p.normal).all(|c| c.is_finite()) && p.arc.is_finite();
            if !(consistent && finite) {
                return Err(CorrespondError::InvalidContour { index: i });
            }
        }
        let boxes: Vec<Box2> = contour
            .points
            .iter()
            .map(|p| [p.position[0], p.position[1], p.position[0], p.position[1]])
            .collect();
        let grid = Grid::new(&boxes, params.radius);
        Ok(Matcher {
            contour,
            params,
            grid,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &CorrespondParams {
        &self.params
    }

    /// Viterbi path of one stroke (#T ≥ 1 samples, #T normals; zero normals
    /// are allowed and carry no direction). `stroke` only labels errors.
    pub fn path(&self, stroke: usize, s: StrokeSamples<'_>) -> Result<Path, CorrespondError> {
        let t_count = s.points.len();
        if t_count == 0 {
            return Err(CorrespondError::EmptyStroke { stroke });
        }
        if s.normals.len() != t_count {
            return Err(CorrespondError::NormalCount {
                stroke,
                samples: t_count,
                normals: s.normals.len(),
            });
        }
        if let Some(index) = (0..t_count).find(|&t| {
            !s.points[t]
                .iter()
                .chain(&s.normals[t])
                .all(|c| c.is_finite())
        }) {
            return Err(CorrespondError::NonFinite { stroke, index });
        }

        let states: Vec<Vec<State>> = (0..t_count)
            .map(|t| self.states(s.points[t], s.normals[t]))
            .collect();
        // Viterbi: d[j] is the best cost of a path ending in state j at t;
        // the null state is the last one, with `memory`.
        let mut d: Vec<f64> = states[0].iter().map(|st| st.emission).collect();
        let mut memory: Memory = None;
        let mut back: Vec<Vec<u32>> = Vec::with_capacity(t_count);
        back.push(Vec::new());
        for t in 1..t_count {
            let (prev, cur) = (&states[t - 1], &states[t]);
            let mut next = Vec::with_capacity(cur.len());
            let mut from = Vec::with_capacity(cur.len());
            let mut next_memory = memory;
            for st in cur {
                let (mut best, mut arg) = (f64::INFINITY, 0u32);
                for (i, ps) in prev.iter().enumerate() {
                    let a = match (ps.point, st.point) {
                        (Some(k), Some(k2)) => self.transition(k, k2, 1),
                        (Some(_), None) => self.params.tau_null,
                        (None, None) => 0.0,
                        (None, Some(k2)) => {
                            self.params.tau_null
                                + memory.map_or(0.0, |(k, t0)| self.transition(k, k2, t - t0))
                        }
                    };
                    let c = d[i] + a;
                    if c < best {
                        best = c;
                        arg = i as u32;
                    }
                }
                if st.point.is_none() {
                    next_memory = match prev[arg as usize].point {
                        Some(k) => Some((k, t - 1)),
                        None => memory,
                    };
                }
                next.push(best + st.emission);
                from.push(arg);
            }
            d = next;
            memory = next_memory;
            back.push(from);
        }
        let (mut j, cost) =
            d.iter().enumerate().fold(
                (0, f64::INFINITY),
                |(bj, bc), (j, &c)| if c < bc { (j, c) } else { (bj, bc) },
            );
        let mut path = Path {
            states: vec![None; t_count],
            emissions: vec![0.0; t_count],
            cost,
        };
        for t in (0..t_count).rev() {
            let st = states[t][j];
            path.states[t] = st.point;
            path.emissions[t] = st.emission;
            if t > 0 {
                j = back[t][j] as usize;
            }
        }
        Ok(path)
    }

    /// Matched pairs of several strokes: every sample on a contour vertex
    /// gives a pair; where several samples (of any strokes) land on one mesh
    /// vertex, only the lowest-cost one is kept. Sorted by stroke, then sample.
    pub fn pairs(&self, strokes: &[StrokeSamples<'_>]) -> Result<Vec<Pair>, CorrespondError> {
        let mut all = Vec::new();
        for (k, s) in strokes.iter().enumerate() {
            let path = self.path(k, *s)?;
            for (t, st) in path.states.iter().enumerate() {
                if let Some(i) = *st {
                    all.push(Pair {
                        stroke: k,
                        sample: t,
                        point: s.points[t],
                        vertex: self.contour.points[i].vertex,
                        contour_point: i,
                        cost: path.emissions[t],
                    });
                }
            }
        }
        all.sort_by(|a, b| {
            (a.vertex.cmp(&b.vertex))
                .then(a.cost.total_cmp(&b.cost))
                .then((a.stroke, a.sample).cmp(&(b.stroke, b.sample)))
        });
        all.dedup_by_key(|p| p.vertex);
        all.sort_by_key(|p| (p.stroke, p.sample));
        Ok(all)
    }

    /// The states of a sample at `s` with normal `n`: up to K candidates
    /// within r (nearest first), then null.
    fn states(&self, s: [f64; 2], n: [f64; 2]) -> Vec<State> {
        let p = &self.params;
        let nl = n[0].hypot(n[1]);
        let n = if nl > 0.0 {
            [n[0] / nl, n[1] / nl]
        } else {
            [0.0; 2]
        };
        let r2 = p.radius * p.radius;
        let mut near: Vec<(f64, usize)> = Vec::new();
        self.grid.for_each_near(s, p.radius, |k| {
            let q = self.contour.points[k as usize].position;
            let d2 = (q[0] - s[0]).powi(2) + (q[1] - s[1]).powi(2);
            if d2 <= r2 {
                near.push((d2, k as usize));
            }
        });
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.truncate(p.candidates);
        let mut out: Vec<State> = near
            .into_iter()
            .map(|(d2, k)| {
                let m = self.contour.points[k].normal;
                let c = m[0] * n[0] + m[1] * n[1];
                let agree = if p.direction_check { c } else { c.abs() };
                State {
                    point: Some(k),
                    emission: d2 / (2.0 * p.sigma * p.sigma) + p.kappa * (1.0 - agree),
                }
            })
            .collect();
        out.push(State {
            point: None,
            emission: p.tau_out,
        });
        out
    }

    /// Transition cost `a(i → j)` between contour points `elapsed` samples
    /// apart (1 for consecutive samples): up to `FREE_STEPS · elapsed` points
    /// forwards are free.
    fn transition(&self, i: usize, j: usize, elapsed: usize) -> f64 {
        let p = &self.params;
        let free = (FREE_STEPS as usize).saturating_mul(elapsed);
        let (a, b) = (&self.contour.points[i], &self.contour.points[j]);
        if a.chain != b.chain {
            let d = (a.position[0] - b.position[0]).hypot(a.position[1] - b.position[1]);
            return p.tau_null + p.jump * d / p.sigma;
        }
        let ch = &self.contour.chains[a.chain as usize];
        let (ao, bo, n) = (a.order, b.order, ch.len as u32);
        // (steps, arc length) forwards and backwards; a closed chain wraps.
        let forward = if bo >= ao {
            Some((bo - ao, b.arc - a.arc))
        } else if ch.closed {
            Some((bo + n - ao, ch.length - a.arc + b.arc))
        } else {
            None
        };
        let backward = if bo <= ao {
            Some((ao - bo, a.arc - b.arc))
        } else if ch.closed {
            Some((ao + n - bo, ch.length - b.arc + a.arc))
        } else {
            None
        };
        let advance = |(steps, arc): (u32, f64)| {
            if steps as usize <= free {
                0.0
            } else {
                p.jump * arc.max(0.0) / p.sigma
            }
        };
        let f = forward.map_or(f64::INFINITY, advance);
        let r = backward.map_or(f64::INFINITY, |(steps, arc)| {
            if steps == 0 {
                0.0
            } else if p.direction_check {
                p.tau_reverse + p.jump * arc.max(0.0) / p.sigma
            } else {
                advance((steps, arc))
            }
        });
        f.min(r)
    }
}

/// [`Matcher::pairs`] in one call: match `strokes` against `contour`.
pub fn correspond(
    strokes: &[StrokeSamples<'_>],
    contour: &Contour,
    params: CorrespondParams,
) -> Result<Vec<Pair>, CorrespondError> {
    Matcher::new(contour, params)?.pairs(strokes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::templates::builtin;
    use crate::sketch::contour::{ContourExtractor, ContourPoint};
    use crate::sketch::view::{Frame, Plane, View};

    /// xorshift64* with Box–Muller: a fixed sequence, so failures reproduce.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
            ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    fn outline(id: &str, view: View) -> Contour {
        let mesh = builtin(id).unwrap();
        let frame = Frame::new(&view).unwrap();
        ContourExtractor::new(&mesh)
            .extract(&mesh.positions, &frame)
            .unwrap()
            .outline
    }

    fn oblique() -> View {
        View::Orthographic {
            eye: [2.0, -1.3, 0.7],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 0.0, 1.0],
        }
    }

    /// Outward normals of a stroke drawn counter-clockwise (docs/algorithms.md
    /// §7.4–7.5): tangent by differences over `w` samples each side (one-sided
    /// at open ends), rotated by −90°.
    fn stroke_normals(p: &[[f64; 2]], closed: bool, w: usize) -> Vec<[f64; 2]> {
        let n = p.len();
        (0..n)
            .map(|i| {
                let (a, b) = if closed {
                    (p[(i + n - w % n) % n], p[(i + w) % n])
                } else {
                    (p[i.saturating_sub(w)], p[(i + w).min(n - 1)])
                };
                let t = [b[0] - a[0], b[1] - a[1]];
                let l = t[0].hypot(t[1]);
                [t[1] / l, -t[0] / l]
            })
            .collect()
    }

    fn size(p: &[[f64; 2]]) -> f64 {
        let b = crate::sketch::grid::box_of(p);
        (b[2] - b[0]).hypot(b[3] - b[1])
    }

    /// The points of chain `c` in order from `first`, `count` of them (wrapping).
    fn run(contour: &Contour, c: usize, first: usize, count: usize) -> Vec<usize> {
        let ch = contour.chains[c];
        (0..count)
            .map(|k| ch.start + (first + k) % ch.len)
            .collect()
    }

    fn positions(contour: &Contour, ids: &[usize]) -> Vec<[f64; 2]> {
        ids.iter().map(|&i| contour.points[i].position).collect()
    }

    /// Whether the matched orders advance (`dir = 1`) or retreat (`dir = -1`)
    /// monotonically along one closed chain of length `n`, by less than half
    /// a turn per step.
    fn monotone(contour: &Contour, states: &[Option<usize>], dir: i64) -> bool {
        let orders: Vec<&ContourPoint> = states
            .iter()
            .flatten()
            .map(|&i| &contour.points[i])
            .collect();
        orders.windows(2).all(|w| {
            let n = contour.chains[w[0].chain as usize].len as i64;
            let step = (dir * (w[1].order as i64 - w[0].order as i64)).rem_euclid(n);
            w[0].chain == w[1].chain && step < n / 2
        })
    }

    #[test]
    fn exact_stroke_matches_every_generating_vertex() {
        for (id, view) in [
            ("sphere", oblique()),
            ("torus", View::Plane(Plane::Xz)),
            ("bar", View::Plane(Plane::Xy)),
        ] {
            let o = outline(id, view);
            for c in 0..o.chains.len() {
                let n = o.chains[c].len;
                // The whole closed chain from an arbitrary start, and an open part.
                for (first, count, closed) in [(17 % n, n, true), (5, n / 2, false)] {
                    let truth = run(&o, c, first, count);
                    let pts = positions(&o, &truth);
                    let normals = stroke_normals(&pts, closed, 1);
                    let stroke = StrokeSamples {
                        points: &pts,
                        normals: &normals,
                    };
                    let params = CorrespondParams::for_sketch_size(size(&positions(
                        &o,
                        &run(&o, 0, 0, o.chains[0].len),
                    )));
                    let m = Matcher::new(&o, params).unwrap();
                    let path = m.path(0, stroke).unwrap();
                    let want: Vec<Option<usize>> = truth.iter().map(|&i| Some(i)).collect();
                    assert_eq!(path.states, want, "{id} chain {c} from {first}");
                    assert!(monotone(&o, &path.states, 1));
                    let pairs = m.pairs(&[stroke]).unwrap();
                    assert_eq!(pairs.len(), count);
                    for (t, p) in pairs.iter().enumerate() {
                        assert_eq!((p.sample, p.contour_point, p.point), (t, truth[t], pts[t]));
                        assert_eq!(p.vertex, o.points[truth[t]].vertex);
                    }
                }
            }
        }
    }

    #[test]
    fn noisy_denser_stroke_stays_within_one_vertex() {
        for (id, view) in [("sphere", oblique()), ("bar", View::Plane(Plane::Xy))] {
            let o = outline(id, view);
            let all = run(&o, 0, 0, o.chains[0].len);
            let n = all.len();
            let h = o.chains[0].length / n as f64;
            for seed in 1..=5u64 {
                let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15));
                // Samples at every vertex and every midpoint (2x density),
                // truth orders k and k + 1/2, plus N(0, (0.5 h)^2) noise.
                let mut pts = Vec::new();
                let mut truth = Vec::new();
                for k in 0..n {
                    let (a, b) = (
                        o.points[all[k]].position,
                        o.points[all[(k + 1) % n]].position,
                    );
                    for (f, s) in [(0.0, 0.0), (0.5, 0.5)] {
                        pts.push([
                            a[0] + f * (b[0] - a[0]) + 0.5 * h * rng.gauss(),
                            a[1] + f * (b[1] - a[1]) + 0.5 * h * rng.gauss(),
                        ]);
                        truth.push(k as f64 + s);
                    }
                }
                let normals = stroke_normals(&pts, true, 3);
                let params = CorrespondParams::for_sketch_size(size(&pts));
                let path = Matcher::new(&o, params)
                    .unwrap()
                    .path(
                        0,
                        StrokeSamples {
                            points: &pts,
                            normals: &normals,
                        },
                    )
                    .unwrap();
                let good = path
                    .states
                    .iter()
                    .zip(&truth)
                    .filter(|(s, &want)| {
                        s.is_some_and(|i| {
                            let d = (o.points[i].order as f64 - want).rem_euclid(n as f64);
                            d.min(n as f64 - d) <= 1.0
                        })
                    })
                    .count();
                let frac = good as f64 / pts.len() as f64;
                assert!(frac >= 0.95, "{id} seed {seed}: {frac}");
                assert!(monotone(&o, &path.states, 1), "{id} seed {seed}");
            }
        }
    }

    #[test]
    fn samples_far_from_the_contour_go_to_null() {
        let o = outline("sphere", oblique());
        let truth = run(&o, 0, 0, 60);
        let mut pts = positions(&o, &truth);
        let params = CorrespondParams::for_sketch_size(size(&pts));
        // Five samples pushed 3r outward in the middle, two far away at the end.
        let mut outliers = Vec::new();
        for t in 28..33 {
            let (p, m) = (pts[t], o.points[truth[t]].normal);
            pts[t] = [
                p[0] + 3.0 * params.radius * m[0],
                p[1] + 3.0 * params.radius * m[1],
            ];
            outliers.push(t);
        }
        let mut normals = stroke_normals(&pts, false, 1);
        for (t, &i) in truth.iter().enumerate() {
            // Keep the true normals at and around the outliers.
            if (26..35).contains(&t) {
                normals[t] = o.points[i].normal;
            }
        }
        pts.extend([[5.0, 5.0], [5.1, 5.0]]);
        normals.extend([[1.0, 0.0], [0.0, 1.0]]);
        let path = Matcher::new(&o, params)
            .unwrap()
            .path(
                0,
                StrokeSamples {
                    points: &pts,
                    normals: &normals,
                },
            )
            .unwrap();
        for t in 0..pts.len() {
            if outliers.contains(&t) || t >= truth.len() {
                assert_eq!(path.states[t], None, "sample {t}");
            } else {
                assert_eq!(path.states[t], Some(truth[t]), "sample {t}");
            }
        }
    }

    #[test]
    fn reversed_stroke_matches_reversed_only_without_the_direction_check() {
        let o = outline("sphere", oblique());
        let mut truth = run(&o, 0, 10, 50);
        truth.reverse();
        let pts = positions(&o, &truth);
        // Drawn clockwise, so the stroke's normals point inward.
        let normals = stroke_normals(&pts, false, 1);
        let stroke = StrokeSamples {
            points: &pts,
            normals: &normals,
        };
        let params = CorrespondParams::for_sketch_size(size(&pts));

        // With the check, an opposite normal alone costs κ·2 = τ_out, and
        // stepping backwards costs τ_rev: every sample is left unmatched.
        assert_eq!(params.kappa * 2.0, params.tau_out);
        let path = Matcher::new(&o, params).unwrap().path(0, stroke).unwrap();
        assert!(path.states.iter().all(Option::is_none), "{:?}", path.states);
        assert_eq!(path.cost, params.tau_out * pts.len() as f64);

        let free = CorrespondParams {
            direction_check: false,
            ..params
        };
        let path = Matcher::new(&o, free).unwrap().path(0, stroke).unwrap();
        let want: Vec<Option<usize>> = truth.iter().map(|&i| Some(i)).collect();
        assert_eq!(path.states, want);
        assert!(monotone(&o, &path.states, -1));
    }

    #[test]
    fn one_pair_per_vertex_with_the_lowest_cost() {
        let o = outline("sphere", oblique());
        let ids = run(&o, 0, 0, 40);
        // Four samples per edge, slightly off the contour.
        let mut pts = Vec::new();
        for w in ids.windows(2) {
            let (a, b) = (o.points[w[0]].position, o.points[w[1]].position);
            for f in [0.0, 0.25, 0.5, 0.75] {
                pts.push([a[0] + f * (b[0] - a[0]) + 0.001, a[1] + f * (b[1] - a[1])]);
            }
        }
        let normals = stroke_normals(&pts, false, 2);
        let stroke = StrokeSamples {
            points: &pts,
            normals: &normals,
        };
        let m = Matcher::new(&o, CorrespondParams::for_sketch_size(size(&pts))).unwrap();
        let path = m.path(0, stroke).unwrap();
        let pairs = m.pairs(&[stroke]).unwrap();
        let mut vertices: Vec<u32> = pairs.iter().map(|p| p.vertex).collect();
        vertices.sort_unstable();
        vertices.dedup();
        assert_eq!(vertices.len(), pairs.len());
        assert!(pairs.len() >= 35, "{} pairs", pairs.len());
        for p in &pairs {
            let best = (0..pts.len())
                .filter(|&t| path.states[t].is_some_and(|i| o.points[i].vertex == p.vertex))
                .map(|t| path.emissions[t])
                .fold(f64::INFINITY, f64::min);
            assert_eq!(p.cost, best);
            assert_eq!(p.cost, path.emissions[p.sample]);
        }
        // The same stroke twice: the second copy adds nothing, ties go to the first.
        let twice = m.pairs(&[stroke, stroke]).unwrap();
        assert_eq!(twice, pairs);
    }

    #[test]
    fn candidates_are_the_k_nearest_within_the_radius() {
        let o = outline("torus", View::Plane(Plane::Xy));
        let params = CorrespondParams {
            candidates: 5,
            ..CorrespondParams::for_sketch_size(1.0)
        };
        let m = Matcher::new(&o, params).unwrap();
        let mut rng = Rng(7);
        for _ in 0..300 {
            let s = [rng.uniform() * 1.4 - 0.7, rng.uniform() * 0.5 - 0.25];
            let got: Vec<usize> = m
                .states(s, [0.0, 1.0])
                .iter()
                .filter_map(|st| st.point)
                .collect();
            let mut brute: Vec<(f64, usize)> = o
                .points
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (
                        (p.position[0] - s[0]).powi(2) + (p.position[1] - s[1]).powi(2),
                        i,
                    )
                })
                .filter(|&(d2, _)| d2 <= params.radius * params.radius)
                .collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want: Vec<usize> = brute.iter().take(5).map(|&(_, i)| i).collect();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn empty_contour_matches_nothing() {
        let c = Contour::default();
        let pts = [[0.0, 0.0], [1.0, 0.0]];
        let normals = [[0.0, -1.0]; 2];
        let pairs = correspond(
            &[StrokeSamples {
                points: &pts,
                normals: &normals,
            }],
            &c,
            CorrespondParams::for_sketch_size(1.0),
        )
        .unwrap();
        assert!(pairs.is_empty());
    }

    #[test]
    fn bad_input_is_refused() {
        let o = outline("sphere", oblique());
        let good = CorrespondParams::for_sketch_size(1.0);
        for (name, p) in [
            ("sigma", CorrespondParams { sigma: 0.0, ..good }),
            (
                "sigma",
                CorrespondParams {
                    sigma: 1e-300,
                    ..good
                },
            ),
            (
                "radius",
                CorrespondParams {
                    radius: f64::NAN,
                    ..good
                },
            ),
            (
                "candidates",
                CorrespondParams {
                    candidates: 0,
                    ..good
                },
            ),
            (
                "tau_null",
                CorrespondParams {
                    tau_null: -1.0,
                    ..good
                },
            ),
            (
                "jump",
                CorrespondParams {
                    jump: f64::INFINITY,
                    ..good
                },
            ),
        ] {
            assert_eq!(
                Matcher::new(&o, p).unwrap_err(),
                CorrespondError::InvalidParameter { name }
            );
        }
        let m = Matcher::new(&o, good).unwrap();
        let s = |points, normals| StrokeSamples { points, normals };
        assert_eq!(
            m.path(2, s(&[], &[])),
            Err(CorrespondError::EmptyStroke { stroke: 2 })
        );
        assert_eq!(
            m.path(0, s(&[[0.0, 0.0]], &[])),
            Err(CorrespondError::NormalCount {
                stroke: 0,
                samples: 1,
                normals: 0
            })
        );
        assert_eq!(
            m.pairs(&[
                s(&[[0.0, 0.0]], &[[1.0, 0.0]]),
                s(&[[0.0, 0.0], [0.0, f64::NAN]], &[[1.0, 0.0]; 2])
            ]),
            Err(CorrespondError::NonFinite {
                stroke: 1,
                index: 1
            })
        );
        let mut broken = o.clone();
        broken.points[3].chain = 99;
        assert_eq!(
            Matcher::new(&broken, good).unwrap_err(),
            CorrespondError::InvalidContour { index: 3 }
        );
        // Zero normals carry no direction but are not an error.
        let path = m
            .path(0, s(&[o.points[0].position], &[[0.0, 0.0]]))
            .unwrap();
        assert_eq!(path.states, [Some(0)]);
        assert!(path.cost.is_finite());
    }

    #[test]
    fn shrinking_scales_sigma_and_radius_only() {
        let p = CorrespondParams::for_sketch_size(2.0);
        assert_eq!((p.sigma, p.radius), (0.04, 0.16));
        let q = p.shrunk(0.5);
        assert_eq!((q.sigma, q.radius), (0.02, 0.08));
        assert_eq!(
            CorrespondParams {
                sigma: p.sigma,
                radius: p.radius,
                ..q
            },
            p
        );
    }

    #[test]
    fn widening_raises_sigma_and_keeps_the_radius_ratio() {
        let p = CorrespondParams::for_sketch_size(2.0);
        let w = p.widened(0.1);
        assert!((w.sigma - 0.1).abs() < 1e-15 && (w.radius - 0.4).abs() < 1e-15);
        assert_eq!(
            CorrespondParams {
                sigma: p.sigma,
                radius: p.radius,
                ..w
            },
            p
        );
        // Never narrower, and a non-finite request changes nothing.
        for s in [0.01, 0.04, f64::NAN, f64::INFINITY] {
            assert_eq!(p.widened(s), p, "{s}");
        }
    }
}
