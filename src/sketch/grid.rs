//! A uniform 2D bucket grid over axis-aligned boxes, for the sketch's
//! point-in-triangle, nearest-segment and radius queries.
//!
//! Items (triangles, segments, points) are given by their bounding boxes and
//! stored in every cell their box overlaps, as CSR arrays built in
//! O(#items + #cells). The cell side is enlarged when needed so that there are
//! at most about 4·#items + 16 cells, whatever the spread of the input.

/// Cells allowed per item (plus [`MIN_CELLS`]) before the cell side grows.
const CELLS_PER_ITEM: usize = 4;
const MIN_CELLS: usize = 16;

/// Axis-aligned box `[min_x, min_y, max_x, max_y]`.
pub(crate) type Box2 = [f64; 4];

/// The bounding box of the 2D points `pts`.
pub(crate) fn box_of(pts: &[[f64; 2]]) -> Box2 {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in pts {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

/// A cell side suited to `boxes`: the mean of their larger extents, or for
/// point-like items the side giving about one item per cell; 0 when empty.
pub(crate) fn typical_cell(boxes: &[Box2]) -> f64 {
    if boxes.is_empty() {
        return 0.0;
    }
    let mean = boxes
        .iter()
        .map(|b| (b[2] - b[0]).max(b[3] - b[1]))
        .sum::<f64>()
        / boxes.len() as f64;
    if mean > 0.0 {
        return mean;
    }
    let all = union(boxes);
    ((all[2] - all[0]) * (all[3] - all[1]) / boxes.len() as f64).sqrt()
}

fn union(boxes: &[Box2]) -> Box2 {
    let mut u = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for b in boxes {
        u[0] = u[0].min(b[0]);
        u[1] = u[1].min(b[1]);
        u[2] = u[2].max(b[2]);
        u[3] = u[3].max(b[3]);
    }
    u
}

/// Uniform grid of `dims[0]` by `dims[1]` square cells of side `cell` from `origin`.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    origin: [f64; 2],
    cell: f64,
    dims: [usize; 2],
    /// CSR: items of cell `(i, j)` are `items[offsets[c]..offsets[c + 1]]`, `c = j·nx + i`.
    offsets: Vec<usize>,
    items: Vec<u32>,
    count: usize,
}

impl Grid {
    /// Bucket the items `0..boxes.len()` (finite boxes, `min <= max`) into
    /// cells of side at least `cell` (a non-positive or non-finite `cell`
    /// picks one from the spread alone).
    pub(crate) fn new(boxes: &[Box2], cell: f64) -> Grid {
        let n = boxes.len();
        let all = if n == 0 { [0.0; 4] } else { union(boxes) };
        let (w, h) = (all[2] - all[0], all[3] - all[1]);
        let cap = CELLS_PER_ITEM * n + MIN_CELLS;
        let mut cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            0.0
        };
        cell = cell
            .max(w.max(h) / cap as f64)
            .max((w * h / cap as f64).sqrt());
        if !(cell > 0.0 && cell.is_finite()) {
            cell = 1.0;
        }
        let dim = |extent: f64| {
            ((extent / cell).floor() as usize)
                .saturating_add(1)
                .min(cap)
        };
        let dims = [dim(w), dim(h)];
        let mut grid = Grid {
            origin: [all[0], all[1]],
            cell,
            dims,
            offsets: Vec::new(),
            items: Vec::new(),
            count: n,
        };

        let cells = dims[0] * dims[1];
        let mut counts = vec![0usize; cells + 1];
        for b in boxes {
            let (i0, i1, j0, j1) = grid.range(b);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    counts[j * dims[0] + i + 1] += 1;
                }
            }
        }
        for c in 0..cells {
            counts[c + 1] += counts[c];
        }
        let mut cursor = counts[..cells].to_vec();
        let mut items = vec![0u32; counts[cells]];
        for (k, b) in boxes.iter().enumerate() {
            let (i0, i1, j0, j1) = grid.range(b);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let c = j * dims[0] + i;
                    items[cursor[c]] = k as u32;
                    cursor[c] += 1;
                }
            }
        }
        grid.offsets = counts;
        grid.items = items;
        grid
    }

    /// Cell index along one axis of coordinate `x`, clamped into `0..n`.
    fn clamp_index(&self, x: f64, axis: usize) -> usize {
        let f = ((x - self.origin[axis]) / self.cell).floor();
        if f > 0.0 {
            (f as usize).min(self.dims[axis] - 1)
        } else {
            0
        }
    }

    /// Inclusive cell ranges `(i0, i1, j0, j1)` met by box `b` (clamped).
    fn range(&self, b: &Box2) -> (usize, usize, usize, usize) {
        (
            self.clamp_index(b[0], 0),
            self.clamp_index(b[2], 0),
            self.clamp_index(b[1], 1),
            self.clamp_index(b[3], 1),
        )
    }

    fn cell_items(&self, i: usize, j: usize) -> &[u32] {
        let c = j * self.dims[0] + i;
        &self.items[self.offsets[c]..self.offsets[c + 1]]
    }

    /// Whether `p` lies in the grid's rectangle.
    fn contains(&self, p: [f64; 2]) -> bool {
        (0..2).all(|a| {
            let x = (p[a] - self.origin[a]) / self.cell;
            x >= 0.0 && x <= self.dims[a] as f64
        })
    }

    /// Items whose box meets the cell containing `p` (none outside the grid).
    pub(crate) fn at(&self, p: [f64; 2]) -> &[u32] {
        if self.count == 0 || !self.contains(p) {
            return &[];
        }
        self.cell_items(self.clamp_index(p[0], 0), self.clamp_index(p[1], 1))
    }

    /// Call `f` on the items of every cell meeting the square of half-side
    /// `r` around `p`; an item spanning several cells may come more than once.
    pub(crate) fn for_each_near(&self, p: [f64; 2], r: f64, mut f: impl FnMut(u32)) {
        if self.count == 0 || r.is_nan() || r < 0.0 {
            return;
        }
        let b = [p[0] - r, p[1] - r, p[0] + r, p[1] + r];
        let hi = [
            self.origin[0] + self.dims[0] as f64 * self.cell,
            self.origin[1] + self.dims[1] as f64 * self.cell,
        ];
        if b[2] < self.origin[0] || b[3] < self.origin[1] || b[0] > hi[0] || b[1] > hi[1] {
            return;
        }
        let (i0, i1, j0, j1) = self.range(&b);
        for j in j0..=j1 {
            for i in i0..=i1 {
                for &k in self.cell_items(i, j) {
                    f(k);
                }
            }
        }
    }

    /// The item nearest to `p` and its distance, given `dist(k)`, the exact
    /// distance from `p` to item `k` (which lies inside its box). Searches
    /// square rings of cells outwards and stops once no unvisited cell can
    /// hold anything nearer. `None` when the grid is empty or `p` is not finite.
    pub(crate) fn nearest(
        &self,
        p: [f64; 2],
        mut dist: impl FnMut(u32) -> f64,
    ) -> Option<(u32, f64)> {
        if self.count == 0 || !(p[0].is_finite() && p[1].is_finite()) {
            return None;
        }
        let mut best: Option<(u32, f64)> = None;
        let mut consider = |k: u32, best: &mut Option<(u32, f64)>| {
            let d = dist(k);
            if best.is_none_or(|(_, bd)| d < bd) {
                *best = Some((k, d));
            }
        };
        let (nx, ny) = (self.dims[0] as i64, self.dims[1] as i64);
        let span = nx.max(ny);
        let cx = ((p[0] - self.origin[0]) / self.cell).floor();
        let cy = ((p[1] - self.origin[1]) / self.cell).floor();
        let far = |c: f64, n: i64| c < -(span as f64) || c > (n + span) as f64;
        if far(cx, nx) || far(cy, ny) {
            // Far outside: every cell is about equally far; scan them all.
            for k in 0..self.count as u32 {
                consider(k, &mut best);
            }
            return best;
        }
        let (ci, cj) = (cx as i64, cy as i64);
        let gap = |c: i64, n: i64| (-c).max(c - (n - 1)).max(0);
        let first = gap(ci, nx).max(gap(cj, ny));
        let last = first + 2 * span;
        for ring in first..=last {
            let (j_lo, j_hi) = ((cj - ring).max(0), (cj + ring).min(ny - 1));
            for j in j_lo..=j_hi {
                let edge_row = j == cj - ring || j == cj + ring;
                let mut visit = |i: i64| {
                    if (0..nx).contains(&i) {
                        for &k in self.cell_items(i as usize, j as usize) {
                            consider(k, &mut best);
                        }
                    }
                };
                if edge_row {
                    for i in (ci - ring).max(0)..=(ci + ring).min(nx - 1) {
                        visit(i);
                    }
                } else {
                    visit(ci - ring);
                    if ring > 0 {
                        visit(ci + ring);
                    }
                }
            }
            // Cells of later rings are at least `ring` cells away from p.
            if let Some((_, d)) = best {
                if d <= ring as f64 * self.cell {
                    break;
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers in [0, 1) (xorshift64).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn nearest_point_agrees_with_brute_force() {
        let mut rng = Rng(0x9e3779b97f4a7c15);
        // Clustered points: most in a small square, a few far away.
        let mut pts: Vec<[f64; 2]> = (0..300).map(|_| [rng.next(), rng.next()]).collect();
        pts.push([40.0, -3.0]);
        pts.push([-7.0, 25.0]);
        let boxes: Vec<Box2> = pts.iter().map(|p| [p[0], p[1], p[0], p[1]]).collect();
        let grid = Grid::new(&boxes, typical_cell(&boxes));
        for _ in 0..500 {
            let q = [rng.next() * 60.0 - 15.0, rng.next() * 40.0 - 10.0];
            let (k, d) = grid.nearest(q, |k| dist(q, pts[k as usize])).unwrap();
            let brute = pts
                .iter()
                .map(|&p| dist(q, p))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(d, brute);
            assert_eq!(d, dist(q, pts[k as usize]));
        }
        // A query far beyond the grid still finds the true nearest.
        let q = [1e6, 0.0];
        let (k, _) = grid.nearest(q, |k| dist(q, pts[k as usize])).unwrap();
        assert_eq!(pts[k as usize], [40.0, -3.0]);
        assert!(grid.nearest([f64::NAN, 0.0], |_| 0.0).is_none());
    }

    #[test]
    fn radius_queries_see_every_item_within_the_radius() {
        let mut rng = Rng(12345);
        let pts: Vec<[f64; 2]> = (0..200).map(|_| [rng.next() * 5.0, rng.next()]).collect();
        let boxes: Vec<Box2> = pts.iter().map(|p| [p[0], p[1], p[0], p[1]]).collect();
        let r = 0.3;
        let grid = Grid::new(&boxes, r);
        for _ in 0..200 {
            let q = [rng.next() * 6.0 - 0.5, rng.next() * 1.6 - 0.3];
            let mut seen = vec![false; pts.len()];
            grid.for_each_near(q, r, |k| seen[k as usize] = true);
            for (k, &p) in pts.iter().enumerate() {
                if dist(q, p) <= r {
                    assert!(seen[k], "missed item {k} at {p:?} near {q:?}");
                }
            }
        }
    }

    #[test]
    fn cell_count_stays_bounded_and_degenerate_input_works() {
        // Two points very far apart with a tiny requested cell.
        let boxes = [[0.0, 0.0, 0.0, 0.0], [1e30, 1e30, 1e30, 1e30]];
        let pts = [[0.0, 0.0], [1e30, 1e30]];
        let grid = Grid::new(&boxes, 1e-9);
        assert!(grid.dims[0] * grid.dims[1] <= 3 * (CELLS_PER_ITEM * 2 + MIN_CELLS) + 1);
        let q = [1e30, 0.9e30];
        assert_eq!(grid.nearest(q, |k| dist(q, pts[k as usize])).unwrap().0, 1);
        let q = [1.0, -2.0];
        assert_eq!(grid.nearest(q, |k| dist(q, pts[k as usize])).unwrap().0, 0);
        // All items at one point, and no items at all.
        let same = [[2.0, 2.0, 2.0, 2.0]; 3];
        let grid = Grid::new(&same, typical_cell(&same));
        assert_eq!(grid.at([2.0, 2.0]).len(), 3);
        assert!(grid.at([3.5, 2.0]).is_empty());
        let empty = Grid::new(&[], 0.0);
        assert!(empty.at([0.0, 0.0]).is_empty());
        assert!(empty.nearest([0.0, 0.0], |_| 0.0).is_none());
        let mut calls = 0;
        empty.for_each_near([0.0, 0.0], 1.0, |_| calls += 1);
        assert_eq!(calls, 0);
    }
}
