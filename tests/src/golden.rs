//! The one golden-image comparison, for the offscreen renderer's snapshots and the browser's
//! screenshots: a pixel differs when a channel is off by more than the tolerance, and at most
//! a share of the pixels may differ. On a mismatch `NAME-actual.png` and `NAME-diff.png` are
//! written (the paths are in the panic); `UPDATE_SNAPSHOTS=1` rewrites the golden; a missing
//! golden fails when `CI` is set (and is written otherwise).

use std::path::{Path, PathBuf};

/// How close an image must be to its golden.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    /// Largest channel difference (of 255) a pixel may have and still match.
    pub channel: u8,
    /// Largest share of differing pixels.
    pub differing_share: f64,
}

/// The goldens' folder, `tests/snapshots/`.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("snapshots")
}

/// A PNG as `(width, height, RGBA bytes)` (RGB and grey are widened to RGBA).
pub fn decode(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
    let size = reader
        .output_buffer_size()
        .ok_or("the PNG is too large to decode")?;
    let mut buffer = vec![0; size];
    let info = reader.next_frame(&mut buffer).map_err(|e| e.to_string())?;
    buffer.truncate(info.buffer_size());
    let rgba = match info.color_type {
        png::ColorType::Rgba => buffer,
        png::ColorType::Rgb => buffer
            .chunks(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect(),
        png::ColorType::GrayscaleAlpha => buffer
            .chunks(2)
            .flat_map(|p| [p[0], p[0], p[0], p[1]])
            .collect(),
        png::ColorType::Grayscale => buffer.iter().flat_map(|g| [*g, *g, *g, 255]).collect(),
        png::ColorType::Indexed => return Err("indexed PNG after expansion".into()),
    };
    Ok((info.width, info.height, rgba))
}

/// `Ok` or the share of differing pixels and a diff image (differing pixels red over a faded
/// copy of the golden).
pub fn compare(actual: &[u8], golden: &[u8], tolerance: Tolerance) -> Result<(), (f64, Vec<u8>)> {
    if actual.len() != golden.len() {
        return Err((1.0, actual.to_vec()));
    }
    let mut differing = 0usize;
    let mut diff = Vec::with_capacity(actual.len());
    for (a, g) in actual.chunks(4).zip(golden.chunks(4)) {
        let off = a
            .iter()
            .zip(g)
            .any(|(x, y)| x.abs_diff(*y) > tolerance.channel);
        if off {
            differing += 1;
            diff.extend_from_slice(&[255, 0, 0, 255]);
        } else {
            diff.extend(g[..3].iter().map(|c| 128 + c / 2));
            diff.push(255);
        }
    }
    let share = differing as f64 / (actual.len() / 4).max(1) as f64;
    if share <= tolerance.differing_share {
        Ok(())
    } else {
        Err((share, diff))
    }
}

fn write_png(path: &Path, rgba: &[u8], width: u32, height: u32) {
    let bytes = hydrotwin::render::png(rgba, width, height)
        .unwrap_or_else(|e| panic!("{}: cannot encode: {e}", path.display()));
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// Checks `rgba` (`width` × `height`) against the golden `NAME.png` in `golden_dir()`;
/// a mismatch's images go to `out_dir`. Panics with the reason on a blank image or a
/// mismatch.
pub fn check(
    name: &str,
    width: u32,
    height: u32,
    rgba: &[u8],
    tolerance: Tolerance,
    out_dir: &Path,
) {
    assert!(
        rgba.chunks(4).any(|p| p != &rgba[..4]),
        "{name}: the image is blank"
    );
    let path = golden_dir().join(format!("{name}.png"));
    let update = std::env::var_os("UPDATE_SNAPSHOTS").is_some_and(|v| v == "1");
    if update || !path.exists() {
        assert!(
            update || std::env::var_os("CI").is_none(),
            "{name}: no golden at {} (run with UPDATE_SNAPSHOTS=1 to create it)",
            path.display()
        );
        write_png(&path, rgba, width, height);
        eprintln!("{name}: golden written to {}", path.display());
        return;
    }
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h, golden) = decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!((w, h), (width, height), "{name}: the golden's size");
    if let Err((share, diff)) = compare(rgba, &golden, tolerance) {
        std::fs::create_dir_all(out_dir).unwrap_or_else(|e| panic!("{}: {e}", out_dir.display()));
        let actual_path = out_dir.join(format!("{name}-actual.png"));
        let diff_path = out_dir.join(format!("{name}-diff.png"));
        write_png(&actual_path, rgba, width, height);
        write_png(&diff_path, &diff, width, height);
        panic!(
            "{name}: {:.2} % of the pixels differ from {} (at most {:.2} %): see {} and {}",
            share * 100.0,
            path.display(),
            tolerance.differing_share * 100.0,
            actual_path.display(),
            diff_path.display()
        );
    }
}
