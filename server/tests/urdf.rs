//! The URDF of both machines, read back by independent readers: `urdf-rs` parses it, ROS's
//! urdfdom (`check_urdf`, Debian `liburdfdom-tools`) checks it, and its own joint origins
//! give the DH frames (`DhChain::frames`) to 1e-9 m at random joint angles; every mesh it
//! names is a GLB the `gltf` crate reads; the server serves the same document and meshes.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::machine::{Arm, Machine};
use hydrotwin::machines;
use nalgebra::{Isometry3, IsometryMatrix3, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

mod common;

const MACHINES: [&str; 2] = ["excavator-cat215", "feller-buncher-cat325"];

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydrotwin-urdf-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A URDF origin as an isometry (`R = Rz(y)·Ry(p)·Rx(r)`).
fn pose(origin: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *origin.xyz;
    let [r, p, w] = *origin.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, w),
    )
}

/// `DhChain::frames` of the machine's arm at `q`: each Cᵢ's origin and rotation in C0.
fn dh_frames(machine: &Machine, q: &[f64]) -> Vec<(Vector3<f64>, UnitQuaternion<f64>)> {
    let frames: Vec<IsometryMatrix3<f64>> = match &machine.arm {
        Arm::Excavator(a) => a.chain().frames(&q.try_into().unwrap()).to_vec(),
        Arm::FellerBuncher(a) => a.chain().frames(&q.try_into().unwrap()).to_vec(),
    };
    frames
        .iter()
        .map(|f| {
            (
                f.translation.vector,
                UnitQuaternion::from_rotation_matrix(&f.rotation),
            )
        })
        .collect()
}

/// The joint whose parent is `link`.
fn joint_from<'a>(robot: &'a urdf_rs::Robot, link: &str) -> Option<&'a urdf_rs::Joint> {
    robot.joints.iter().find(|j| j.parent.link == link)
}

/// A small deterministic generator for the joint angles.
struct Random(u64);

impl Random {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn the_urdf_is_the_kinematics_and_urdfdom_reads_it() {
    let mut random = Random(0x5eed);
    for id in MACHINES {
        let machine = machines::load(id).unwrap();
        let dir = temp_dir(id);
        let out = dir.join("robot.urdf");
        let run = common::run(
            env!("CARGO_BIN_EXE_hydrotwin"),
            &[
                "export",
                "urdf",
                "--machine",
                id,
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert_eq!(run.code, 0, "{} {}", run.text, run.stderr);
        assert_eq!(run.stdout["urdf"], out.display().to_string());
        let robot = urdf_rs::read_file(&out).unwrap();
        assert_eq!(robot.name, id);

        // One tree: ground → undercarriage → the joints' links in order → tool.
        let mut link = "ground".to_owned();
        let mut chain = Vec::new();
        while let Some(joint) = joint_from(&robot, &link) {
            chain.push(joint);
            link = joint.child.link.clone();
        }
        assert_eq!(link, "tool", "{id}: the chain ends at the tool");
        assert_eq!(chain.len(), machine.dof() + 2, "{id}");
        assert_eq!(
            robot.joints.len(),
            chain.len(),
            "{id}: no joint off the chain"
        );
        assert_eq!(robot.links.len(), chain.len() + 1, "{id}");
        let moving = &chain[1..=machine.dof()];
        for (joint, spec) in moving.iter().zip(&machine.joints) {
            assert_eq!(joint.child.link, spec.name);
            assert_eq!(*joint.axis.xyz, [0.0, 0.0, 1.0]);
            assert_eq!(
                joint.limit.velocity, spec.max_rate_rad_per_s,
                "{}",
                joint.name
            );
            assert!(
                joint.limit.effort > 1e3,
                "{}: effort {}",
                joint.name,
                joint.limit.effort
            );
            if spec.limit.continuous {
                assert!(matches!(joint.joint_type, urdf_rs::JointType::Continuous));
            } else {
                assert!(matches!(joint.joint_type, urdf_rs::JointType::Revolute));
                assert_eq!(
                    (joint.limit.lower, joint.limit.upper),
                    (spec.limit.min_rad, spec.limit.max_rad)
                );
            }
        }
        // Each body's mass is the machine file's.
        for (i, body) in machine.links.iter().enumerate() {
            let urdf_link = robot
                .links
                .iter()
                .find(|l| l.name == machine.joints[i].name)
                .unwrap();
            assert_eq!(urdf_link.inertial.mass.value, body.mass_kg);
        }

        // FK from the URDF's own origins: Cᵢ (in C0) is where joint i + 1 (or the tool)
        // sits, after the joints' rotations.
        for _ in 0..50 {
            let q: Vec<f64> = machine
                .joints
                .iter()
                .map(|j| {
                    let (lo, hi) = if j.limit.continuous {
                        (-std::f64::consts::PI, std::f64::consts::PI)
                    } else {
                        (j.limit.min_rad, j.limit.max_rad)
                    };
                    lo + (hi - lo) * random.unit()
                })
                .collect();
            let expected = dh_frames(&machine, &q);
            let mut at = Isometry3::identity(); // C0: the undercarriage's frame
            for (i, joint) in moving.iter().enumerate() {
                at = at
                    * pose(&joint.origin)
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]);
                let next = chain[i + 2];
                let frame = at * pose(&next.origin);
                let error = (frame.translation.vector - expected[i].0).norm();
                assert!(error < 1e-9, "{id}: C{} off by {error} m at {q:?}", i + 1);
                let turn = frame.rotation.angle_to(&expected[i].1);
                assert!(
                    turn < 1e-9,
                    "{id}: C{} turned by {turn} rad at {q:?}",
                    i + 1
                );
            }
        }

        // Every mesh it names is beside it, a GLB with geometry.
        let mut named = 0;
        for link in &robot.links {
            for visual in &link.visual {
                let urdf_rs::Geometry::Mesh { filename, .. } = &visual.geometry else {
                    panic!("{}: a mesh", link.name)
                };
                let bytes = std::fs::read(dir.join(filename)).unwrap();
                let glb = gltf::Gltf::from_slice(&bytes).unwrap();
                assert!(glb.meshes().count() == 1, "{filename}");
                named += 1;
            }
        }
        assert!(named >= machine.dof(), "{id}: {named} meshes");

        check_urdf(&out);
    }
}

/// `/tf` poses the URDF's tree: its links are the URDF's, parent and child as its joints say,
/// and its poses compose to the DH frames (`DhChain::frames`) to 1e-9 m.
#[test]
fn tf_poses_the_urdfs_own_tree() {
    let mut random = Random(0x7f);
    for id in MACHINES {
        let machine = machines::load(id).unwrap();
        let model = hydrotwin::scene::Model::build(&machine);
        let robot = urdf_rs::read_from_string(
            &hydrotwin::scene::urdf::urdf(&machine, &model, "meshes/").xml,
        )
        .unwrap();
        let mut link = "ground".to_owned();
        let mut chain = Vec::new();
        while let Some(joint) = joint_from(&robot, &link) {
            chain.push(joint);
            link = joint.child.link.clone();
        }
        let frames = hydrotwin::scene::urdf::Frames::of(&machine);
        for _ in 0..20 {
            let q: Vec<f64> = machine
                .joints
                .iter()
                .map(|_| random.unit() * 2.0 - 1.0)
                .collect();
            let poses = frames.poses(&q, None);
            assert_eq!(poses.len(), chain.len(), "{id}");
            for (pose, joint) in poses.iter().zip(&chain) {
                assert_eq!(
                    (pose.parent, pose.child),
                    (joint.parent.link.as_str(), joint.child.link.as_str())
                );
            }
            let expected = dh_frames(&machine, &q);
            // From C0 (the undercarriage) through every joint to the tool: Cₙ.
            let tool = poses[1..]
                .iter()
                .fold(Isometry3::identity(), |at, pose| at * pose.pose);
            let error = (tool.translation.vector - expected[machine.dof() - 1].0).norm();
            assert!(error < 1e-9, "{id}: /tf's tool off by {error} m");
            let turn = tool.rotation.angle_to(&expected[machine.dof() - 1].1);
            assert!(turn < 1e-9, "{id}: /tf's tool turned by {turn} rad");
        }
    }
}

/// urdfdom's own reader accepts it, with `ground` as the root.
fn check_urdf(path: &Path) {
    match std::process::Command::new("check_urdf").arg(path).output() {
        Ok(output) => {
            let text = String::from_utf8_lossy(&output.stdout);
            assert!(
                output.status.success(),
                "check_urdf: {text}{}",
                String::from_utf8_lossy(&output.stderr)
            );
            assert!(text.contains("root Link: ground"), "{text}");
            assert!(text.contains("tool"), "{text}");
        }
        Err(e) if std::env::var_os("CI").is_some() => {
            panic!("check_urdf (Debian liburdfdom-tools) is needed in CI: {e}")
        }
        Err(e) => eprintln!("check_urdf not run: {e} (install liburdfdom-tools)"),
    }
}

#[tokio::test]
async fn the_server_serves_the_urdf_and_its_meshes() {
    let server = hydrotwin::serve::start(hydrotwin::serve::ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: Vec::new(),
        ..hydrotwin::serve::ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    for id in MACHINES {
        let machine = machines::load(id).unwrap();
        let model = hydrotwin::scene::Model::build(&machine);
        let expected = hydrotwin::scene::urdf::urdf(&machine, &model, "meshes/");
        let served = common::http(
            addr,
            "GET",
            &format!("/api/machines/{id}/robot.urdf"),
            "",
            "",
        )
        .await;
        assert_eq!(served.status, 200);
        assert!(
            served.headers.contains("application/xml"),
            "{}",
            served.headers
        );
        assert_eq!(String::from_utf8_lossy(&served.body), expected.xml);
        for (name, glb) in &expected.meshes {
            let mesh = common::http(
                addr,
                "GET",
                &format!("/api/machines/{id}/meshes/{name}"),
                "",
                "",
            )
            .await;
            assert_eq!(mesh.status, 200, "{name}");
            assert_eq!(&mesh.body, glb, "{name}");
        }
        for bad in ["..%2Frobot.urdf", "boom", "nothing.glb"] {
            let refused = common::http(
                addr,
                "GET",
                &format!("/api/machines/{id}/meshes/{bad}"),
                "",
                "",
            )
            .await;
            assert_eq!(refused.status, 404, "{bad}");
        }
    }
    let unknown = common::http(addr, "GET", "/api/machines/bulldozer/robot.urdf", "", "").await;
    assert_eq!(unknown.status, 404);
}

/// The next text message whose op is `op`.
async fn next_op(socket: &mut common::Socket, op: &str) -> serde_json::Value {
    loop {
        let m = common::next_text(socket).await;
        if m["op"] == op {
            return m;
        }
    }
}

/// Issue 20 item 2: a client finds the session's robot description where Foxglove's 3D panel
/// and ROS tools look for it, the read-only parameter `/robot_description`: the machine's
/// URDF, whose meshes are URLs on the server the client reached, each a GLB it can fetch.
#[tokio::test]
async fn a_session_s_robot_description_is_a_parameter_with_meshes_at_urls() {
    use futures_util::SinkExt as _;
    use hydrotwin::serve::spec::SessionSpec;
    use tokio_tungstenite::tungstenite::Message;
    let server = hydrotwin::serve::start(hydrotwin::serve::ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: vec![SessionSpec::sim(Some("excavator-cat215"), None)],
        ..hydrotwin::serve::ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let mut socket = common::connect(addr, None).await;
    let ask = |names: serde_json::Value, id: &str| {
        Message::Text(
            serde_json::json!({"op": "getParameters", "parameterNames": names, "id": id})
                .to_string()
                .into(),
        )
    };
    socket
        .send(ask(serde_json::json!(["/robot_description"]), "urdf"))
        .await
        .unwrap();
    let answer = next_op(&mut socket, "parameterValues").await;
    assert_eq!(answer["id"], "urdf");
    let parameters = answer["parameters"].as_array().unwrap();
    assert_eq!(parameters.len(), 1, "{answer}");
    assert_eq!(parameters[0]["name"], "/robot_description");
    let xml = parameters[0]["value"].as_str().unwrap();
    let robot = urdf_rs::read_from_string(xml).unwrap();
    assert_eq!(robot.name, "excavator-cat215");
    let origin = format!("http://{addr}");
    let mut fetched = 0;
    for link in &robot.links {
        for visual in &link.visual {
            let urdf_rs::Geometry::Mesh { filename, .. } = &visual.geometry else {
                panic!("{}: not a mesh", link.name);
            };
            let path = filename
                .strip_prefix(&origin)
                .unwrap_or_else(|| panic!("{filename} is not on {origin}"));
            assert_eq!(
                path,
                format!("/api/machines/excavator-cat215/meshes/{}.glb", link.name)
            );
            let mesh = common::http(addr, "GET", path, "", "").await;
            assert_eq!(mesh.status, 200, "{filename}");
            assert_eq!(&mesh.body[..4], b"glTF", "{filename}");
            fetched += 1;
        }
    }
    assert_eq!(fetched, 5, "undercarriage, swing, boom, stick, bucket");
    // Listed with every parameter; not to be set.
    socket
        .send(ask(serde_json::json!([]), "all"))
        .await
        .unwrap();
    let all = next_op(&mut socket, "parameterValues").await;
    assert!(
        all["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "/robot_description" && p["value"].as_str() == Some(xml)),
        "{all}"
    );
    socket
        .send(Message::Text(
            serde_json::json!({"op": "setParameters",
                "parameters": [{"name": "/robot_description", "value": "<robot/>"}]})
            .to_string()
            .into(),
        ))
        .await
        .unwrap();
    let refused = next_op(&mut socket, "status").await;
    assert!(
        refused["message"].as_str().unwrap().contains("read-only"),
        "{refused}"
    );
    server.shutdown().await;
}
