//! The physics robots as a 3D scene: one `foxglove.SceneUpdate` per recorded instant on
//! [`topics::PHYSICS_SCENE`](crate::topics::PHYSICS_SCENE), an entity per robot with its
//! chassis as a cube and its four wheels as cylinders turned by their hinge angles, so
//! Foxglove's 3D panel shows the bodies where the physics had them.
//!
//! [`write_scene_mcap`] writes such a recording (`physics.mcap` of a physics fleet's run
//! folder, beside `run.mcap`); [`read_scene_mcap`] reads one back.

use crate::mcap::{Recorder, RecordingError, WORLD_FRAME};
use crate::topics;
use serde_json::{json, Value};
use std::io::Cursor;

/// The shape of a four-wheeled base, m (in its own frame: x forward, y left, z up from the
/// floor).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyShape {
    /// The chassis box: length, width, height.
    pub chassis_m: [f64; 3],
    /// Height of the chassis box's centre above the floor.
    pub chassis_z_m: f64,
    /// Wheel centres at (±wheelbase/2, ±track/2).
    pub wheelbase_m: f64,
    /// Distance between the left and right wheels' centres.
    pub track_m: f64,
    /// Wheel radius (its centre's height too).
    pub wheel_radius_m: f64,
    /// Wheel width.
    pub wheel_width_m: f64,
}

impl BodyShape {
    /// Husarion's ROSbot 2.0 PRO as `python/robosync/physics/rosbot.xml` models it
    /// (docs/physics.md, *The model*).
    pub const ROSBOT: BodyShape = BodyShape {
        chassis_m: [0.197, 0.150, 0.080],
        chassis_z_m: 0.0425 + 0.02,
        wheelbase_m: 0.106,
        track_m: 0.192,
        wheel_radius_m: 0.0425,
        wheel_width_m: 0.036,
    };
}

/// One robot's body at an instant.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyPose {
    /// The robot's id (the entity's id).
    pub id: String,
    /// Position on the floor and yaw: x m, y m, yaw rad.
    pub pose: [f64; 3],
    /// Hinge angles of the front-left, front-right, rear-left and rear-right wheels, rad.
    pub wheels_rad: [f64; 4],
}

/// The JSON schema of `foxglove.SceneUpdate`, as far as these recordings use it (entities
/// with cubes and cylinders).
pub fn scene_update_schema() -> Value {
    let vec3 = json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quat = json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
        "w": {"type": "number"}}});
    let time = json!({"type": "object", "properties": {
        "sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    let color = json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"},
        "a": {"type": "number"}}});
    let pose = json!({"type": "object", "properties": {"position": vec3, "orientation": quat}});
    let cube = json!({"type": "object", "properties": {
        "pose": pose, "size": vec3, "color": color}});
    let cylinder = json!({"type": "object", "properties": {
        "pose": pose, "size": vec3, "bottom_scale": {"type": "number"},
        "top_scale": {"type": "number"}, "color": color}});
    let entity = json!({"type": "object", "properties": {
        "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": time, "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array"}, "arrows": {"type": "array"},
        "cubes": {"type": "array", "items": cube}, "spheres": {"type": "array"},
        "cylinders": {"type": "array", "items": cylinder}, "lines": {"type": "array"},
        "triangles": {"type": "array"}, "texts": {"type": "array"},
        "models": {"type": "array"}}});
    json!({"title": "foxglove.SceneUpdate", "type": "object", "properties": {
        "deletions": {"type": "array"}, "entities": {"type": "array", "items": entity}}})
}

/// The quaternion (x, y, z, w) of a rotation by `angle` about the unit axis `axis`.
fn quat(axis: [f64; 3], angle: f64) -> [f64; 4] {
    let (s, c) = (angle / 2.0).sin_cos();
    [axis[0] * s, axis[1] * s, axis[2] * s, c]
}

/// The Hamilton product `a ⊗ b` (first `b`, then `a`).
fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

fn pose_json(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": {"x": p[0], "y": p[1], "z": p[2]},
        "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}})
}

/// The `foxglove.SceneUpdate` of `bodies` at `stamp_ns` (frame `world`): per robot an
/// entity with the chassis cube and four wheel cylinders (axis along the body's y, turned by
/// the hinge angle). Each entity replaces the last one of its id.
pub fn scene_update_message(stamp_ns: u64, shape: &BodyShape, bodies: &[BodyPose]) -> Value {
    let stamp = json!({"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000});
    let entities: Vec<Value> = bodies
        .iter()
        .map(|b| {
            let [x, y, yaw] = b.pose;
            let (s, c) = yaw.sin_cos();
            let at = |bx: f64, by: f64, z: f64| [x + c * bx - s * by, y + s * bx + c * by, z];
            let q_yaw = quat([0.0, 0.0, 1.0], yaw);
            let cube = json!({"pose": pose_json(at(0.0, 0.0, shape.chassis_z_m), q_yaw),
                "size": {"x": shape.chassis_m[0], "y": shape.chassis_m[1], "z": shape.chassis_m[2]},
                "color": {"r": 0.85, "g": 0.2, "b": 0.15, "a": 1.0}});
            let (hx, hy) = (shape.wheelbase_m / 2.0, shape.track_m / 2.0);
            let places = [(hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)];
            // A cylinder's axis is its z: turned onto the body's y, spun about it, yawed.
            let to_y = quat([1.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
            let cylinders: Vec<Value> = places
                .iter()
                .zip(b.wheels_rad)
                .map(|(&(wx, wy), spin)| {
                    let q = mul(q_yaw, mul(quat([0.0, 1.0, 0.0], spin), to_y));
                    let d = 2.0 * shape.wheel_radius_m;
                    json!({"pose": pose_json(at(wx, wy, shape.wheel_radius_m), q),
                        "size": {"x": d, "y": d, "z": shape.wheel_width_m},
                        "bottom_scale": 1.0, "top_scale": 1.0,
                        "color": {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}})
                })
                .collect();
            json!({"timestamp": stamp, "frame_id": WORLD_FRAME, "id": b.id,
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
                "arrows": [], "cubes": [cube], "spheres": [], "cylinders": cylinders,
                "lines": [], "triangles": [], "texts": [], "models": []})
        })
        .collect();
    json!({"deletions": [], "entities": entities})
}

/// A recording of the scene: one `foxglove.SceneUpdate` per instant of `frames`
/// (`(stamp_ns, bodies)`), logged at the instant's time. Returns the MCAP bytes.
pub fn write_scene_mcap(
    shape: &BodyShape,
    frames: &[(u64, Vec<BodyPose>)],
) -> Result<Vec<u8>, RecordingError> {
    let mut rec = Recorder::new(Cursor::new(Vec::new()))?;
    let ch = rec.json_channel(
        topics::PHYSICS_SCENE,
        "foxglove.SceneUpdate",
        &scene_update_schema(),
    )?;
    for (t, bodies) in frames {
        rec.write_json(ch, *t, &scene_update_message(*t, shape, bodies))?;
    }
    Ok(rec.finish()?.into_inner())
}

/// The scene updates of a recording made by [`write_scene_mcap`]: `(log time ns, message)`.
pub fn read_scene_mcap(bytes: &[u8]) -> Result<Vec<(u64, Value)>, RecordingError> {
    let mut out = Vec::new();
    for m in ::mcap::MessageStream::new(bytes)? {
        let m = m?;
        if m.channel.topic == topics::PHYSICS_SCENE {
            out.push((m.log_time, serde_json::from_slice(&m.data)?));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let p = mul(mul(q, [v[0], v[1], v[2], 0.0]), [-q[0], -q[1], -q[2], q[3]]);
        [p[0], p[1], p[2]]
    }

    #[test]
    fn a_scene_holds_every_robot_with_its_chassis_and_wheels_and_reads_back() {
        let bodies = vec![
            BodyPose {
                id: "leader".into(),
                pose: [1.0, 2.0, std::f64::consts::FRAC_PI_2],
                wheels_rad: [0.0, 0.5, 1.0, 1.5],
            },
            BodyPose {
                id: "follower".into(),
                pose: [0.0, 0.0, 0.0],
                wheels_rad: [0.0; 4],
            },
        ];
        let bytes = write_scene_mcap(&BodyShape::ROSBOT, &[(5_000_000, bodies)]).unwrap();
        let back = read_scene_mcap(&bytes).unwrap();
        assert_eq!(back.len(), 1);
        let (t, msg) = &back[0];
        assert_eq!(*t, 5_000_000);
        let e = &msg["entities"];
        assert_eq!(e[0]["id"], "leader");
        assert_eq!(e[0]["cubes"].as_array().unwrap().len(), 1);
        assert_eq!(e[0]["cylinders"].as_array().unwrap().len(), 4);
        // Yawed by 90°, the front-left wheel (x +0.053, y +0.096) is at (1 − 0.096, 2 + 0.053).
        let fl = &e[0]["cylinders"][0]["pose"]["position"];
        let (x, y) = (fl["x"].as_f64().unwrap(), fl["y"].as_f64().unwrap());
        assert!(
            (x - 0.904).abs() < 1e-12 && (y - 2.053).abs() < 1e-12,
            "{fl}"
        );
        // Every wheel's axis (the cylinder's z) lies along the body's y, i.e. world −x here.
        for c in e[0]["cylinders"].as_array().unwrap() {
            let o = &c["pose"]["orientation"];
            let q = ["x", "y", "z", "w"].map(|k| o[k].as_f64().unwrap());
            let axis = rotate(q, [0.0, 0.0, 1.0]);
            assert!(
                (axis[0].abs() - 1.0).abs() < 1e-12 && axis[2].abs() < 1e-12,
                "{axis:?}"
            );
        }
        let cube = &e[1]["cubes"][0];
        assert!((cube["pose"]["position"]["z"].as_f64().unwrap() - 0.0625).abs() < 1e-12);
        assert_eq!(cube["size"]["x"], 0.197);
    }
}
