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
#[derive(Clone, Debug, Default)]
pub struct NeighbourGrid {
    cell_m: f64,
    /// `(cell key, robot index)`, sorted.
    entries: Vec<(u64, u32)>,
}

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
            entries: Vec::new(),
        }
    }

    /// Rebuilds the grid over `points` (the storage is reused); on the current rayon pool
    /// when `parallel`.
    pub fn rebuild(&mut self, points: &[Vec2], parallel: bool) {
        let c = self.cell_m;
        let entry = |(i, p): (usize, &Vec2)| (key(cell_of(p.x, c), cell_of(p.y, c)), i as u32);
        // The pairs are distinct, so any sort has one result: the same for any thread count.
        if parallel {
            points
                .par_iter()
                .enumerate()
                .map(entry)
                .collect_into_vec(&mut self.entries);
            self.entries.par_sort_unstable();
        } else {
            self.entries.clear();
            self.entries.extend(points.iter().enumerate().map(entry));
            self.entries.sort_unstable();
        }
    }

    /// Calls `f(j, ‖points[j] − points[i]‖²)` for every robot `j ≠ i` whose point is within
    /// `radius_m` (≤ the cell width) of robot `i`'s, in the grid's fixed order.
    pub fn for_each_within(
        &self,
        points: &[Vec2],
        i: usize,
        radius_m: f64,
        mut f: impl FnMut(usize, f64),
    ) {
        let me = points[i];
        let (cx, cy) = (cell_of(me.x, self.cell_m), cell_of(me.y, self.cell_m));
        let r2 = radius_m * radius_m;
        // The three cells of a row have consecutive keys: one search per row.
        for dy in -1..=1 {
            let y = cy.saturating_add(dy);
            let (first, last) = (key(cx - 1, y), key(cx + 1, y));
            let start = self.entries.partition_point(|e| e.0 < first);
            for &(ek, j) in &self.entries[start..] {
                if ek > last {
                    break;
                }
                let j = j as usize;
                if j == i {
                    continue;
                }
                let d2 = (points[j] - me).norm_sq();
                if d2 < r2 {
                    f(j, d2);
                }
            }
        }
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
