//! Every rule of the validator, walked one by one: each names its leaf field, and no message
//! carries a Rust debug dump.

use crate::*;

/// `(--set arguments, the field the problem must name)`, one or more per rule of
/// `validate.rs`, `graph.rs` and the fleet generator.
const RULES: &[(&[&str], &str)] = &[
    (&["name=\"a/b\""], "name"),
    (&["duration_s=-1"], "duration_s"),
    (&["step_s=0"], "step_s"),
    (&["alpha_mps=0"], "alpha_mps"),
    (&["link.period_s=0.0155"], "link.period_s"),
    (&["output.record_period_s=0.0155"], "output.record_period_s"),
    (&["metrics.settle_s=60"], "metrics.settle_s"),
    (&["link.key.x_a=[1.0, nan]"], "link.key.x_a[1]"),
    (&["link.key.amplitude=0"], "link.key.amplitude"),
    (&["link.key.b=1.5"], "link.key.b"),
    (&["link.timeout_s=0.01"], "link.timeout_s"),
    (&["link.replay_window=100"], "link.replay_window"),
    (&["link.rekey_s=0.001"], "link.rekey_s"),
    (&["link.restarts=[{ robot = \"ghost\", t_s = 1.0 }]"], "link.restarts[0].robot"),
    (&["link.restarts=[{ robot = \"leader\", t_s = -1.0 }]"], "link.restarts[0].t_s"),
    (
        &["link.overrides=[{ from = \"ghost\", to = \"follower\", cipher = \"aead\" }]"],
        "link.overrides[0].from",
    ),
    (&["link.wrong_key_relative=0"], "link.wrong_key_relative"),
    (&["channel.loss_probability=2"], "channel.loss_probability"),
    (&["formation.spin_radps=inf"], "formation.spin_radps"),
    (&["formation.growth_per_s=-1"], "formation.growth_per_s"),
    (&["realism.max_linear_mps=0.5"], "realism.max_linear_mps"),
    (&["realism.limits=true", "realism.max_angular_radps=-1"], "realism.max_angular_radps"),
    (&["realism.slip_std=0.1"], "realism.slip_std"),
    (&["realism.odometry=true", "realism.slip_std=2"], "realism.slip_std"),
    (&["realism.odometry=true", "realism.slip_bias=[0.0, 1.5]"], "realism.slip_bias"),
    (&["realism.pose_noise_std_m=-0.1"], "realism.pose_noise_std_m"),
    (&["realism.heading_noise_std_rad=4"], "realism.heading_noise_std_rad"),
    (&["realism.actuator_delay_s=0.0155"], "realism.actuator_delay_s"),
    (&["robot_model.wheel_radius_m=0"], "robot_model.wheel_radius_m"),
    (&["robot_model.wheel_separation_m=0"], "robot_model.wheel_separation_m"),
    (&["robot_model.max_wheel_speed_radps=-1"], "robot_model.max_wheel_speed_radps"),
    (&["gains.leader.lambda1=-5"], "gains.leader.lambda1"),
    (&["gains.follower.lambda3=[[1.0, 0.0], [0.0, -2.0]]"], "gains.follower.lambda3"),
    (&["trajectory.amplitude_m=inf"], "trajectory.amplitude_m"),
    (&["robots.0.role=follower"], "robots"),
    (&["robots.1.role=leader"], "robots[1].role"),
    (&["robots=[{ id = \"leader\", role = \"leader\", x_m = 0.0, y_m = 0.0, theta_rad = 0.0, xi0_mps = [0.1, 0.1] }]"], "robots"),
    (&["robots.1.id=\" \""], "robots[1].id"),
    (&["robots.1.id=leader"], "robots[1].id"),
    (&["robots.0.theta_rad=nan"], "robots[0].theta_rad"),
    (&["robots.1.xi0_mps=[0.0, 0.0]"], "robots[1].xi0_mps"),
    (&["robots.0.offset_m=[1.0, 0.0]"], "robots[0].offset_m"),
    (
        &["robots.1.gains={ lambda1 = -1.0, lambda2 = [[2.0, 0.0], [0.0, 2.0]], lambda3 = [[3.0, 0.0], [0.0, 3.0]] }"],
        "robots[1].gains.lambda1",
    ),
    (&["robots.1.wrong_key_relative=0"], "robots[1].wrong_key_relative"),
    (&["topology.kind=k_nearest"], "topology.k"),
    (&["topology.kind=k_nearest", "topology.k=5"], "topology.k"),
    (&["topology.k=1"], "topology.k"),
    (&["topology.edges=[[\"follower\", \"leader\"]]"], "topology.edges"),
    (&["ros2.command_period_s=1"], "ros2.command_period_s"),
    (&["ros2.namespace=\"bad name\""], "ros2.namespace"),
    (&["plant.friction=0"], "plant.friction"),
    (&["plant.kind=\"mujoco\""], "ros2.namespace"),
    (&["topology.kind=edges", "topology.edges=[[\"follower\", \"ghost\"]]"], "topology.edges[0][1]"),
    (&["topology.kind=edges", "topology.edges=[[\"leader\", \"follower\"]]"], "topology.edges[0]"),
    (&["topology.kind=edges", "topology.edges=[[\"follower\", \"follower\"]]"], "topology.edges"),
    (&["topology.pinned=[\"ghost\"]"], "topology.pinned[0]"),
    (&["topology.kind=edges", "topology.edges=[]"], "topology.kind"),
    (&["alpha_mps=0.5"], "trajectory"),
    (&["fleet.followers=0"], "fleet.followers"),
    (&["fleet.followers=2", "fleet.spacing_m=0"], "fleet.spacing_m"),
    (&["safety.radius_m=0"], "safety.radius_m"),
    (&["safety.gain_per_s=0"], "safety.gain_per_s"),
    (&["safety.look_ahead_m=0"], "safety.look_ahead_m"),
    (&["safety.sensing_radius_m=0.1"], "safety.sensing_radius_m"),
    (&["safety.max_speed_mps=0"], "safety.max_speed_mps"),
    (&["safety.tie_break_rad=2"], "safety.tie_break_rad"),
    (&["safety.radius_m=0.3", "realism.limits=true"], "safety"),
    (
        &["safety.boundary.min_m=[0.0, 0.0]", "safety.boundary.max_m=[0.1, 5.0]"],
        "safety.boundary",
    ),
    (
        &["safety.boundary.min_m=[5.0, 5.0]", "safety.boundary.max_m=[8.0, 8.0]"],
        "robots[0] (leader)",
    ),
];

/// Words of a Rust debug dump of the schema's types.
const DEBUG_WORDS: &[&str] = &["Gains", "Mat2", "KeyFields", "Some(", "None", "{ ", "\\\""];

#[test]
fn every_rule_names_its_leaf_field_without_debug_dumps() {
    for (sets, field) in RULES {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let e = match resolve(&Source::Preset("paper".into()), &sets) {
            Err(ScenarioError::Invalid(v)) => v,
            other => panic!("{sets:?}: expected an invalid scenario, got {other:?}"),
        };
        assert!(
            e.iter().any(|f| f.field == *field),
            "{sets:?}: no problem names {field}: {e:#?}"
        );
        for f in &e {
            let text = f.to_string();
            assert!(text.starts_with(&format!("{} = ", f.field)), "{text}");
            for w in DEBUG_WORDS {
                assert!(!text.contains(w), "{sets:?}: {w:?} in {text}");
            }
        }
    }
}

#[test]
fn the_issue_s_gain_message_reads_as_asked() {
    let e = resolve(
        &Source::Preset("paper".into()),
        &["gains.leader.lambda1=-5".to_string()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(
            "gains.leader.lambda1 = -5: allowed is a finite number > 0 (the paper uses 2.5)"
        ),
        "{e}"
    );
}

/// A rule added to the validator without a case here fails this test: the cases must be at
/// least as many as the places in the source that report a problem.
#[test]
fn the_walk_has_a_case_for_every_place_that_reports() {
    let validate = include_str!("validate.rs");
    let places = validate.matches("p.push(").count()
        + validate.matches("p.add(").count()
        + validate.matches("                push(\n").count()
        + include_str!("graph.rs").matches("FieldError {").count()
        + include_str!("presets.rs")
            .matches("return Err(bad(")
            .count();
    assert!(
        RULES.len() >= places,
        "{} cases for {places} places that report a problem",
        RULES.len()
    );
}

#[test]
fn validating_like_a_checked_scenario_gives_the_same_verdict() {
    let source = Source::Preset("paper".into());
    let base = resolve(&source, &[]).unwrap();
    let mut cases: Vec<Vec<String>> = RULES
        .iter()
        .map(|(sets, _)| sets.iter().map(|s| s.to_string()).collect())
        .collect();
    // Valid ones, sharing the base's trajectory and key or not.
    for s in [
        "gains.follower.lambda1=3",
        "link.period_s=0.05",
        "duration_s=20",
        "link.key.b=-0.4",
        "link.key.b=1.5",
        "trajectory.w1_radps=0.2",
    ] {
        cases.push(vec![s.to_string()]);
    }
    for sets in cases {
        let plain = resolve(&source, &sets).map_err(|e| e.to_string());
        let like = resolve_like(&source, &sets, &base).map_err(|e| e.to_string());
        assert_eq!(plain, like, "{sets:?}");
    }
}
