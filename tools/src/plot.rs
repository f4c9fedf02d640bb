//! The picture of `predict --plot`: one scene and its forecasts as an 800 x 800 PNG.
//!
//! Drawn in the target-centred frame of docs/MODEL.md section 2 (origin at the target's `t = 19` point, `+x` along
//! its heading), with equal scale on both axes and a 10 m grid: lane centerlines grey, agents' histories blue-grey,
//! the target's history black, the ground truth green, the target's modes red from strong (best rank) to pale,
//! every other agent's best mode thin orange. Pure Rust: plotters' bitmap backend, text from an 8x8 bitmap font
//! (`font8x8`), so no system library or font file is needed.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::dataset::{Kind, Point, Scene};
use crate::predict::SceneForecast;

/// Picture side in pixels.
pub const SIZE: u32 = 800;

/// Smallest half side of the view, m.
const MIN_HALF: f64 = 20.0;
/// Largest half side of the view, m.
const MAX_HALF: f64 = 80.0;
/// Heading rule of docs/MODEL.md section 2: the first earlier point at least this far from "now".
const HEADING_MIN_DIST: f64 = 0.5;

/// World -> target-centred frame (docs/MODEL.md section 2: origin, heading with the 0.5 m rule, rotation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Origin (the target at t = 19), world m.
    pub origin: [f64; 2],
    /// cos of the heading.
    pub c: f64,
    /// sin of the heading.
    pub s: f64,
}

impl Frame {
    /// The frame of a target given its observed points (last one at t = 19).
    pub fn of_target(points: &[Point]) -> Frame {
        let Some(o) = points.last() else { return Frame { origin: [0.0, 0.0], c: 1.0, s: 0.0 } };
        let q = points.iter().rev().skip(1).find(|q| (o.x - q.x).hypot(o.y - q.y) >= HEADING_MIN_DIST);
        let (c, s) = match q {
            Some(q) => {
                let (hx, hy) = (o.x - q.x, o.y - q.y);
                let n = hx.hypot(hy);
                (hx / n, hy / n)
            }
            None => (1.0, 0.0),
        };
        Frame { origin: [o.x, o.y], c, s }
    }

    /// A world point in this frame.
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.origin[0], y - self.origin[1]);
        (self.c * dx + self.s * dy, -self.s * dx + self.c * dy)
    }
}

fn rgb(r: u8, g: u8, b: u8) -> RGBColor {
    RGBColor(r, g, b)
}

/// Colour of the target's mode `rank` of `k`: strong red for the best, paler for each following rank.
pub fn mode_colour(rank: usize, k: usize) -> RGBColor {
    let f = if k <= 1 { 0.0 } else { 0.7 * rank as f64 / (k - 1) as f64 };
    let mix = |c: f64| (c + (255.0 - c) * f).round() as u8;
    rgb(mix(215.0), mix(25.0), mix(28.0))
}

/// Write the picture of `scene` with `forecast` to `path` (PNG).
pub fn draw(path: &Path, scene: &Scene, forecast: &SceneForecast) -> anyhow::Result<()> {
    let err = |e: String| anyhow::anyhow!("{}: cannot draw: {e}", path.display());
    let target = scene.target().ok_or_else(|| err("the scene has no single target".into()))?;
    let frame = Frame::of_target(&target.points);
    let to_local = |p: &Point| frame.local(p.x, p.y);

    // View: everything about the target (history, future, forecasts), at least MIN_HALF, at most MAX_HALF.
    let mut half = MIN_HALF;
    let mut grow = |(x, y): (f64, f64)| half = half.max(x.abs() + 5.0).max(y.abs() + 5.0);
    target.points.iter().chain(&target.future).for_each(|p| grow(to_local(p)));
    if let Some(t) = forecast.target() {
        t.modes.iter().flat_map(|m| &m.trajectory).for_each(|p| grow(frame.local(p[0], p[1])));
    }
    let half = half.min(MAX_HALF).ceil();

    let root = BitMapBackend::new(path, (SIZE, SIZE)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    // Title and legend above, a square plot below: equal scale on both axes.
    let (top, bottom) = (40u32, 10u32);
    let side = SIZE - top - bottom;
    let square = root.margin(top, bottom, (SIZE - side) / 2, (SIZE - side) / 2);
    let mut chart =
        ChartBuilder::on(&square).build_cartesian_2d(-half..half, -half..half).map_err(|e| err(e.to_string()))?;
    let de = |e: DrawingAreaErrorKind<_>| err(e.to_string());

    // Grid every 10 m, axes through the target.
    let grid = rgb(235, 235, 235);
    let mut g = (-half / 10.0).ceil() * 10.0;
    while g <= half {
        let col = if g == 0.0 { rgb(200, 200, 200) } else { grid };
        chart.draw_series(LineSeries::new([(g, -half), (g, half)], col.stroke_width(1))).map_err(de)?;
        chart.draw_series(LineSeries::new([(-half, g), (half, g)], col.stroke_width(1))).map_err(de)?;
        g += 10.0;
    }
    chart
        .draw_series(std::iter::once(Rectangle::new([(-half, -half), (half, half)], BLACK.stroke_width(1))))
        .map_err(de)?;

    let lane = rgb(160, 160, 160);
    let history = rgb(110, 140, 190);
    for inst in scene.instances.iter().filter(|i| i.kind == Kind::Lane) {
        chart.draw_series(LineSeries::new(inst.points.iter().map(to_local), lane.stroke_width(2))).map_err(de)?;
    }
    for inst in scene.instances.iter().filter(|i| i.kind == Kind::Agent) {
        let pts: Vec<(f64, f64)> = inst.points.iter().map(to_local).collect();
        chart.draw_series(LineSeries::new(pts.iter().copied(), history.stroke_width(2))).map_err(de)?;
        if let Some(&last) = pts.last() {
            chart.draw_series(std::iter::once(Circle::new(last, 3, history.filled()))).map_err(de)?;
        }
    }
    // Other agents' best modes, thin.
    let other = rgb(245, 160, 60);
    for a in forecast.agents.iter().filter(|a| a.kind != Kind::Target) {
        if let Some(m) = a.modes.first() {
            let pts = m.trajectory.iter().map(|p| frame.local(p[0], p[1]));
            chart.draw_series(LineSeries::new(pts, other.stroke_width(1))).map_err(de)?;
        }
    }
    // Ground truth of the target.
    let truth = rgb(30, 150, 60);
    if !target.future.is_empty() {
        let pts = std::iter::once(to_local(target.points.last().unwrap_or(&target.future[0])))
            .chain(target.future.iter().map(to_local));
        chart.draw_series(LineSeries::new(pts, truth.stroke_width(3))).map_err(de)?;
        if let Some(end) = target.future.last() {
            chart.draw_series(std::iter::once(Circle::new(to_local(end), 4, truth.filled()))).map_err(de)?;
        }
    }
    // The target's modes, worst first so that the best is drawn on top.
    let k = forecast.target().map_or(0, |t| t.modes.len());
    if let Some(t) = forecast.target() {
        for (rank, m) in t.modes.iter().enumerate().rev() {
            let col = mode_colour(rank, k);
            let pts: Vec<(f64, f64)> =
                std::iter::once((0.0, 0.0)).chain(m.trajectory.iter().map(|p| frame.local(p[0], p[1]))).collect();
            let w = if rank == 0 { 3 } else { 2 };
            chart.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(w))).map_err(de)?;
            if let Some(&end) = pts.last() {
                chart.draw_series(std::iter::once(Circle::new(end, 4, col.filled()))).map_err(de)?;
            }
        }
    }
    // The target's history on top.
    let tp: Vec<(f64, f64)> = target.points.iter().map(to_local).collect();
    chart.draw_series(LineSeries::new(tp.iter().copied(), BLACK.stroke_width(4))).map_err(de)?;
    chart.draw_series(std::iter::once(Circle::new((0.0, 0.0), 5, BLACK.filled()))).map_err(de)?;

    // Title and legend.
    let title = format!(
        "scene {}{}",
        scene.id,
        if scene.name.is_empty() { String::new() } else { format!(" ({})", scene.name) }
    );
    text(&root, 10, 4, &title, &BLACK, 2).map_err(de)?;
    let note = format!("view {:.0} m, grid 10 m, +x = target heading", 2.0 * half);
    text(&root, SIZE as i32 - 10 - 8 * note.len() as i32, 8, &note, &BLACK, 1).map_err(de)?;
    let mut x = 10;
    let legend: Vec<(String, RGBColor)> = [
        ("lane".to_string(), lane),
        ("agents".to_string(), history),
        ("target".to_string(), BLACK),
        ("truth".to_string(), truth),
    ]
    .into_iter()
    .chain((0..k).map(|r| (format!("mode {}", r + 1), mode_colour(r, k))))
    .chain((forecast.agents.len() > 1).then(|| ("other best".to_string(), other)))
    .collect();
    for (label, col) in legend {
        root.draw(&Rectangle::new([(x, 26), (x + 14, 32)], col.filled())).map_err(de)?;
        text(&root, x + 18, 25, &label, &BLACK, 1).map_err(de)?;
        x += 18 + 8 * label.len() as i32 + 14;
    }
    root.present().map_err(de)?;
    Ok(())
}

/// Draw ASCII `s` at pixel `(x, y)` with the 8x8 bitmap font, each font pixel `scale` x `scale` screen pixels.
/// Characters outside ASCII are drawn as `?`.
fn text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    x: i32,
    y: i32,
    s: &str,
    colour: &RGBColor,
    scale: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for (i, ch) in s.chars().enumerate() {
        let code = if ch.is_ascii() { ch as usize } else { '?' as usize };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        let x0 = x + i as i32 * 8 * scale;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    let px = x0 + col * scale;
                    let py = y + row as i32 * scale;
                    for (dx, dy) in (0..scale).flat_map(|dx| (0..scale).map(move |dy| (dx, dy))) {
                        area.draw_pixel((px + dx, py + dy), colour)?;
                    }
                }
            }
        }
    }
    Ok(())
}
