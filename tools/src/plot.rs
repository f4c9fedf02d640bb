//! The picture of `predict --plot`: one scene and its forecasts as an 800 x 800 PNG.
//!
//! Drawn in the target-centred frame of docs/MODEL.md section 2 (origin at the target's `t = 19` point, `+x` along
//! its heading), with equal scale on both axes and a 10 m grid: lane centerlines grey, agents' histories blue-grey,
//! the target's history black, the ground truth green, the target's modes red from strong (best rank) to pale,
//! every other agent's best mode thin orange. Pure Rust: plotters' bitmap backend, text from an 8x8 bitmap font
//! (`font8x8`), so no system library or font file is needed.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use tpcn::preprocess::Frame;

use crate::dataset::{Kind, Point, Scene};
use crate::forecast::SceneForecast;

/// Picture side in pixels.
pub const SIZE: u32 = 800;

/// Smallest half side of the view, m.
const MIN_HALF: f64 = 30.0;
/// Largest half side of the view, m.
const MAX_HALF: f64 = 80.0;
/// A world point in the target-centred `frame` (the core's [`Frame::to_local`]), as plot coordinates.
fn plot_xy(frame: &Frame, x: f64, y: f64) -> (f64, f64) {
    let [lx, ly] = frame.to_local([x, y]);
    (f64::from(lx), f64::from(ly))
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

/// Clip the polyline `pts` to the square `[-half, half]^2`: the visible pieces, each with at least two points.
///
/// Plotters clamps coordinates outside the chart to its border, which would bend a line along the edge; clipping
/// each segment (Liang-Barsky) keeps what is outside out of the picture.
pub fn clip_polyline(pts: &[(f64, f64)], half: f64) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        match clip_segment(a, b, half) {
            Some((p, q)) => {
                if cur.last() != Some(&p) {
                    if cur.len() >= 2 {
                        pieces.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                    cur.push(p);
                }
                cur.push(q);
            }
            None => {
                if cur.len() >= 2 {
                    pieces.push(std::mem::take(&mut cur));
                }
                cur.clear();
            }
        }
    }
    if cur.len() >= 2 {
        pieces.push(cur);
    }
    pieces
}

/// The part of segment `a`-`b` inside `[-half, half]^2`, if any (Liang-Barsky).
fn clip_segment(a: (f64, f64), b: (f64, f64), half: f64) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0 + half), (dx, half - a.0), (-dy, a.1 + half), (dy, half - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 || !t0.is_finite() || !t1.is_finite() {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws clipped lines and dots into the chart.
struct Pen<'a, 'b> {
    chart: Chart<'a, 'b>,
    half: f64,
}

impl Pen<'_, '_> {
    fn line(&mut self, pts: &[(f64, f64)], colour: RGBColor, width: u32) -> Result<(), String> {
        for piece in clip_polyline(pts, self.half) {
            self.chart.draw_series(LineSeries::new(piece, colour.stroke_width(width))).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn dot(&mut self, p: (f64, f64), radius: u32, colour: RGBColor) -> Result<(), String> {
        if p.0.abs() > self.half || p.1.abs() > self.half || !p.0.is_finite() || !p.1.is_finite() {
            return Ok(());
        }
        self.chart.draw_series(std::iter::once(Circle::new(p, radius, colour.filled()))).map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// Write the picture of `scene` with `forecast` to `path` (PNG).
pub fn draw(path: &Path, scene: &Scene, forecast: &SceneForecast) -> anyhow::Result<()> {
    // the PNG writer reports an unwritable path as a Debug dump of its error: open the file first for a plain
    // `path: cannot write: <OS reason>`
    std::fs::File::create(path).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
    draw_inner(path, scene, forecast).map_err(|e| anyhow::anyhow!("{}: cannot draw: {e}", path.display()))
}

fn draw_inner(path: &Path, scene: &Scene, forecast: &SceneForecast) -> Result<(), String> {
    let target = scene.target().ok_or("the scene has no single target")?;
    let frame = scene.frame().ok_or("the scene has no single target")?;
    let local = |p: &Point| plot_xy(&frame, p.x, p.y);
    let local_xy = |p: &[f64; 2]| plot_xy(&frame, p[0], p[1]);

    // View: everything about the target (history, future, forecasts), at least MIN_HALF, at most MAX_HALF.
    let mut half = MIN_HALF;
    let mut grow = |(x, y): (f64, f64)| {
        if x.is_finite() && y.is_finite() {
            half = half.max(x.abs() + 5.0).max(y.abs() + 5.0);
        }
    };
    target.points.iter().chain(&target.future).for_each(|p| grow(local(p)));
    if let Some(t) = forecast.target() {
        t.modes.iter().flat_map(|m| &m.trajectory).for_each(|p| grow(local_xy(p)));
    }
    let half = half.min(MAX_HALF).ceil();

    let root = BitMapBackend::new(path, (SIZE, SIZE)).into_drawing_area();
    let de = |e: DrawingAreaErrorKind<_>| e.to_string();
    root.fill(&WHITE).map_err(de)?;
    // Title, note and legend above, a square plot below: equal scale on both axes.
    let (top, bottom) = (56u32, 10u32);
    let side = SIZE - top - bottom;
    let square = root.margin(top, bottom, (SIZE - side) / 2, (SIZE - side) / 2);
    let chart = ChartBuilder::on(&square).build_cartesian_2d(-half..half, -half..half).map_err(de)?;
    let mut pen = Pen { chart, half };

    // Grid every 10 m, axes through the target.
    let mut g = (-half / 10.0).ceil() * 10.0;
    while g <= half {
        let col = if g == 0.0 { rgb(190, 190, 190) } else { rgb(228, 228, 228) };
        pen.line(&[(g, -half), (g, half)], col, 1)?;
        pen.line(&[(-half, g), (half, g)], col, 1)?;
        g += 10.0;
    }
    pen.line(&[(-half, -half), (half, -half), (half, half), (-half, half), (-half, -half)], BLACK, 1)?;

    let lane = rgb(160, 160, 160);
    let history = rgb(110, 140, 190);
    let other = rgb(245, 160, 60);
    let truth = rgb(30, 150, 60);
    for inst in scene.instances.iter().filter(|i| i.kind == Kind::Lane) {
        pen.line(&inst.points.iter().map(local).collect::<Vec<_>>(), lane, 2)?;
    }
    for inst in scene.instances.iter().filter(|i| i.kind == Kind::Agent) {
        let pts: Vec<(f64, f64)> = inst.points.iter().map(local).collect();
        pen.line(&pts, history, 2)?;
        if let Some(&last) = pts.last() {
            pen.dot(last, 3, history)?;
        }
    }
    // Other agents' best modes, thin, from their last observed point.
    for a in forecast.agents.iter().filter(|a| a.kind != Kind::Target) {
        if let Some(m) = a.modes.first() {
            let start = scene.instances.get(a.instance).and_then(|i| i.points.last()).map(local);
            let pts: Vec<(f64, f64)> = start.into_iter().chain(m.trajectory.iter().map(local_xy)).collect();
            pen.line(&pts, other, 1)?;
        }
    }
    // Ground truth of the target, from "now".
    if let Some(end) = target.future.last() {
        let pts: Vec<(f64, f64)> = std::iter::once((0.0, 0.0)).chain(target.future.iter().map(local)).collect();
        pen.line(&pts, truth, 3)?;
        pen.dot(local(end), 4, truth)?;
    }
    // The target's modes, worst first so that the best is drawn on top.
    let k = forecast.target().map_or(0, |t| t.modes.len());
    if let Some(t) = forecast.target() {
        for (rank, m) in t.modes.iter().enumerate().rev() {
            let col = mode_colour(rank, k);
            let pts: Vec<(f64, f64)> = std::iter::once((0.0, 0.0)).chain(m.trajectory.iter().map(local_xy)).collect();
            pen.line(&pts, col, if rank == 0 { 3 } else { 2 })?;
            if let Some(&end) = pts.last() {
                pen.dot(end, 4, col)?;
            }
        }
    }
    // The target's history on top.
    pen.line(&target.points.iter().map(local).collect::<Vec<_>>(), BLACK, 4)?;
    pen.dot((0.0, 0.0), 5, BLACK)?;

    // Title (smaller if long), note, legend.
    let title = format!(
        "scene {}{}",
        scene.id,
        if scene.name.is_empty() { String::new() } else { format!(" ({})", scene.name) }
    );
    let scale = if 16 * title.chars().count() as i32 <= SIZE as i32 - 20 { 2 } else { 1 };
    text(&root, 10, 4, &title, &BLACK, scale).map_err(de)?;
    // Argoverse 1 CSV files carry no map: say so rather than leave the reader looking for lanes.
    let has_lanes = scene.instances.iter().any(|i| i.kind == Kind::Lane);
    let note = format!(
        "view {:.0} m x {:.0} m, grid 10 m, +x = target heading, +y = its left{}",
        2.0 * half,
        2.0 * half,
        if has_lanes { "" } else { "; no lanes in this scene" }
    );
    text(&root, 10, 24, &note, &BLACK, 1).map_err(de)?;
    // Legend: a swatch and a label each; the target's modes as "modes" and one swatch per rank, best first.
    let mut x = 10;
    let base = [("lane", lane), ("agents", history), ("target", BLACK), ("truth", truth)];
    let mut legend: Vec<(String, RGBColor)> =
        base.iter().filter(|(l, _)| has_lanes || *l != "lane").map(|(l, c)| (l.to_string(), *c)).collect();
    if k > 0 {
        legend.push(("modes:".to_string(), WHITE));
        legend.extend((0..k).map(|r| ((r + 1).to_string(), mode_colour(r, k))));
    }
    if forecast.agents.len() > 1 {
        legend.push(("others".to_string(), other));
    }
    for (label, col) in legend {
        if col != WHITE {
            root.draw(&Rectangle::new([(x, 40), (x + 14, 46)], col.filled())).map_err(de)?;
            x += 18;
        }
        text(&root, x, 39, &label, &BLACK, 1).map_err(de)?;
        x += 8 * label.len() as i32 + 12;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_cuts_at_the_border_and_splits_pieces() {
        // Inside, out through x = 10 at y = 0, back in through y = -10 at x = 0.
        let pts = [(0.0, 0.0), (20.0, 0.0), (20.0, -20.0), (0.0, -20.0), (0.0, 0.0), (5.0, 5.0)];
        let pieces = clip_polyline(&pts, 10.0);
        assert_eq!(pieces, vec![vec![(0.0, 0.0), (10.0, 0.0)], vec![(0.0, -10.0), (0.0, 0.0), (5.0, 5.0)]]);
        // Entirely outside: nothing; on a diagonal through the corner region: cut on both sides.
        assert!(clip_polyline(&[(11.0, 0.0), (11.0, 5.0)], 10.0).is_empty());
        assert_eq!(clip_polyline(&[(-20.0, -20.0), (20.0, 20.0)], 10.0), vec![vec![(-10.0, -10.0), (10.0, 10.0)]]);
        assert!(clip_polyline(&[(1.0, 1.0)], 10.0).is_empty());
    }

    #[test]
    fn the_picture_is_in_the_cores_target_frame() {
        let pt = |x: f64, y: f64, frame: i32| Point { x, y, frame };
        let target = |points: Vec<Point>| Scene {
            id: 0,
            name: String::new(),
            instances: vec![crate::dataset::Instance { kind: Kind::Target, track: 1, points, future: vec![] }],
        };
        // Heading +y (the 0.3 m jitter step at frame 18 is skipped: it is closer than 0.5 m).
        let f = target(vec![pt(5.0, 1.0, 10), pt(5.3, 2.7, 18), pt(5.0, 3.0, 19)]).frame().unwrap();
        assert_eq!((f.origin, f.c, f.s), ([5.0, 3.0], 0.0, 1.0));
        // A point 2 m ahead of the target maps to local (2, 0); one to the world's -x to local (0, 1): its left.
        let (ax, ay) = plot_xy(&f, 5.0, 5.0);
        assert!((ax - 2.0).abs() < 1e-12 && ay.abs() < 1e-12);
        let (lx, ly) = plot_xy(&f, 4.0, 3.0);
        assert!(lx.abs() < 1e-12 && (ly - 1.0).abs() < 1e-12);
        // Stationary: world axes.
        let f = target(vec![pt(1.0, 1.0, 18), pt(1.1, 1.0, 19)]).frame().unwrap();
        assert_eq!((f.c, f.s), (1.0, 0.0));
    }

    #[test]
    fn best_mode_is_the_strongest_colour() {
        let sat = |c: RGBColor| c.1 as i32 + c.2 as i32;
        assert_eq!(mode_colour(0, 6), RGBColor(215, 25, 28));
        assert!((1..6).all(|r| sat(mode_colour(r, 6)) > sat(mode_colour(r - 1, 6))));
        assert_eq!(mode_colour(0, 1), RGBColor(215, 25, 28));
    }
}
