//! Unit tests of parsing, overrides, validation and fleets.

use crate::*;
use robosync_core::{ControlMode, Vec2};

fn invalid_fields(r: Result<Scenario, ScenarioError>) -> Vec<FieldError> {
    match r {
        Err(ScenarioError::Invalid(v)) => v,
        other => panic!("expected Invalid, got {other:?}"),
    }
}

fn with(sets: &[&str]) -> Result<Scenario, ScenarioError> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Preset("paper".into()), &sets)
}

#[test]
fn paper_preset_is_valid_and_round_trips_through_toml() {
    let p = Scenario::paper();
    p.validate().unwrap();
    assert_eq!(Scenario::from_toml(&p.to_toml().unwrap()).unwrap(), p);
}

#[test]
fn paper_preset_equals_the_shipped_file() {
    let text = include_str!("../../../scenarios/paper.toml");
    assert_eq!(Scenario::from_toml(text).unwrap(), Scenario::paper());
}

#[test]
fn set_overrides_nested_fields_and_list_entries() {
    let s = with(&[
        "link.period_s=0.05",
        "robots.1.theta_rad=3.0",
        "follower.mode=feedforward",
        "gains.follower.lambda1=4",
    ])
    .unwrap();
    assert_eq!(s.link.period_s, 0.05);
    assert_eq!(s.robots[1].theta_rad, 3.0);
    assert_eq!(s.follower.mode, ControlMode::Feedforward);
    assert_eq!(s.gains.follower.lambda1, 4.0);
}

#[test]
fn set_errors_say_what_is_wrong() {
    let e = with(&["robots.7.x_m=1"]).unwrap_err().to_string();
    assert!(e.contains("2 entries"), "{e}");
    let e = with(&["duration_s.x=1"]).unwrap_err().to_string();
    assert!(e.contains("not a table"), "{e}");
    let e = with(&["no_equals"]).unwrap_err().to_string();
    assert!(e.contains("dotted.key=value"), "{e}");
    let e = with(&["link.perod_s=0.1"]).unwrap_err().to_string();
    assert!(e.contains("link") && e.contains("perod_s"), "{e}");
    let e = with(&["duration_s=\"long\""]).unwrap_err().to_string();
    assert!(e.contains("duration_s"), "{e}");
}

#[test]
fn zero_xi_is_refused() {
    let f = invalid_fields(with(&["robots.1.xi0_mps=[0.0, 0.0]"]));
    assert_eq!(f[0].field, "robots[1].xi0_mps");
    assert!(f[0].allowed.contains("‖ξ(0)‖ ≠ 0"));
}

#[test]
fn gains_not_positive_definite_are_refused() {
    let f = invalid_fields(with(&["gains.leader.lambda2=[[1.0, 0.0], [0.0, -2.0]]"]));
    assert_eq!(f[0].field, "gains.leader.lambda2");
    assert!(f[0].allowed.contains("positive definite"));
    let f = invalid_fields(with(&["gains.follower.lambda1=-1"]));
    assert_eq!(f[0].field, "gains.follower.lambda1");
}

#[test]
fn period_must_be_a_multiple_of_the_step() {
    let f = invalid_fields(with(&["link.period_s=0.0155"]));
    assert_eq!(f[0].field, "link.period_s");
    assert!(f[0].allowed.contains("multiple"));
    assert!(with(&["link.period_s=0.001"]).is_ok());
}

#[test]
fn unknown_robot_in_an_edge_is_named() {
    let f = invalid_fields(with(&[
        "topology.kind=edges",
        "topology.edges=[[\"follower\", \"ghost\"]]",
    ]));
    assert_eq!(f[0].field, "topology.edges[0][1]");
    assert!(f[0].value.contains("ghost") && f[0].allowed.contains("leader, follower"));
}

#[test]
fn unreachable_follower_is_refused() {
    let f = invalid_fields(with(&["topology.kind=edges", "topology.edges=[]"]));
    assert_eq!(f[0].field, "topology.kind");
    assert!(f[0].allowed.contains("not reachable: follower"));
}

#[test]
fn slow_trajectory_is_refused() {
    let f = invalid_fields(with(&["alpha_mps=0.5"]));
    assert_eq!(f[0].field, "trajectory");
    assert!(f[0].value.contains("m/s at t ="));
}

#[test]
fn non_finite_numbers_are_refused() {
    let f = invalid_fields(with(&["robots.0.x_m=nan"]));
    assert_eq!(f[0].field, "robots[0].x_m");
    let f = invalid_fields(with(&["trajectory.amplitude_m=inf"]));
    assert_eq!(f[0].field, "trajectory.amplitude_m");
    let f = invalid_fields(with(&["duration_s=-inf"]));
    assert!(f.iter().any(|e| e.field == "duration_s"));
}

#[test]
fn leader_count_and_ids_are_checked() {
    let f = invalid_fields(with(&["robots.1.role=leader"]));
    assert!(f
        .iter()
        .any(|e| e.field == "robots[1].role" && e.allowed.contains("2 leaders")));
    let f = invalid_fields(with(&["robots.1.id=leader"]));
    assert!(f.iter().any(|e| e.field == "robots[1].id"));
}

#[test]
fn realism_values_are_checked_and_named() {
    assert!(!Scenario::paper().realism.is_on());
    let f = invalid_fields(with(&["realism.actuator_delay_s=0.0155"]));
    assert_eq!(f[0].field, "realism.actuator_delay_s");
    assert!(f[0].allowed.contains("whole multiple"), "{}", f[0].allowed);
    let f = invalid_fields(with(&["realism.slip_std=0.1"]));
    assert_eq!(f[0].field, "realism.slip_std");
    assert!(f[0].allowed.contains("realism.odometry = true"));
    let f = invalid_fields(with(&["realism.max_linear_mps=0.5"]));
    assert_eq!(f[0].field, "realism.max_linear_mps");
    assert!(f[0].allowed.contains("realism.limits = true"));
    let f = invalid_fields(with(&[
        "realism.limits=true",
        "realism.max_angular_radps=-1",
    ]));
    assert_eq!(f[0].field, "realism.max_angular_radps");
    let f = invalid_fields(with(&["realism.pose_noise_std_m=-0.1"]));
    assert_eq!(f[0].field, "realism.pose_noise_std_m");
    let f = invalid_fields(with(&[
        "realism.odometry=true",
        "realism.slip_bias=[0.0, 1.5]",
    ]));
    assert_eq!(f[0].field, "realism.slip_bias");
    let e = with(&["realism.slip=0.1"]).unwrap_err().to_string();
    assert!(e.contains("realism") && e.contains("slip"), "{e}");
    let s = with(&[
        "realism.limits=true",
        "realism.max_linear_mps=0.5",
        "realism.actuator_delay_s=0.02",
    ])
    .unwrap();
    assert!(s.realism.is_on());
    assert_eq!(s.realism.delay_steps(s.step_s), 20);
    let l = s.realism.command_limits().unwrap();
    assert_eq!(l.max_linear_mps, 0.5);
    assert_eq!(l.max_angular_radps, Limits::ROSBOT.max_angular_radps);
    // The table survives the TOML round trip.
    assert_eq!(Scenario::from_toml(&s.to_toml().unwrap()).unwrap(), s);
}

#[test]
fn missing_field_is_named() {
    let mut tree = Scenario::paper().to_value().unwrap();
    tree.as_table_mut().unwrap().remove("step_s");
    let e = Scenario::from_value(tree).unwrap_err().to_string();
    assert!(e.contains("step_s"), "{e}");
}

#[test]
fn the_channel_table_reads_into_the_link_s_parameters_and_refuses_unknown_keys() {
    let s = with(&["channel.seed=7", "channel.loss_probability=0.25"]).unwrap();
    assert_eq!(s.channel.seed, 7);
    assert_eq!(s.channel.model.loss_probability, 0.25);
    assert_eq!(s.channel.model.jitter_s, 0.0);
    // The preset round-trips through TOML with the table as it was.
    assert_eq!(Scenario::from_toml(&s.to_toml().unwrap()).unwrap(), s);
    let e = with(&["channel.loss_probabilty=0.25"])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("channel") && e.contains("loss_probabilty") && e.contains("loss_probability"),
        "{e}"
    );
    let e = with(&["channel.seed=-1"]).unwrap_err().to_string();
    assert!(e.contains("channel") && e.contains("seed"), "{e}");
}

#[test]
fn safety_is_off_in_the_paper_preset_and_a_set_turns_it_on_with_defaults() {
    assert!(Scenario::paper().safety.is_none());
    assert!(!Scenario::paper().to_toml().unwrap().contains("[safety]"));
    let s = with(&["safety.radius_m=0.4"]).unwrap();
    let c = s.safety.unwrap();
    assert_eq!(c.radius_m, 0.4);
    assert_eq!(
        c,
        SafetyConfig {
            radius_m: 0.4,
            ..SafetyConfig::default()
        }
    );
    assert_eq!(Scenario::from_toml(&s.to_toml().unwrap()).unwrap(), s);
}

#[test]
fn safety_values_are_checked_and_named() {
    let f = invalid_fields(with(&["safety.radius_m=-1"]));
    assert_eq!(f[0].field, "safety.radius_m");
    let f = invalid_fields(with(&[
        "safety.radius_m=0.5",
        "safety.sensing_radius_m=0.4",
    ]));
    assert_eq!(f[0].field, "safety.sensing_radius_m");
    assert!(f[0].allowed.contains("safety.radius_m"));
    let f = invalid_fields(with(&["safety.tie_break_rad=2"]));
    assert_eq!(f[0].field, "safety.tie_break_rad");
    let f = invalid_fields(with(&["safety.max_speed_mps=0"]));
    assert_eq!(f[0].field, "safety.max_speed_mps");
    let f = invalid_fields(with(&["safety.radius_m=0.3", "realism.limits=true"]));
    assert_eq!(f[0].field, "safety");
    // The paper's robots start at the origin: a boundary that excludes them names each one.
    let f = invalid_fields(with(&[
        "safety.boundary.min_m=[1.0, 1.0]",
        "safety.boundary.max_m=[5.0, 5.0]",
    ]));
    assert_eq!(f.len(), 2);
    assert!(f[0].field.starts_with("robots[0]"), "{f:?}");
    let f = invalid_fields(with(&[
        "safety.boundary.min_m=[0.0, 0.0]",
        "safety.boundary.max_m=[0.1, 5.0]",
    ]));
    assert_eq!(f[0].field, "safety.boundary");
    with(&[
        "safety.boundary.min_m=[-3.0, -3.0]",
        "safety.boundary.max_m=[3.0, 3.0]",
    ])
    .unwrap();
}

#[test]
fn a_generated_fleet_keeps_its_layout_as_the_formation_unless_told_otherwise() {
    let mut s = Scenario::paper();
    s.robots.truncate(1);
    s.fleet = Some(FleetGenerator {
        followers: 3,
        layout: Layout::Line,
        spacing_m: 0.5,
        theta_rad: 0.0,
        xi0_mps: [0.1, 0.1],
        formation: FleetFormation::Layout,
    });
    let mut flat = s.clone();
    s.expand_fleet().unwrap();
    assert_eq!(s.robots[2].offset_m, [-1.0, 0.0]);
    assert_eq!(s.robots[3].offset_m, [-1.5, 0.0]);
    flat.fleet.as_mut().unwrap().formation = FleetFormation::None;
    flat.expand_fleet().unwrap();
    assert!(flat.robots.iter().all(|r| r.offset_m == [0.0, 0.0]));
    // The default when a scenario file says nothing is the layout.
    let text = Scenario::paper().to_toml().unwrap().replacen(
        "[[robots]]",
        "[fleet]\nfollowers = 2\n\n[[robots]]",
        1,
    );
    let parsed = Scenario::from_toml(&text).unwrap();
    assert_eq!(parsed.fleet.unwrap().formation, FleetFormation::Layout);
    // A swap sends each follower to its start mirrored through the followers' centre.
    let mut swap = s.clone();
    swap.robots.truncate(1);
    swap.fleet = Some(FleetGenerator {
        followers: 4,
        layout: Layout::Ring,
        spacing_m: 0.5,
        theta_rad: 0.0,
        xi0_mps: [0.1, 0.1],
        formation: FleetFormation::Swap,
    });
    swap.expand_fleet().unwrap();
    for r in &swap.robots[1..] {
        let target = Vec2::from(r.offset_m);
        assert!((target + Vec2::new(r.x_m, r.y_m)).norm() < 1e-12, "{r:?}");
        // Facing the centre, ξ(0) along the heading with the norm of xi0_mps.
        let facing = Vec2::new(r.theta_rad.cos(), r.theta_rad.sin());
        let start = Vec2::new(r.x_m, r.y_m);
        assert!(
            (facing + start * (1.0 / start.norm())).norm() < 1e-12,
            "{r:?}"
        );
        assert!((Vec2::from(r.xi0_mps) - facing * 0.1f64.hypot(0.1)).norm() < 1e-12);
    }
}

#[test]
fn the_paper_prints_as_the_shipped_file_byte_for_byte() {
    assert_eq!(Scenario::paper().to_commented_toml().unwrap(), PAPER_TOML);
}

#[test]
fn a_commented_scenario_reads_back_as_itself_and_notes_the_paper_s_values() {
    let s = with(&[
        "link.cipher=aead",
        "gains.leader.lambda1=4",
        "topology.kind=chain",
    ])
    .unwrap();
    let text = s.to_commented_toml().unwrap();
    assert_eq!(Scenario::from_toml(&text).unwrap(), s);
    assert!(
        text.lines()
            .any(|l| l.starts_with("cipher = \"aead\" ") && l.ends_with("# paper: \"chaos\"")),
        "{text}"
    );
    assert!(
        text.contains("lambda2 = [[2.0, 0.0], [0.0, 2.0]]"),
        "{text}"
    );
}

const TEN_LINES: &str = r#"
name = "fleet10"
duration_s = 20.0

[link]
cipher = "aead"

[topology]
kind = "chain"

[fleet]
followers = 10
"#;

#[test]
fn the_ten_line_fleet_scenario_resolves_over_the_paper() {
    let s = resolve(
        &Source::Toml {
            text: TEN_LINES.into(),
        },
        &[],
    )
    .unwrap();
    assert_eq!(s.name, "fleet10");
    assert_eq!(s.description, "");
    assert_eq!(s.robots.len(), 11);
    assert_eq!(s.robots[0].id, "leader");
    assert_eq!(s.robots[10].id, "f10");
    assert_eq!(s.link.cipher, Mode::Aead);
    assert_eq!(s.link.period_s, Scenario::paper().link.period_s);
    assert_eq!(s.topology.kind, TopologyKind::Chain);
    assert_eq!(s.gains, Scenario::paper().gains);
    // The resolved text lists every robot and reads back as the same scenario.
    let full = s.to_commented_toml().unwrap();
    assert_eq!(full.matches("[[robots]]").count(), 11);
    assert_eq!(Scenario::from_toml(&full).unwrap(), s);
}

#[test]
fn a_fleet_made_by_set_replaces_inherited_followers_and_follows_listed_ones() {
    let sets = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let ids = |s: &Scenario| s.robots.iter().map(|r| r.id.clone()).collect::<Vec<_>>();
    // The preset's follower is inherited: ten followers means ten.
    let s = resolve(
        &Source::Preset("paper".into()),
        &sets(&["fleet.followers=10"]),
    )
    .unwrap();
    assert_eq!(s.robots.len(), 11);
    assert_eq!(ids(&s)[..3], ["leader", "f1", "f2"]);
    // A file that lists its robots keeps them; the fleet comes after them.
    let listed = Scenario::paper().to_toml().unwrap();
    let s = resolve(
        &Source::Toml { text: listed },
        &sets(&["fleet.followers=3"]),
    )
    .unwrap();
    assert_eq!(ids(&s), ["leader", "follower", "f1", "f2", "f3"]);
    // A --set on the robots themselves says they are meant: they stay.
    let s = resolve(
        &Source::Preset("paper".into()),
        &sets(&["robots.1.x_m=-0.5", "fleet.followers=2"]),
    )
    .unwrap();
    assert_eq!(ids(&s), ["leader", "follower", "f1", "f2"]);
}

#[test]
fn a_table_of_another_kind_starts_empty_and_unknown_fields_get_a_suggestion() {
    let text = "name = \"c\"\n[trajectory]\nkind = \"circle\"\nradius_m = 1.0\nangular_speed_radps = 0.2\n";
    let s = resolve(&Source::Toml { text: text.into() }, &[]).unwrap();
    assert!(matches!(
        s.trajectory,
        robosync_core::trajectory::TrajectoryKind::Circle { .. }
    ));
    let e = resolve(
        &Source::Toml {
            text: "name = \"x\"\n[link]\nperod_s = 0.1\n".into(),
        },
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("link") && e.contains("did you mean `period_s`?"),
        "{e}"
    );
    let e = resolve(
        &Source::Toml {
            text: "name = \"x\"\n[topology]\nkind = \"chian\"\n".into(),
        },
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("did you mean `chain`?"), "{e}");
    let e = resolve(
        &Source::Toml {
            text: "name = \"x\"\nextends = \"papr\"\n".into(),
        },
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("extends") && e.contains("neither a preset"),
        "{e}"
    );
}

#[test]
fn extends_names_a_file_relative_to_the_file_and_refuses_cycles() {
    let dir = std::env::temp_dir().join(format!("robosync-extends-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("base.toml"), TEN_LINES).unwrap();
    let child = "name = \"child\"\nextends = \"base.toml\"\n[topology]\nkind = \"ring\"\n";
    let path = dir.join("child.toml");
    let src = Source::File {
        path: path.clone(),
        text: child.into(),
    };
    let s = resolve(&src, &[]).unwrap();
    assert_eq!(s.name, "child");
    assert_eq!((s.robots.len(), s.link.cipher), (11, Mode::Aead));
    assert_eq!(s.topology.kind, TopologyKind::Ring);
    std::fs::write(dir.join("a.toml"), "name = \"a\"\nextends = \"b.toml\"\n").unwrap();
    std::fs::write(dir.join("b.toml"), "name = \"b\"\nextends = \"a.toml\"\n").unwrap();
    let src = Source::File {
        path: dir.join("a.toml"),
        text: "name = \"a\"\nextends = \"b.toml\"\n".into(),
    };
    let e = resolve(&src, &[]).unwrap_err().to_string();
    assert!(e.contains("extends itself"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_full_scenario_file_resolves_as_before() {
    let text = include_str!("../../../scenarios/rosbot.toml");
    let s = resolve(&Source::Toml { text: text.into() }, &[]).unwrap();
    let plain = Scenario::from_toml(text).unwrap();
    assert_eq!(s, plain);
}

#[test]
fn a_repeated_id_names_the_first_robot_that_has_it_and_validate_gives_the_graph() {
    let mut s = Scenario::paper();
    let mut extra = s.robots[1].clone();
    extra.id = "third".into();
    s.robots.push(extra.clone());
    extra.id = s.robots[1].id.clone();
    s.robots.push(extra);
    let e = s.validate().unwrap_err().to_string();
    assert!(
        e.contains("robots[3].id") && e.contains("robots[1] has it too"),
        "{e}"
    );
    assert!(!e.contains("robots[2].id"), "{e}");
    s.robots.pop();
    let g = s.validate_graph().unwrap();
    let built = s.graph().unwrap();
    for i in 0..s.robots.len() {
        assert_eq!(g.in_neighbors(i), built.in_neighbors(i));
    }
}

#[test]
fn a_settle_time_at_the_end_of_the_run_is_warned_of_with_a_value_that_leaves_samples() {
    let mut s = Scenario::paper();
    assert_eq!(s.settle_window_warning(s.duration_s), None);
    assert_eq!(s.settle_window_warning(s.last_recorded_s()), None);
    s.duration_s = 10.0;
    // A simulation samples t = 10 s; a fleet's records end one record period before.
    assert_eq!(s.settle_window_warning(s.duration_s), None);
    let w = s.settle_window_warning(s.last_recorded_s()).unwrap();
    assert!(
        w.contains("metrics.settle_s = 10 s") && w.contains("--set metrics.settle_s="),
        "{w}"
    );
    s.metrics.settle_s = 11.0;
    assert!(s.settle_window_warning(s.duration_s).is_some());
}

#[test]
fn a_wrong_type_or_a_misspelt_field_is_one_line_in_the_users_words() {
    let e = resolve(
        &Source::Preset("paper".into()),
        &["output.recorded_followers=-1".into()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("output.recorded_followers") && e.contains("expected a whole number ≥ 0"),
        "{e}"
    );
    assert!(!e.contains("usize") && !e.contains('\n'), "{e:?}");
    let e = resolve(&Source::Preset("paper".into()), &["duraton_s=3".into()])
        .unwrap_err()
        .to_string();
    assert!(!e.contains('\n'), "{e:?}");
    assert!(e.ends_with("`robots`; did you mean `duration_s`?"), "{e:?}");
}
