//! The safety filter in the engine: who each robot sees, its filtered RK4 step, and how close
//! the robots came.
//!
//! At the start of every step the engine takes every robot's point ahead `p + l r`
//! ([`robosync_core::safety::point_ahead`]) and rebuilds a [`NeighbourGrid`] over them: a
//! uniform grid of cells one sensing radius wide, stored as `(cell key, robot)` pairs sorted
//! once. A robot's neighbours are the robots in the 3 × 3 cells around its own whose points
//! ahead are within the sensing radius, in a fixed order (cells row by row, robots by index in
//! a cell). Everything a robot's step reads is therefore fixed before the step: the grid, the
//! points ahead and its own state. Robots can step in any order, on any number of threads, and
//! give the same bits.
//!
//! Within a step a robot's neighbours are held at their positions at the step's start, while
//! its own pose moves through the RK4 stages; the filter is applied at every stage
//! ([`robosync_core::controller::ClosedLoop::rk4_step`]). What the filter did is counted from the
//! first stage: an intervention, or an infeasible QP (the robot then stops).

use rayon::prelude::*;
use robosync_core::controller::{ClosedLoop, Reference, StepOutcome, TrackingState};
use robosync_core::safety::{filter_neighbours, Filtered, Neighbour, SafetyParams};
use robosync_core::{Heading, Vec2};
pub use robosync_records::SafetyReport;

/// Robots' points ahead bucketed into square cells for neighbour queries.
///
/// Two layouts with one order: when the cells of the points' bounding box are few (at most
/// [`DENSE_CELLS_PER_ROBOT`] per robot) every cell of the box has its range of robots in one
/// array (a counting sort, linear in the robots and cells); otherwise `(cell key, robot)`
/// pairs sorted. Either way a cell's robots come in index order and cells row by row, so a
/// query visits the same robots in the same order. A rebuild whose robots all stayed in
/// their cells keeps the grid as it is.
#[derive(Clone, Debug, Default)]
pub struct NeighbourGrid {
    cell_m: f64,
    /// Each robot's cell as of the last rebuild, and the new cells being compared with it.
    cells: Vec<(i32, i32)>,
    next: Vec<(i32, i32)>,
    /// Dense: the box's first cell, its width and height in cells.
    dense: Option<DenseBox>,
    /// Dense: robots of cell `c` (row-major in the box) are `order[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    order: Vec<u32>,
    /// Sparse: `(cell key, robot index)`, sorted, then split into the keys and the robots
    /// (a row of cells is then one range of `order`).
    entries: Vec<(u64, u32)>,
    keys: Vec<u64>,
}

/// The bounding box of a dense grid, in cells.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DenseBox {
    x0: i64,
    y0: i64,
    width: i64,
    height: i64,
}

/// A grid is dense when its bounding box has at most this many cells per robot (plus
/// [`DENSE_CELLS_MIN`]): its index then costs at most a few words per robot.
pub const DENSE_CELLS_PER_ROBOT: usize = 4;

/// Cells a dense grid may have whatever the number of robots.
const DENSE_CELLS_MIN: usize = 1024;

/// Largest cell coordinate: far or non-finite points share the edge cells, and a cell's
/// neighbours (±1) never saturate onto the cell itself.
const CELL_LIMIT: f64 = (i32::MAX / 2) as f64;

/// The cell of coordinate `v`.
#[inline]
fn cell_of(v: f64, cell_m: f64) -> i32 {
    (v / cell_m).floor().clamp(-CELL_LIMIT, CELL_LIMIT) as i32
}

/// The key of cell `(cx, cy)`: row-major, ordered like `(cy, cx)`.
#[inline]
fn key(cx: i32, cy: i32) -> u64 {
    ((cy as i64 - i32::MIN as i64) as u64) << 32 | (cx as i64 - i32::MIN as i64) as u64
}

impl NeighbourGrid {
    /// An empty grid whose cells are `cell_m` wide (the sensing radius).
    pub fn new(cell_m: f64) -> Self {
        NeighbourGrid {
            cell_m,
            ..NeighbourGrid::default()
        }
    }

    /// The cells' width, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Rebuilds the grid over `points` (the storage is reused); the cells computed on the
    /// current rayon pool when `parallel`. When no robot changed its cell, nothing changes.
    pub fn rebuild(&mut self, points: &[Vec2], parallel: bool) {
        let c = self.cell_m;
        let cell = |p: &Vec2| (cell_of(p.x, c), cell_of(p.y, c));
        if parallel {
            points.par_iter().map(cell).collect_into_vec(&mut self.next);
        } else {
            self.next.clear();
            self.next.extend(points.iter().map(cell));
        }
        let built = self.dense.is_some() || !self.keys.is_empty();
        if built && self.next == self.cells {
            return;
        }
        std::mem::swap(&mut self.cells, &mut self.next);
        self.dense = self.dense_box();
        match self.dense {
            Some(b) => self.build_dense(b),
            None => self.build_sparse(parallel),
        }
    }

    /// The bounding box of the cells when it is small enough for the dense layout.
    fn dense_box(&self) -> Option<DenseBox> {
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &(x, y) in &self.cells {
            (x0, x1) = (x0.min(x as i64), x1.max(x as i64));
            (y0, y1) = (y0.min(y as i64), y1.max(y as i64));
        }
        if self.cells.is_empty() {
            return None;
        }
        let (width, height) = (x1 - x0 + 1, y1 - y0 + 1);
        let limit = (DENSE_CELLS_PER_ROBOT * self.cells.len() + DENSE_CELLS_MIN) as i64;
        (width <= limit && height <= limit && width * height <= limit).then_some(DenseBox {
            x0,
            y0,
            width,
            height,
        })
    }

    /// The counting sort of the robots into the cells of `b`, each cell's robots by index.
    fn build_dense(&mut self, b: DenseBox) {
        self.entries.clear();
        self.keys.clear();
        let count = (b.width * b.height) as usize;
        let index =
            |&(x, y): &(i32, i32)| ((y as i64 - b.y0) * b.width + (x as i64 - b.x0)) as usize;
        self.starts.clear();
        self.starts.resize(count + 1, 0);
        for c in &self.cells {
            self.starts[index(c) + 1] += 1;
        }
        for k in 0..count {
            self.starts[k + 1] += self.starts[k];
        }
        self.order.resize(self.cells.len(), 0);
        for (i, c) in self.cells.iter().enumerate() {
            let slot = &mut self.starts[index(c)];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
        // Each cell's cursor now stands at the next cell's start.
        self.starts.copy_within(0..count, 1);
        self.starts[0] = 0;
    }

    /// The sorted `(cell key, robot)` pairs, as keys and robots.
    fn build_sparse(&mut self, parallel: bool) {
        self.starts.clear();
        let entry = |(i, &(x, y)): (usize, &(i32, i32))| (key(x, y), i as u32);
        // The pairs are distinct, so any sort has one result: the same for any thread count.
        if parallel {
            self.cells
                .par_iter()
                .enumerate()
                .map(entry)
                .collect_into_vec(&mut self.entries);
            self.entries.par_sort_unstable();
        } else {
            self.entries.clear();
            self.entries
                .extend(self.cells.iter().enumerate().map(entry));
            self.entries.sort_unstable();
        }
        self.keys.clear();
        self.keys.extend(self.entries.iter().map(|e| e.0));
        self.order.clear();
        self.order.extend(self.entries.iter().map(|e| e.1));
    }

    /// Whether the last rebuild chose the dense layout.
    pub fn is_dense(&self) -> bool {
        self.dense.is_some()
    }

    /// Rebuilds over `points` in the sparse layout whatever their box (the tests compare
    /// the layouts).
    #[cfg(test)]
    fn rebuild_sparse(&mut self, points: &[Vec2]) {
        self.rebuild(points, false);
        self.dense = None;
        self.build_sparse(false);
    }

    /// Calls `f(j, ‖points[j] − points[i]‖²)` for every robot `j ≠ i` whose point is within
    /// `radius_m` (≤ the cell width) of robot `i`'s, in the grid's fixed order: cells row by
    /// row, robots by index in a cell. `points` are those of the last rebuild.
    #[inline]
    pub fn for_each_within(
        &self,
        points: &[Vec2],
        i: usize,
        radius_m: f64,
        mut f: impl FnMut(usize, f64),
    ) {
        let me = points[i];
        let r2 = radius_m * radius_m;
        for row in self.near(i) {
            for &j in row {
                let j = j as usize;
                if j != i {
                    let d2 = (points[j] - me).norm_sq();
                    if d2 < r2 {
                        f(j, d2);
                    }
                }
            }
        }
    }

    /// The robots of the 3 × 3 cells around robot `i`'s (robot `i` included), row by row of
    /// cells, each row's robots in the order of [`NeighbourGrid::for_each_within`] (which
    /// keeps those within a radius); an empty slice for a row outside the grid.
    #[inline(always)]
    pub fn near(&self, i: usize) -> [&[u32]; 3] {
        let (cx, cy) = self.cells[i];
        let mut rows: [&[u32]; 3] = [&[]; 3];
        if let Some(b) = self.dense {
            // The three cells of a row are consecutive: one range per row.
            let (cx, cy) = (cx as i64 - b.x0, cy as i64 - b.y0);
            let (x0, x1) = ((cx - 1).max(0), (cx + 1).min(b.width - 1));
            for (row, y) in rows.iter_mut().zip(cy - 1..=cy + 1) {
                if (0..b.height).contains(&y) {
                    let first = y * b.width;
                    let a = self.starts[(first + x0) as usize] as usize;
                    let z = self.starts[(first + x1 + 1) as usize] as usize;
                    *row = &self.order[a..z];
                }
            }
            return rows;
        }
        // The three cells of a row have consecutive keys: one range per row.
        for (row, dy) in rows.iter_mut().zip(-1..=1) {
            let y = cy.saturating_add(dy);
            let (first, last) = (key(cx - 1, y), key(cx + 1, y));
            let a = self.keys.partition_point(|&k| k < first);
            let z = a + self.keys[a..].partition_point(|&k| k <= last);
            *row = &self.order[a..z];
        }
        rows
    }
}

/// What every robot's filtered step reads, fixed at the start of the step.
pub struct SafetyStep<'a> {
    /// The filter's parameters.
    pub params: SafetyParams,
    /// Whether the filter acts (else robots are only measured).
    pub active: bool,
    /// The sensing radius, m.
    pub sensing_m: f64,
    /// The grid over `ahead`.
    pub grid: &'a NeighbourGrid,
    /// Every robot's point ahead at the step's start.
    pub ahead: &'a [Vec2],
    /// The leader's index: it does not yield, and its followers take the whole of each pair
    /// with it.
    pub leader: usize,
    /// The velocity of the leader's point ahead over the step (its first-stage command), m/s.
    pub leader_velocity: Vec2,
}

impl SafetyStep<'_> {
    /// Robot `i`'s neighbours, into `out`: none for the leader (it keeps to its path and
    /// leaves the pair to the follower), the others' points ahead for a follower.
    pub fn neighbours_of(&self, i: usize, out: &mut Vec<Neighbour>) {
        out.clear();
        if i == self.leader {
            return;
        }
        let (ahead, leader) = (self.ahead, self.leader);
        self.grid.for_each_within(ahead, i, self.sensing_m, |j, _| {
            out.push(if j == leader {
                Neighbour {
                    ahead: ahead[j],
                    velocity: self.leader_velocity,
                    yields: false,
                }
            } else {
                Neighbour::yielding(ahead[j])
            })
        });
    }

    /// One RK4 step of robot `i` in its closed loop through the filter (or unfiltered when
    /// the filter is off), with what the filter did at the first stage.
    pub fn step(
        &self,
        i: usize,
        closed_loop: &ClosedLoop<'_>,
        s: &TrackingState,
        reference_at: impl Fn(f64) -> Reference,
        last_rd: Heading,
        scratch: &mut Vec<Neighbour>,
    ) -> (StepOutcome, Option<Filtered>) {
        if !self.active {
            let out = closed_loop.rk4_step(s, reference_at, last_rd, |_, _, t| t);
            return (out, None);
        }
        self.neighbours_of(i, scratch);
        let mut first: Option<Filtered> = None;
        let params = &self.params;
        let out = closed_loop.rk4_step(s, reference_at, last_rd, |p, r, t| {
            let f = filter_neighbours(params, p, r, t, scratch);
            first.get_or_insert(f);
            f.twist
        });
        (out, first)
    }
}

/// The closest approach and the time below the radius, accumulated step by step.
#[derive(Clone, Copy, Debug)]
pub struct CollisionMeter {
    radius_m: f64,
    min_sq: f64,
    min_t_s: f64,
    below_steps: u64,
}

impl CollisionMeter {
    /// A meter for `radius_m`.
    pub fn new(radius_m: f64) -> Self {
        CollisionMeter {
            radius_m,
            min_sq: f64::INFINITY,
            min_t_s: 0.0,
            below_steps: 0,
        }
    }

    /// Measures every pair of robots at `t_s`: `centres` are the true positions, the grid is
    /// over the points ahead with a sensing radius that covers every pair closer than the
    /// safety radius. `counts` says whether this instant stands for a step of time.
    /// On the current rayon pool when `parallel` (a minimum: the same for any thread count).
    pub fn measure(
        &mut self,
        step: &SafetyStep<'_>,
        centres: &[Vec2],
        t_s: f64,
        counts: bool,
        parallel: bool,
    ) {
        let closest_of = |i: usize| {
            let mut closest = f64::INFINITY;
            step.grid
                .for_each_within(step.ahead, i, step.sensing_m, |j, _| {
                    if j > i {
                        closest = closest.min((centres[j] - centres[i]).norm_sq());
                    }
                });
            closest
        };
        let closest = if parallel {
            (0..centres.len())
                .into_par_iter()
                .with_min_len(256)
                .map(closest_of)
                .reduce(|| f64::INFINITY, f64::min)
        } else {
            (0..centres.len())
                .map(closest_of)
                .fold(f64::INFINITY, f64::min)
        };
        self.record(closest, t_s, counts);
    }

    /// A closest pair no nearer than this (squared) changes nothing [`CollisionMeter::record`]
    /// keeps: it is not below the closest so far, nor below the radius.
    pub fn floor_sq(&self) -> f64 {
        self.min_sq.max(self.radius_m * self.radius_m)
    }

    /// Records the squared distance of the closest pair at `t_s` (measured elsewhere: the
    /// filtered packs take it from the neighbours they gather, the same pairs
    /// [`CollisionMeter::measure`] visits).
    pub fn record(&mut self, closest: f64, t_s: f64, counts: bool) {
        if closest < self.min_sq {
            self.min_sq = closest;
            self.min_t_s = t_s;
        }
        if counts && closest < self.radius_m * self.radius_m {
            self.below_steps += 1;
        }
    }

    /// The report, with the filter's counters.
    pub fn report(
        &self,
        filter: bool,
        dt_s: f64,
        interventions: u64,
        infeasible: u64,
    ) -> SafetyReport {
        let seen = self.min_sq.is_finite();
        SafetyReport {
            filter,
            radius_m: self.radius_m,
            min_pair_distance_m: seen.then(|| self.min_sq.sqrt()),
            min_pair_t_s: seen.then_some(self.min_t_s),
            time_below_radius_s: self.below_steps as f64 * dt_s,
            filter_interventions: interventions,
            infeasible_steps: infeasible,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_finds_exactly_the_pairs_a_full_scan_finds_in_a_fixed_order() {
        let mut g = 12345u64;
        let mut next = || {
            g = g
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((g >> 11) as f64 / (1u64 << 53) as f64) * 20.0 - 10.0
        };
        let points: Vec<Vec2> = (0..500).map(|_| Vec2::new(next(), next())).collect();
        let mut grid = NeighbourGrid::new(1.5);
        grid.rebuild(&points, false);
        let mut total = 0;
        for i in 0..points.len() {
            let mut found = Vec::new();
            grid.for_each_within(&points, i, 1.5, |j, _| found.push(j));
            let mut brute: Vec<usize> = (0..points.len())
                .filter(|&j| j != i && (points[j] - points[i]).norm_sq() < 2.25)
                .collect();
            let mut sorted = found.clone();
            sorted.sort_unstable();
            brute.sort_unstable();
            assert_eq!(sorted, brute, "robot {i}");
            total += found.len();
            // The same query twice gives the same order.
            let mut again = Vec::new();
            grid.for_each_within(&points, i, 1.5, |j, _| again.push(j));
            assert_eq!(found, again);
        }
        assert!(total > 1000, "{total}");
    }

    #[test]
    fn the_dense_and_the_sparse_layout_visit_the_same_robots_in_the_same_order() {
        let mut g = 777u64;
        let mut next = || {
            g = g
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((g >> 11) as f64 / (1u64 << 53) as f64) * 12.0 - 6.0
        };
        for n in [1usize, 2, 40, 700] {
            let mut points: Vec<Vec2> = (0..n).map(|_| Vec2::new(next(), next() * 0.3)).collect();
            // Robots on cell edges and sharing a point.
            points[0] = Vec2::new(1.0, -2.0);
            if n > 2 {
                points[1] = Vec2::new(1.0, -2.0);
                points[2] = Vec2::new(2.0, -1.0);
            }
            let (mut dense, mut sparse) = (NeighbourGrid::new(1.0), NeighbourGrid::new(1.0));
            dense.rebuild(&points, false);
            sparse.rebuild_sparse(&points);
            assert!(dense.is_dense() && !sparse.is_dense());
            for i in 0..n {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                dense.for_each_within(&points, i, 1.0, |j, d| a.push((j, d.to_bits())));
                sparse.for_each_within(&points, i, 1.0, |j, d| b.push((j, d.to_bits())));
                assert_eq!(a, b, "n {n}, robot {i}");
            }
            // Moved within their cells: the grid stays; moved across: it follows.
            let moved: Vec<Vec2> = points.iter().map(|p| *p + Vec2::new(0.0, 1e-9)).collect();
            dense.rebuild(&moved, true);
            let crossed: Vec<Vec2> = points.iter().map(|p| *p + Vec2::new(0.37, 0.0)).collect();
            dense.rebuild(&crossed, true);
            sparse.rebuild_sparse(&crossed);
            for i in 0..n {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                dense.for_each_within(&crossed, i, 1.0, |j, _| a.push(j));
                sparse.for_each_within(&crossed, i, 1.0, |j, _| b.push(j));
                assert_eq!(a, b, "n {n}, robot {i} after the move");
            }
        }
        // A far robot makes the box too large: the sparse layout.
        let mut grid = NeighbourGrid::new(1.0);
        grid.rebuild(&[Vec2::ZERO, Vec2::new(1e9, 1e9)], false);
        assert!(!grid.is_dense());
    }

    #[test]
    fn far_and_negative_coordinates_fall_into_their_own_cells() {
        let points = [
            Vec2::new(-0.1, -0.1),
            Vec2::new(0.1, 0.1),
            Vec2::new(1e12, 0.0),
            Vec2::new(1e12 + 0.5, 0.0),
        ];
        let mut grid = NeighbourGrid::new(1.0);
        grid.rebuild(&points, false);
        let mut n0 = Vec::new();
        grid.for_each_within(&points, 0, 1.0, |j, _| n0.push(j));
        assert_eq!(n0, [1]);
        let mut n2 = Vec::new();
        grid.for_each_within(&points, 2, 1.0, |j, _| n2.push(j));
        assert_eq!(n2, [3]);
    }
}
