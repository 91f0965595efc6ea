//! Snapshot rendering: the full excavator twin (machine, cylinders, a scenario's world and
//! every overlay) at 1280×720 with readback, beside the same renderer drawing one box on the
//! ground plate (the fixed cost of a frame: targets, MSAA resolve, copy, map). Budget for the
//! twin: ≤ 300 ms on lavapipe. PNG encoding is measured apart.
//!
//! `cargo bench -p hydrotwin --bench render`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

use criterion::{Criterion, criterion_group, criterion_main};
use hydrotwin::render::{Camera, Overlays, Renderer, View, png};
use hydrotwin::scene::mesh::Mesh;
use hydrotwin::scene::{Model, Node};
use nalgebra::Isometry3;
use std::hint::black_box;
use std::time::Duration;

fn render(c: &mut Criterion) {
    let renderer = Renderer::new().expect("a graphics adapter (mesa-vulkan-drivers)");
    println!("adapter: {}", renderer.adapter);
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let model = Model::build(&machine);
    let world = hydrotwin::scenario::load("rock-tracking-visual")
        .unwrap()
        .world(&machine);
    let q = [0.4, -0.1, -1.3, -1.6];
    let overlays = Overlays::from_state(
        &machine,
        &q,
        &[-18e3, 2e3, 35e3, 0.0],
        &[6.5, 0.45, -1.9, -2.9],
        Some(&[[3800.0, 60.0, 0.0]; 6]),
    );
    let twin = View {
        model: &model,
        base_height_m: machine.undercarriage.base_height_m,
        joints_rad: &q,
        world: Some(&world),
        camera: Camera::Iso,
        overlays,
    };
    let boxed = Model {
        machine: "box".into(),
        nodes: vec![Node {
            name: "box".into(),
            parent: None,
            local: Isometry3::identity(),
            joint: None,
            meshes: vec![(0, Mesh::cuboid([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0]))],
        }],
        pieces: Vec::new(),
        linkages: Vec::new(),
        joint_nodes: Vec::new(),
        home_rad: Vec::new(),
    };
    let baseline = View {
        model: &boxed,
        base_height_m: 0.0,
        joints_rad: &[],
        world: None,
        camera: Camera::Iso,
        overlays: Overlays::default(),
    };
    let triangles: usize = model
        .nodes
        .iter()
        .flat_map(|n| n.meshes.iter())
        .chain(model.pieces.iter().map(|p| &p.mesh))
        .map(|(_, m)| m.indices.len() / 3)
        .sum();
    println!("the excavator: {triangles} triangles (the world and overlays besides)");
    let (w, h) = (1280, 720);
    let mut group = c.benchmark_group("snapshot_1280x720");
    group.bench_function("twin_render_and_readback", |b| {
        b.iter(|| black_box(renderer.render(&twin, w, h).unwrap()));
    });
    group.bench_function("one_box_render_and_readback", |b| {
        b.iter(|| black_box(renderer.render(&baseline, w, h).unwrap()));
    });
    let pixels = renderer.render(&twin, w, h).unwrap();
    group.bench_function("png_encode", |b| {
        b.iter(|| black_box(png(&pixels, w, h).unwrap()));
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = render
}
criterion_main!(benches);
