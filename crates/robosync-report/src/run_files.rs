//! What a run folder holds and how its robots look, shared by the folder writer
//! ([`run_folder`](crate::run_folder)) and the run page ([`run_page`](crate::run_page)):
//! the file names, which robots the figures draw, and each robot's colour in every figure and
//! on the page.

use robosync_plot::{palette, Rgb};
use robosync_scenario::{Mode, Scenario};

/// The file name of the run page inside a run folder.
pub const RUN_PAGE: &str = "index.html";

/// The files every run folder contains, relative to it.
pub const RUN_FILES: &[&str] = &[
    "summary.json",
    "timeseries.csv",
    "states.png",
    "states.svg",
    "paths.png",
    "paths.svg",
    "errors.png",
    "errors.svg",
    RUN_PAGE,
];

/// The files a run with `link.cipher = "chaos"` adds.
pub const CIPHER_FILES: &[&str] = &["cipher.png", "cipher.svg"];

/// The files a run with `[safety]` adds.
pub const SAFETY_FILES: &[&str] = &["safety.png", "safety.svg"];

/// The files of this run's folder.
pub fn run_files(scenario: &Scenario) -> Vec<&'static str> {
    let mut v = RUN_FILES.to_vec();
    if scenario.link.cipher == Mode::Chaos {
        v.extend_from_slice(CIPHER_FILES);
    }
    if scenario.safety.is_some() {
        v.extend_from_slice(SAFETY_FILES);
    }
    v
}

/// The colour of robot `i` in every figure and on the run page: the leader's, then the
/// followers' palette in robot order.
pub(crate) fn color_of(scenario: &Scenario, i: usize) -> Rgb {
    let leader = scenario.leader_index();
    if i == leader {
        palette::LEADER
    } else {
        palette::follower(if i < leader { i + 1 } else { i })
    }
}

/// Followers drawn in the figures: a figure with thousands of curves shows nothing, so large
/// fleets draw the leader and the first [`MAX_PLOTTED_FOLLOWERS`] followers (every recorded
/// robot is in `timeseries.csv`, every robot in `summary.json`), and their titles say so.
pub const MAX_PLOTTED_FOLLOWERS: usize = 8;

pub(crate) fn plotted(scenario: &Scenario, i: usize) -> bool {
    let leader = scenario.leader_index();
    i == leader || (if i < leader { i + 1 } else { i }) <= MAX_PLOTTED_FOLLOWERS
}
