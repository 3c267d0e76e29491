//! The pose grid of `[safety]` nodes: square cells one sensing radius wide, in the scenario's
//! world frame, cell `(i, j)` holding the points ahead with `⌊x / size⌋ = i`,
//! `⌊y / size⌋ = j`. A robot publishes its pose on the key of the cell its point ahead is in
//! and subscribes to the [`REACH`]-cell block around it ([`Block`]): the 5 × 5 cells whose
//! centre cell holds its point ahead, so it hears every robot within two sensing radii.
//!
//! Why two and not one: a robot that hears a neighbour within one sensing radius and then
//! stops hearing it must not mistake a robot that drove out of its block for one that fell
//! silent next to it (it would stop for good, see `neighbours.rs`). A robot leaves the block
//! at least two sensing radii from its centre, so by the time its pose goes stale
//! (`link.timeout_s`) it is still more than one sensing radius away as long as a point ahead
//! moves less than one sensing radius within `link.timeout_s + link.period_s`
//! ([`check_reach`]).

use super::NodeError;
use crate::keyexpr::cell_pose_key;
use robosync_core::Vec2;
use robosync_scenario::Scenario;

/// How many cells the subscribed block reaches out from its centre in each direction.
pub(crate) const REACH: i64 = 2;

/// One cell of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Cell {
    pub(crate) i: i64,
    pub(crate) j: i64,
}

impl Cell {
    /// The cell of `p` in a grid of `size`-wide cells (a non-finite coordinate falls in
    /// cell 0 or the outermost one: the float-to-integer cast saturates).
    pub(crate) fn of(p: Vec2, size_m: f64) -> Self {
        Self {
            i: (p.x / size_m).floor() as i64,
            j: (p.y / size_m).floor() as i64,
        }
    }

    /// The key a robot publishes its pose on while in this cell.
    pub(crate) fn pose_key(self, fleet: &str, robot: &str) -> String {
        cell_pose_key(fleet, &self.i.to_string(), &self.j.to_string(), robot)
    }

    /// The subscription to every pose of this cell.
    pub(crate) fn poses_key(self, fleet: &str) -> String {
        self.pose_key(fleet, "*")
    }
}

/// The cells a robot subscribes to: [`REACH`] cells round `centre` each way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Block {
    pub(crate) centre: Cell,
}

impl Block {
    /// True when `c` is in the block.
    pub(crate) fn contains(self, c: Cell) -> bool {
        (c.i - self.centre.i).abs() <= REACH && (c.j - self.centre.j).abs() <= REACH
    }

    /// Its cells, row by row.
    pub(crate) fn cells(self) -> impl Iterator<Item = Cell> {
        let c = self.centre;
        (-REACH..=REACH).flat_map(move |di| {
            (-REACH..=REACH).map(move |dj| Cell {
                i: c.i.saturating_add(di),
                j: c.j.saturating_add(dj),
            })
        })
    }
}

/// The number of cells in a block.
pub(crate) const BLOCK_CELLS: usize = ((2 * REACH + 1) * (2 * REACH + 1)) as usize;

/// The largest speed of a robot's point ahead under the robot model's wheel-speed limit, m/s
/// (∞ without one): `‖ṗ̃‖ ≤ |ν| + l |ω|` with `|ν| + (b/2)|ω| ≤ v_wheel`, so at most
/// `v_wheel · max(1, 2 l / b)`.
fn ahead_speed_bound_mps(scenario: &Scenario, look_ahead_m: f64) -> f64 {
    let m = &scenario.robot_model;
    let v_wheel = m.max_wheel_speed_radps.unwrap_or(f64::INFINITY) * m.wheel_radius_m;
    v_wheel * (2.0 * look_ahead_m / m.wheel_separation_m).max(1.0)
}

/// The grid's promise (module docs): a point ahead moves less than one sensing radius within
/// `link.timeout_s + link.period_s`. Checked against the wheel-speed limit when the robot
/// model has one.
pub(crate) fn check_reach(scenario: &Scenario) -> Result<(), NodeError> {
    let Some(safety) = scenario.safety else {
        return Ok(());
    };
    let speed = ahead_speed_bound_mps(scenario, safety.look_ahead_m);
    let travel_m = speed * (scenario.link.timeout_s + scenario.link.period_s);
    if travel_m.is_finite() && travel_m >= safety.sensing_radius_m {
        return Err(NodeError::PoseGrid {
            travel_m,
            sensing_m: safety.sensing_radius_m,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
    use super::*;

    #[test]
    fn a_block_holds_every_point_within_two_cells_of_its_centre_point() {
        let size = 1.0;
        for k in 0..2000 {
            let a = k as f64 * 0.7361;
            let p = Vec2::new(7.3 * a.sin() - 0.2, 5.1 * (1.3 * a).cos() + 0.4);
            let b = Block {
                centre: Cell::of(p, size),
            };
            for r in [0.0, 0.5, 1.0, 1.999] {
                for q in 0..16 {
                    let th = q as f64 * std::f64::consts::TAU / 16.0;
                    let o = p + Vec2::new(th.cos(), th.sin()) * (r * size);
                    assert!(b.contains(Cell::of(o, size)), "{p:?} {o:?}");
                }
            }
        }
        let b = Block {
            centre: Cell { i: -1, j: 3 },
        };
        let cells: Vec<Cell> = b.cells().collect();
        assert_eq!(cells.len(), BLOCK_CELLS);
        assert!(cells.iter().all(|&c| b.contains(c)));
        assert!(!b.contains(Cell { i: 2, j: 3 }));
        assert_eq!(Cell::of(Vec2::new(-0.1, 2.0), 1.0), Cell { i: -1, j: 2 });
        assert_eq!(
            Cell { i: -1, j: 2 }.pose_key("f", "r1"),
            "robosync/f/cell/-1/2/pose/r1"
        );
        assert_eq!(
            Cell { i: 0, j: 0 }.poses_key("f"),
            "robosync/f/cell/0/0/pose/*"
        );
    }

    #[test]
    fn the_swap_keeps_the_grid_s_promise_and_a_fast_robot_is_refused() {
        let text = include_str!("../../../../scenarios/swap.toml").to_string();
        let source = robosync_scenario::Source::Toml { text };
        let mut s = robosync_scenario::resolve(&source, &[]).unwrap();
        check_reach(&s).unwrap();
        s.link.timeout_s = 2.0;
        let e = check_reach(&s).unwrap_err().to_string();
        assert!(e.contains("sensing_radius_m"), "{e}");
    }
}
