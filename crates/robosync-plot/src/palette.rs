//! Colours used across robosync figures.
//!
//! The leader is red and the (first) follower blue, as in the paper's figures; the desired
//! trajectory is black and drawn dashed. Further followers take distinct colours from
//! [`FOLLOWERS`]: the Tableau family (without its red and grey) and four darker hues, twelve
//! in all, no two closer than [`MIN_DISTANCE`] in RGB and none that close to the leader's
//! red, the reference's black or the grey.
//!
//! **Beyond twelve followers** the colours repeat: follower 13 is blue again, follower 14
//! green, and so on (`follower(k) = FOLLOWERS[(k − 1) mod 12]`). Figures that draw many
//! followers should therefore draw at most twelve, or say that colours repeat.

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
pub const FOLLOWERS: [Rgb; 12] = [
    FOLLOWER,
    Rgb::new(44, 160, 44),   // green
    Rgb::new(255, 127, 14),  // orange
    Rgb::new(148, 103, 189), // purple
    Rgb::new(23, 190, 207),  // cyan
    Rgb::new(140, 86, 75),   // brown
    Rgb::new(227, 119, 194), // pink
    Rgb::new(188, 189, 34),  // olive
    Rgb::new(0, 0, 128),     // navy
    Rgb::new(0, 128, 128),   // teal
    Rgb::new(128, 0, 128),   // plum
    Rgb::new(0, 90, 50),     // dark green
];

/// The smallest RGB distance between two follower colours, and between a follower colour
/// and [`LEADER`], [`DESIRED`] or [`GREY`].
pub const MIN_DISTANCE: f64 = 50.0;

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
        let d = |a: Rgb, b: Rgb| {
            let sq = |x: u8, y: u8| (f64::from(x) - f64::from(y)).powi(2);
            (sq(a.r, b.r) + sq(a.g, b.g) + sq(a.b, b.b)).sqrt()
        };
        assert_eq!(FOLLOWERS.len(), 12);
        for (i, &a) in FOLLOWERS.iter().enumerate() {
            for other in [LEADER, DESIRED, GREY, Rgb::new(255, 255, 255)] {
                assert!(d(a, other) >= MIN_DISTANCE, "{a:?} vs {other:?}");
            }
            for &b in &FOLLOWERS[i + 1..] {
                assert!(d(a, b) >= MIN_DISTANCE, "{a:?} vs {b:?}");
            }
        }
        // Beyond twelve, the colours repeat.
        assert_eq!(follower(13), follower(1));
        assert_eq!(follower(24), follower(12));
    }
}
