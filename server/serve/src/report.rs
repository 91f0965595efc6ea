//! A trainee's report (`hydrotwin report`, `GET /api/trainees/{name}/report`): a PDF with a
//! page per section. The first is the attempt history: each scenario's score over the
//! trainee's attempts and the record in numbers (attempts, passes, best, latest, trend).
//! Then a page per scenario for its latest attempt beside the scenario's reference run, as
//! the attempt page shows it ([`crate::attempt::compared`]: its input log replayed through
//! its loop, the scripted operator's run on the same machine and seed): the distance from
//! the line, the progress along the task, the contact force against the desired force and
//! the joystick stiffness over time, with each metric of both.
//!
//! The plots are drawn by plotters on an RGB bitmap in DejaVu Sans (read from the system's
//! fonts: Debian's `fonts-dejavu-core`); each page of the PDF (pdf-writer) holds its bitmap
//! as one Flate-compressed image.

use crate::attempt::{AttemptSetup, InputLog, compared};
use crate::catalog::{AttemptRecord, Catalog, CatalogError};
use crate::record::{Brief, by_scenario};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::sync::OnceLock;

/// A page's bitmap, px (A4 landscape at 144 dpi).
const PAGE_PX: (u32, u32) = (1684, 1190);
/// A page, pt (A4 landscape).
const PAGE_PT: (f32, f32) = (842.0, 595.0);
/// Where the report's font is.
const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Series colours, in order.
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Why there is no report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The catalog could not be read.
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    /// No such trainee.
    #[error("no trainee {0:?}")]
    NoTrainee(String),
    /// The font is missing.
    #[error("the report's font {FONT}: {0} (install fonts-dejavu-core)")]
    Font(String),
    /// A plot could not be drawn.
    #[error("drawing the report: {0}")]
    Draw(String),
}

fn draw_error(e: impl std::fmt::Display) -> ReportError {
    ReportError::Draw(e.to_string())
}

/// Registers DejaVu Sans as plotters' `sans-serif`, once.
fn font() -> Result<(), ReportError> {
    static FONT_BYTES: OnceLock<Result<(), String>> = OnceLock::new();
    FONT_BYTES
        .get_or_init(|| {
            let bytes = std::fs::read(FONT).map_err(|e| e.to_string())?;
            // Kept for the process's life: plotters holds a font by a static reference.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| "not a font plotters can read".to_owned())
        })
        .clone()
        .map_err(ReportError::Font)
}

/// The report of `trainee` as PDF bytes.
pub fn trainee_report(catalog: &Catalog, trainee: &str) -> Result<Vec<u8>, ReportError> {
    if !catalog.trainee_known(trainee)? {
        return Err(ReportError::NoTrainee(trainee.to_owned()));
    }
    font()?;
    let attempts = catalog.attempts_of(trainee)?;
    let mut pages = vec![history_page(trainee, &attempts)?];
    let mut latest: BTreeMap<&str, &AttemptRecord> = BTreeMap::new();
    for a in &attempts {
        latest.insert(&a.scenario, a);
    }
    for a in latest.values() {
        let inputs = catalog.attempt_inputs(a.id)?;
        pages.push(attempt_page(trainee, a, inputs.as_deref())?);
    }
    Ok(pdf(
        &pages,
        &format!("hydrotwin: {trainee}'s training report"),
    ))
}

/// A blank page's bitmap.
fn page() -> Vec<u8> {
    vec![255; (PAGE_PX.0 * PAGE_PX.1 * 3) as usize]
}

/// The first section: each scenario's score over the attempts, and the record in numbers.
fn history_page(trainee: &str, attempts: &[AttemptRecord]) -> Result<Vec<u8>, ReportError> {
    let mut buffer = page();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, PAGE_PX).into_drawing_area();
        let (top, bottom) = root.split_vertically(PAGE_PX.1 * 3 / 5);
        let records = by_scenario(attempts);
        let scenarios: Vec<&str> = records.iter().map(|r| r.scenario.as_str()).collect();
        let n = attempts.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&top)
            .caption(
                format!(
                    "{trainee}: {} attempts — score per attempt (% of the scenario's metrics passed)",
                    attempts.len()
                ),
                ("sans-serif", 32),
            )
            .margin(24)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.5..n + 0.5, 0.0..100.0)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .x_desc("attempt")
            .y_desc("score (%)")
            .label_style(("sans-serif", 20))
            .draw()
            .map_err(draw_error)?;
        for (k, scenario) in scenarios.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let points: Vec<(f64, f64)> = attempts
                .iter()
                .enumerate()
                .filter(|(_, a)| a.scenario == *scenario)
                .map(|(i, a)| (i as f64 + 1.0, a.score() * 100.0))
                .collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(3)))
                .map_err(draw_error)?
                .label(*scenario)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                });
            chart
                .draw_series(points.iter().map(|p| Circle::new(*p, 6, colour.filled())))
                .map_err(draw_error)?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 20))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_error)?;
        let mut lines = vec![format!(
            "{:<28}{:>10}{:>10}{:>10}{:>10}   trend",
            "scenario", "attempts", "passed", "best", "latest"
        )];
        for r in &records {
            let score = |b: &Option<Brief>| b.as_ref().map_or(0.0, |b| b.score);
            lines.push(format!(
                "{:<28}{:>10}{:>10}{:>9.0}%{:>9.0}%   {}",
                r.scenario,
                r.attempts,
                r.passed,
                score(&r.best) * 100.0,
                score(&r.latest) * 100.0,
                r.trend
            ));
        }
        if attempts.is_empty() {
            lines.push("No attempts yet.".into());
        }
        text_block(&bottom, &lines)?;
        root.present().map_err(draw_error)?;
    }
    Ok(buffer)
}

/// Lines of text from the area's top left, one under the other.
fn text_block<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    lines: &[String],
) -> Result<(), ReportError> {
    for (i, line) in lines.iter().enumerate() {
        area.draw(&Text::new(
            line.clone(),
            (60, 30 + i as i32 * 34),
            ("sans-serif", 24).into_font().color(&BLACK),
        ))
        .map_err(draw_error)?;
    }
    Ok(())
}

/// One series of a plot: its label and `(t, value)` points.
type Series = (String, Vec<(f64, f64)>);

/// A scenario's section: its latest attempt's key plots beside the scenario's reference run
/// (the attempt page's, [`crate::attempt::compared`]), and its metrics beside the run's.
fn attempt_page(
    trainee: &str,
    a: &AttemptRecord,
    inputs: Option<&[u8]>,
) -> Result<Vec<u8>, ReportError> {
    let compared = inputs.map(|bytes| {
        let setup = AttemptSetup::from_description(&a.setup)?;
        let log = InputLog::decode(bytes)?;
        compared(&setup, &log).map_err(|e| e.to_string())
    });
    let mut buffer = page();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, PAGE_PX).into_drawing_area();
        let title = format!(
            "{trainee} — {}: attempt {}, {:.1} s driven, {:.0} % of its metrics passed{}",
            a.scenario,
            a.id,
            a.elapsed_s,
            a.score() * 100.0,
            if a.completed { "" } else { " (ended early)" }
        );
        let (head, body) = root.split_vertically(70);
        head.draw(&Text::new(
            title,
            (40, 20),
            ("sans-serif", 30).into_font().color(&BLACK),
        ))
        .map_err(draw_error)?;
        let (plots, metrics) = body.split_horizontally(PAGE_PX.0 * 2 / 3);
        let mut lines = Vec::new();
        match &compared {
            Some(Ok((comparison, reference))) => {
                lines.push("metric: attempt / reference run".to_owned());
                let panels = plots.split_evenly((2, 2));
                for (panel, p) in panels.iter().zip(&comparison.plots) {
                    let series = |values: &[Option<f64>]| -> Vec<(f64, f64)> {
                        p.t_s
                            .iter()
                            .zip(values)
                            .filter_map(|(t, v)| v.map(|v| (*t, v)))
                            .collect()
                    };
                    let mut drawn: Vec<Series> = vec![
                        ("attempt".into(), series(&p.attempt)),
                        ("reference run".into(), series(&p.reference)),
                    ];
                    if let Some(desired) = &p.desired {
                        drawn.push((
                            "desired".into(),
                            p.t_s.iter().copied().zip(desired.iter().copied()).collect(),
                        ));
                    }
                    if let Some(limit) = p.limit {
                        drawn.push(("bound".into(), p.t_s.iter().map(|t| (*t, limit)).collect()));
                    }
                    plot(panel, &format!("{} ({})", p.title, p.unit), &drawn)?;
                }
                let kept = a.metrics.as_object();
                for m in reference {
                    let of = |v: &serde_json::Value| {
                        let value = v["value"]
                            .as_f64()
                            .map_or("—".to_owned(), |x| format!("{x:.4}"));
                        let mark = if v["passed"] == true { "pass" } else { "FAIL" };
                        format!("{mark} {value}")
                    };
                    let attempt = kept
                        .and_then(|k| k.get(&m.name))
                        .map_or("not scored live".to_owned(), of);
                    lines.push(format!("{}: {attempt} / {}", m.name, of(&m.to_json())));
                }
            }
            Some(Err(why)) => text_block(
                &plots,
                &[format!("Its input log could not be replayed: {why}")],
            )?,
            None => text_block(
                &plots,
                &[
                    "No input log was kept for this attempt (a joystick gateway drove it,".into(),
                    "or its loop dropped ticks): its metrics only.".into(),
                ],
            )?,
        }
        if !matches!(compared, Some(Ok(_)))
            && let Some(m) = a.metrics.as_object()
        {
            lines.push("metric: the attempt's".to_owned());
            for (name, v) in m {
                let value = v["value"]
                    .as_f64()
                    .map_or("—".to_owned(), |x| format!("{x:.4}"));
                let mark = if v["passed"] == true { "pass" } else { "FAIL" };
                lines.push(format!("{name}: {mark} {value}"));
            }
        }
        let incidents = a.incidents.as_array().map_or(0, Vec::len);
        lines.push(String::new());
        lines.push(format!("incidents: {incidents}"));
        let small = |area: &DrawingArea<_, _>, lines: &[String]| -> Result<(), ReportError> {
            for (i, line) in lines.iter().enumerate() {
                area.draw(&Text::new(
                    line.clone(),
                    (10, 20 + i as i32 * 24),
                    ("sans-serif", 15).into_font().color(&BLACK),
                ))
                .map_err(draw_error)?;
            }
            Ok(())
        };
        small(&metrics, &lines)?;
        root.present().map_err(draw_error)?;
    }
    Ok(buffer)
}

/// One plot of `series` over the attempt's time in `area`, titled `title`.
fn plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[Series],
) -> Result<(), ReportError> {
    let points = series.iter().flat_map(|(_, p)| p.iter());
    let (mut t1, mut lo, mut hi) = (0.0_f64, f64::INFINITY, f64::NEG_INFINITY);
    for (t, v) in points {
        t1 = t1.max(*t);
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..t1.max(1e-3), (lo - pad)..(hi + pad))
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(draw_error)?;
    for (k, (label, p)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(p.iter().copied(), colour.stroke_width(2)))
            .map_err(draw_error)?
            .label(label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    if !series.is_empty() {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_error)?;
    }
    Ok(())
}

/// The PDF of `pages` (RGB bitmaps of [`PAGE_PX`]), one page each, titled `title`.
fn pdf(pages: &[Vec<u8>], title: &str) -> Vec<u8> {
    use pdf_writer::{Content, Filter, Finish, Name, Pdf, Rect, Ref, TextStr};
    let mut pdf = Pdf::new();
    let catalog_id = Ref::new(1);
    let tree_id = Ref::new(2);
    let info_id = Ref::new(3);
    pdf.catalog(catalog_id).pages(tree_id);
    let mut kids = Vec::new();
    for (i, rgb) in pages.iter().enumerate() {
        let base = 10 + 3 * i as i32;
        let (page_id, image_id, content_id) =
            (Ref::new(base), Ref::new(base + 1), Ref::new(base + 2));
        kids.push(page_id);
        let mut page = pdf.page(page_id);
        page.media_box(Rect::new(0.0, 0.0, PAGE_PT.0, PAGE_PT.1));
        page.parent(tree_id);
        page.contents(content_id);
        page.resources().x_objects().pair(Name(b"Im"), image_id);
        page.finish();
        let deflated = miniz_oxide::deflate::compress_to_vec_zlib(rgb, 6);
        let mut image = pdf.image_xobject(image_id, &deflated);
        image.filter(Filter::FlateDecode);
        image.width(PAGE_PX.0 as i32);
        image.height(PAGE_PX.1 as i32);
        image.color_space().device_rgb();
        image.bits_per_component(8);
        image.finish();
        let mut content = Content::new();
        content.save_state();
        content.transform([PAGE_PT.0, 0.0, 0.0, PAGE_PT.1, 0.0, 0.0]);
        content.x_object(Name(b"Im"));
        content.restore_state();
        pdf.stream(content_id, &content.finish());
    }
    pdf.pages(tree_id).count(kids.len() as i32).kids(kids);
    pdf.document_info(info_id)
        .title(TextStr(title))
        .producer(TextStr("hydrotwin"));
    pdf.finish()
}
