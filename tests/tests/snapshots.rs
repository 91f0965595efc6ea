//! Golden-image tests of the offscreen renderer (wgpu on lavapipe in CI): both machines in
//! several poses and from every camera, in a scenario's world, with the contact-force arrow,
//! the commanded target and the stiffness gauge. One comparison decides
//! (`hydrotwin_tests::golden`): a pixel differs when a channel is off by more than 24, and at
//! most 0.5 % of the pixels may differ. On a mismatch `NAME-actual.png` and `NAME-diff.png` are written
//! (the paths are in the panic). `UPDATE_SNAPSHOTS=1` rewrites the goldens in
//! `tests/snapshots/`; a missing golden fails when `CI` is set (and is written otherwise).
//! Without a graphics adapter the tests fail when `CI` is set and are skipped otherwise.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::render::{Camera, Overlays, Renderer, View, png};
use hydrotwin::scene::Model;
use hydrotwin_tests::golden::{self, Tolerance};
use nalgebra::{Point3, Vector3};
use std::path::PathBuf;
use std::sync::OnceLock;

/// A pixel differs when a channel is off by more than 24; at most 0.5 % may differ.
const TOLERANCE: Tolerance = Tolerance {
    channel: 24,
    differing_share: 0.005,
};
const WIDTH: u32 = 480;
const HEIGHT: u32 = 270;

fn renderer() -> Option<&'static Renderer> {
    static RENDERER: OnceLock<Option<Renderer>> = OnceLock::new();
    RENDERER
        .get_or_init(|| match Renderer::new() {
            Ok(r) => Some(r),
            Err(e) => {
                assert!(
                    std::env::var_os("CI").is_none(),
                    "CI is set and there is no graphics adapter: {e}"
                );
                eprintln!("skipped: {e}");
                None
            }
        })
        .as_ref()
}

/// Renders and checks against the golden `name`.
fn check(name: &str, view: &View<'_>) {
    let Some(renderer) = renderer() else { return };
    let pixels = renderer.render(view, WIDTH, HEIGHT).unwrap();
    golden::check(name, WIDTH, HEIGHT, &pixels, TOLERANCE, &out_dir());
}

fn out_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("snapshots")
}

struct Case {
    machine: control_core::machine::Machine,
    model: Model,
}

fn case(id: &str) -> Case {
    let machine = hydrotwin::machines::load(id).unwrap();
    let model = Model::build(&machine);
    Case { machine, model }
}

fn view<'a>(c: &'a Case, q: &'a [f64], camera: Camera) -> View<'a> {
    View {
        model: &c.model,
        base_height_m: c.machine.undercarriage.base_height_m,
        joints_rad: q,
        world: None,
        camera,
        overlays: Overlays::default(),
    }
}

#[test]
fn the_excavator_from_every_camera() {
    let c = case("excavator-cat215");
    let q = c.model.home_rad.clone();
    for (name, camera) in Camera::ALL {
        check(&format!("excavator-home-{name}"), &view(&c, &q, camera));
    }
}

#[test]
fn the_excavator_digging_with_its_overlays() {
    let c = case("excavator-cat215");
    let q = [0.4, -0.1, -1.3, -1.6];
    let overlays = Overlays::from_state(
        &c.machine,
        &q,
        &[-18e3, 2e3, 35e3, 0.0],
        &[6.5, 0.45, -1.9, -2.9],
        Some(&[[3800.0, 60.0, 0.0]; 6]),
    );
    assert!(overlays.force_n.is_some() && overlays.target_m.is_some());
    let mut v = view(&c, &q, Camera::Iso);
    v.overlays = overlays;
    let world = hydrotwin::scenario::load("rock-tracking-visual")
        .unwrap()
        .world(&c.machine);
    v.world = Some(&world);
    check("excavator-digging-overlays-iso", &v);
}

#[test]
fn the_feller_buncher_at_a_tree() {
    let c = case("feller-buncher-cat325");
    let world = hydrotwin::scenario::load("tree-cutting")
        .unwrap()
        .world(&c.machine);
    // Head upright: pitch −(θ2 + θ3 + θ4) = 0.
    let q = [0.3, 0.25, -1.45, 1.2, 0.4];
    for (name, camera) in [("iso", Camera::Iso), ("side", Camera::Side)] {
        let mut v = view(&c, &q, camera);
        v.world = Some(&world);
        check(&format!("feller-buncher-tree-{name}"), &v);
    }
}

/// The comparison is not blind: another pose, or an overlay added, is caught.
#[test]
fn a_changed_pose_or_overlay_does_not_match() {
    let Some(renderer) = renderer() else { return };
    let c = case("excavator-cat215");
    let home = c.model.home_rad.clone();
    let base = renderer
        .render(&view(&c, &home, Camera::Side), WIDTH, HEIGHT)
        .unwrap();
    let again = renderer
        .render(&view(&c, &home, Camera::Side), WIDTH, HEIGHT)
        .unwrap();
    assert!(
        golden::compare(&again, &base, TOLERANCE).is_ok(),
        "the same view renders the same"
    );
    let mut moved = home.clone();
    moved[1] += 0.15;
    let posed = renderer
        .render(&view(&c, &moved, Camera::Side), WIDTH, HEIGHT)
        .unwrap();
    assert!(
        golden::compare(&posed, &base, TOLERANCE).is_err(),
        "a boom raised by 0.15 rad matched"
    );
    let mut with_arrow = view(&c, &home, Camera::Side);
    with_arrow.overlays.force_n = Some(Vector3::new(0.0, 0.0, 40e3));
    with_arrow.overlays.target_m = Some(Point3::new(7.0, 0.0, -1.0));
    let overlaid = renderer.render(&with_arrow, WIDTH, HEIGHT).unwrap();
    assert!(
        golden::compare(&overlaid, &base, TOLERANCE).is_err(),
        "the force arrow and target went unseen"
    );
    let Err((_, diff)) = golden::compare(&overlaid, &base, TOLERANCE) else {
        unreachable!()
    };
    assert!(
        diff.chunks(4).any(|p| p == [255, 0, 0, 255]),
        "the diff marks the change"
    );
}

#[test]
fn bad_sizes_are_refused() {
    let Some(renderer) = renderer() else { return };
    let c = case("excavator-cat215");
    let q = c.model.home_rad.clone();
    for (w, h) in [(0, 100), (8, 8), (100_000, 100)] {
        assert!(renderer.render(&view(&c, &q, Camera::Iso), w, h).is_err());
    }
}

/// A mismatch writes the actual and diff images and names them in the panic.
#[test]
fn a_mismatch_writes_the_actual_and_diff_images() {
    // While blessing, `check` writes goldens instead of comparing: nothing to probe.
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        return;
    }
    let Some(renderer) = renderer() else { return };
    let c = case("excavator-cat215");
    let home = c.model.home_rad.clone();
    let name = "probe-mismatch";
    let golden = golden::golden_dir().join(format!("{name}.png"));
    let stale = renderer
        .render(&view(&c, &home, Camera::Top), WIDTH, HEIGHT)
        .unwrap();
    std::fs::write(&golden, png(&stale, WIDTH, HEIGHT).unwrap()).unwrap();
    let mut swung = home.clone();
    swung[0] += 0.8;
    let outcome = std::panic::catch_unwind(|| check(name, &view(&c, &swung, Camera::Top)));
    std::fs::remove_file(&golden).unwrap();
    let message = outcome
        .expect_err("the swung machine matched the golden")
        .downcast::<String>()
        .unwrap();
    assert!(
        message.contains("-actual.png") && message.contains("-diff.png"),
        "{message}"
    );
    let out = out_dir();
    for file in [format!("{name}-actual.png"), format!("{name}-diff.png")] {
        let (w, h, _) = golden::decode(&std::fs::read(out.join(&file)).unwrap()).unwrap();
        assert_eq!((w, h), (WIDTH, HEIGHT), "{file}");
    }
}
