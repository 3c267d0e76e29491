//! Colours used across robosync figures.
//!
//! The leader is red and the (first) follower blue, as in the paper's figures; the desired
//! trajectory is black and drawn dashed. Further followers take distinct colours from
//! [`FOLLOWERS`], chosen from the Okabe–Ito / Tableau families to stay apart for colour-blind
//! readers and in greyscale print.

use crate::Rgb;

/// The leader robot.
pub const LEADER: Rgb = Rgb::new(214, 39, 40);
/// The follower robot (follower 1 when there are several).
pub const FOLLOWER: Rgb = Rgb::new(31, 119, 180);
/// The desired (reference) trajectory; draw it with [`Style::Dashed`](crate::Style::Dashed).
pub const DESIRED: Rgb = Rgb::new(0, 0, 0);
/// Neutral grey for auxiliary lines and graph nodes.
pub const GREY: Rgb = Rgb::new(110, 110, 110);

/// Distinct follower colours; `FOLLOWERS[0]` is [`FOLLOWER`]. None of them is red.
pub const FOLLOWERS: [Rgb; 8] = [
    FOLLOWER,
    Rgb::new(44, 160, 44),   // green
    Rgb::new(255, 127, 14),  // orange
    Rgb::new(148, 103, 189), // purple
    Rgb::new(23, 190, 207),  // cyan
    Rgb::new(140, 86, 75),   // brown
    Rgb::new(227, 119, 194), // pink
    Rgb::new(188, 189, 34),  // olive
];

/// Colour of follower `index`, counted from 1 (follower 1 is blue); wraps around after
/// [`FOLLOWERS`]`.len()` followers. Index 0 is treated as 1.
pub fn follower(index: usize) -> Rgb {
    FOLLOWERS[index.saturating_sub(1) % FOLLOWERS.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follower_one_is_blue_and_colours_are_distinct() {
        assert_eq!(follower(1), FOLLOWER);
        assert_eq!(follower(2), FOLLOWERS[1]);
        assert_eq!(follower(FOLLOWERS.len() + 1), FOLLOWER);
        for (i, a) in FOLLOWERS.iter().enumerate() {
            assert_ne!(*a, LEADER);
            assert_ne!(*a, DESIRED);
            for b in &FOLLOWERS[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }
}
