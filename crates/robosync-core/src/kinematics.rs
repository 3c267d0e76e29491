//! Unicycle kinematics on R² × S¹ and the differential-drive wheel model.

use crate::geometry::{Heading, Vec2};

/// Body velocity command of a unicycle: forward speed ν and turn rate ω.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Forward speed ν along the heading, m/s.
    pub linear_mps: f64,
    /// Turn rate ω, rad/s (counter-clockwise positive).
    pub angular_radps: f64,
}

/// Time derivative of the unicycle pose: `ṗ = ν r` (5a); `ṙ = ω S r` (5b) is `θ̇ = ω`.
#[inline]
pub fn unicycle_velocity(heading: Heading, twist: Twist) -> Vec2 {
    heading.vector() * twist.linear_mps
}

/// Angular speeds of the two wheels, rad/s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelSpeeds {
    /// Left wheel, rad/s.
    pub left_radps: f64,
    /// Right wheel, rad/s.
    pub right_radps: f64,
}

/// A differential-drive base (docs/design.md, erratum E1: `ν = r(ω_R+ω_L)/2`, `ω = r(ω_R−ω_L)/ℓ`).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DiffDrive {
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Distance between the wheels ℓ, m.
    pub wheel_separation_m: f64,
    /// Largest wheel angular speed |ω_L|, |ω_R|, rad/s (`f64::INFINITY` for none).
    pub max_wheel_speed_radps: f64,
}

impl DiffDrive {
    /// ROSbot 2.0 PRO: wheel radius 42.5 mm, separation 192 mm (the paper's Table 1), no limit.
    pub const ROSBOT_2_PRO: DiffDrive = DiffDrive {
        wheel_radius_m: 0.0425,
        wheel_separation_m: 0.192,
        max_wheel_speed_radps: f64::INFINITY,
    };

    /// Wheel speeds that produce `twist`: `ω_R = (ν + ωℓ/2)/r`, `ω_L = (ν − ωℓ/2)/r`.
    pub fn wheels_from_twist(&self, twist: Twist) -> WheelSpeeds {
        let half_turn = twist.angular_radps * self.wheel_separation_m / 2.0;
        WheelSpeeds {
            left_radps: (twist.linear_mps - half_turn) / self.wheel_radius_m,
            right_radps: (twist.linear_mps + half_turn) / self.wheel_radius_m,
        }
    }

    /// The twist that wheel speeds produce (E1).
    pub fn twist_from_wheels(&self, w: WheelSpeeds) -> Twist {
        Twist {
            linear_mps: self.wheel_radius_m * (w.right_radps + w.left_radps) / 2.0,
            angular_radps: self.wheel_radius_m * (w.right_radps - w.left_radps)
                / self.wheel_separation_m,
        }
    }

    /// Scales both wheel speeds by one factor so that neither exceeds the limit, which keeps
    /// the path's curvature ω/ν. Returns the (possibly) scaled speeds and whether it clipped.
    pub fn limit_wheels(&self, w: WheelSpeeds) -> (WheelSpeeds, bool) {
        let peak = w.left_radps.abs().max(w.right_radps.abs());
        if peak <= self.max_wheel_speed_radps || !self.max_wheel_speed_radps.is_finite() {
            return (w, false);
        }
        let k = self.max_wheel_speed_radps / peak;
        (
            WheelSpeeds {
                left_radps: w.left_radps * k,
                right_radps: w.right_radps * k,
            },
            true,
        )
    }

    /// The twist after the wheel-speed limit is applied, and whether it clipped.
    pub fn limit_twist(&self, twist: Twist) -> (Twist, bool) {
        let (w, clipped) = self.limit_wheels(self.wheels_from_twist(twist));
        if clipped {
            (self.twist_from_wheels(w), true)
        } else {
            (twist, false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn wheel_conversion_round_trips(v in -2.0f64..2.0, w in -10.0f64..10.0) {
            let d = DiffDrive::ROSBOT_2_PRO;
            let t = d.twist_from_wheels(d.wheels_from_twist(Twist { linear_mps: v, angular_radps: w }));
            prop_assert!((t.linear_mps - v).abs() <= 1e-12 * (1.0 + v.abs()));
            prop_assert!((t.angular_radps - w).abs() <= 1e-12 * (1.0 + w.abs()));
        }

        #[test]
        fn limit_keeps_wheels_inside_and_curvature(v in -2.0f64..2.0, w in -10.0f64..10.0) {
            let d = DiffDrive { max_wheel_speed_radps: 20.0, ..DiffDrive::ROSBOT_2_PRO };
            let (t, _) = d.limit_twist(Twist { linear_mps: v, angular_radps: w });
            let ws = d.wheels_from_twist(t);
            prop_assert!(ws.left_radps.abs() <= 20.0 + 1e-9 && ws.right_radps.abs() <= 20.0 + 1e-9);
            // Same curvature: ν'ω = νω'.
            prop_assert!((t.linear_mps * w - v * t.angular_radps).abs() < 1e-9);
        }
    }

    #[test]
    fn e1_units_for_rosbot() {
        // Both wheels at 10 rad/s: ν = r·10 = 0.425 m/s, no turn.
        let d = DiffDrive::ROSBOT_2_PRO;
        let t = d.twist_from_wheels(WheelSpeeds {
            left_radps: 10.0,
            right_radps: 10.0,
        });
        assert!((t.linear_mps - 0.425).abs() < 1e-15 && t.angular_radps == 0.0);
        // Opposite wheels: ω = r(ω_R − ω_L)/ℓ = 0.0425·20/0.192.
        let t = d.twist_from_wheels(WheelSpeeds {
            left_radps: -10.0,
            right_radps: 10.0,
        });
        assert!((t.angular_radps - 0.0425 * 20.0 / 0.192).abs() < 1e-12 && t.linear_mps == 0.0);
    }
}
