//! Property tests of the CDR codec: round trips for any values, and no panic on any bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use proptest::prelude::*;
use robosync_ros::{
    Clock, Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist,
    TwistWithCovariance, Vector3,
};

fn vec3() -> impl Strategy<Value = Vector3> {
    (any::<f64>(), any::<f64>(), any::<f64>()).prop_map(|(x, y, z)| Vector3 { x, y, z })
}

fn twist() -> impl Strategy<Value = Twist> {
    (vec3(), vec3()).prop_map(|(linear, angular)| Twist { linear, angular })
}

fn cov() -> impl Strategy<Value = [f64; 36]> {
    proptest::collection::vec(-1e3f64..1e3, 36).prop_map(|v| {
        let mut c = [0.0; 36];
        c.copy_from_slice(&v);
        c
    })
}

fn odometry() -> impl Strategy<Value = Odometry> {
    (
        (
            any::<i32>(),
            0u32..1_000_000_000,
            "[a-z_/]{0,20}",
            "\\PC{0,12}",
        ),
        (-1e4f64..1e4, -1e4f64..1e4, -1f64..1f64, -1f64..1f64),
        (cov(), twist(), cov()),
    )
        .prop_map(
            |((sec, nanosec, frame, child), (x, y, qz, qw), (pc, tw, tc))| Odometry {
                header: Header {
                    stamp: Time { sec, nanosec },
                    frame_id: frame,
                },
                child_frame_id: child.replace('\0', ""),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point { x, y, z: 0.0 },
                        orientation: Quaternion {
                            x: 0.0,
                            y: 0.0,
                            z: qz,
                            w: qw,
                        },
                    },
                    covariance: pc,
                },
                twist: TwistWithCovariance {
                    twist: tw,
                    covariance: tc,
                },
            },
        )
}

fn bits(t: &Twist) -> [u64; 6] {
    [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ]
    .map(f64::to_bits)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn twist_round_trips_bit_exactly(t in twist()) {
        let back = Twist::from_cdr(&t.to_cdr()).unwrap();
        prop_assert_eq!(bits(&back), bits(&t));
    }

    #[test]
    fn odometry_round_trips(o in odometry()) {
        let b = o.to_cdr();
        prop_assert_eq!(Odometry::from_cdr(&b).unwrap(), o);
    }

    #[test]
    fn any_bytes_decode_to_a_message_or_an_error(b in proptest::collection::vec(any::<u8>(), 0..900)) {
        let _ = Twist::from_cdr(&b);
        let _ = Odometry::from_cdr(&b);
        let _ = Clock::from_cdr(&b);
    }

    #[test]
    fn clock_round_trips(sec in any::<i32>(), nanosec in 0u32..1_000_000_000) {
        let c = Clock { clock: Time { sec, nanosec } };
        let b = c.to_cdr();
        prop_assert_eq!(b.len(), 12);
        prop_assert_eq!(Clock::from_cdr(&b).unwrap(), c);
    }

    #[test]
    fn mutated_and_cut_odometry_never_panics(o in odometry(), at in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()) {
        let b = o.to_cdr();
        let n = cut.index(b.len() + 1);
        let r = Odometry::from_cdr(&b[..n]);
        // Every field is needed: a message cut by more than the padding allowance is refused.
        if n + 3 < b.len() {
            prop_assert!(r.is_err());
        }
        let mut m = b;
        let i = at.index(m.len());
        m[i] = byte;
        let _ = Odometry::from_cdr(&m);
    }
}
