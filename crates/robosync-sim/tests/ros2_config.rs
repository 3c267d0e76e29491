//! The `[ros2]` table: off in the paper preset, validated like every other field.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_scenario::ScenarioError;
use robosync_scenario::{resolve, Source};

fn with(sets: &[&str]) -> Result<robosync_scenario::Scenario, ScenarioError> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    resolve(&Source::Preset("paper".into()), &sets)
}

#[test]
fn the_paper_preset_has_ros2_off_and_does_not_print_it() {
    let s = with(&[]).unwrap();
    assert!(!s.ros2.enabled);
    assert!(!s.to_toml().unwrap().contains("ros2"));
    let on = with(&["ros2.enabled=true", "ros2.namespace=\"/{id}\""]).unwrap();
    assert_eq!(on.ros2.namespace_of("follower"), "/follower");
    assert!(on.to_toml().unwrap().contains("[ros2]"));
}

#[test]
fn bad_ros2_settings_name_the_field_and_the_fix() {
    for (set, field) in [
        ("ros2.namespace=\"/bot-1\"", "ros2.namespace"),
        ("ros2.namespace=\"//x\"", "ros2.namespace"),
        ("ros2.command_period_s=0.5", "ros2.command_period_s"),
        ("ros2.command_period_s=0.0", "ros2.command_period_s"),
    ] {
        match with(&["ros2.enabled=true", set]) {
            Err(ScenarioError::Invalid(errs)) => {
                assert!(errs.iter().any(|e| e.field == field), "{set}: {errs:?}");
                let text = format!("{errs:?}");
                assert!(text.contains("e.g.") || text.contains("ROS name"), "{text}");
            }
            other => panic!("{set}: {other:?}"),
        }
    }
}
