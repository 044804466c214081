//! PNG rendering of a scenario, episode trajectories and one LiDAR scan (plotters, bitmap backend).

use std::path::Path;
use std::sync::OnceLock;

use acrnav_sim::{Outcome, Pose, Real, Scenario, Shape};
use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

/// One episode's path, for drawing.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Robot positions, one per step (the first is the start).
    pub points: Vec<(Real, Real)>,
    /// The goal.
    pub goal: (Real, Real),
    /// How it ended.
    pub outcome: Outcome,
}

/// A LiDAR scan to draw from a pose.
#[derive(Debug, Clone)]
pub struct Scan {
    /// Where the scan was taken.
    pub pose: Pose,
    /// Ranges, beam 0 forward, counter-clockwise.
    pub ranges: Vec<Real>,
    /// The sensor's maximum range (rays at this length hit nothing).
    pub range_max: Real,
}

/// Registers a system TrueType font for captions once; without one, images have no text.
pub fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        let candidates = [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        ];
        for path in candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn outcome_color(o: Outcome) -> RGBColor {
    match o {
        Outcome::Success => RGBColor(30, 140, 60),
        Outcome::Collision => RGBColor(200, 40, 40),
        Outcome::Timeout => RGBColor(230, 150, 20),
        Outcome::Running => RGBColor(90, 90, 90),
    }
}

/// Draws `scenario` with moving cylinders at `movers` (circles), their paths, `trajectories` and an
/// optional `scan`, into a PNG at `path`.
pub fn render_png(
    path: &Path,
    scenario: &Scenario,
    movers: &[Shape],
    trajectories: &[Trajectory],
    scan: Option<&Scan>,
    title: &str,
) -> Result<()> {
    let a = scenario.arena;
    let scale = 110.0;
    let (w, h) = (
        (2.0 * a.half_width * scale) as u32 + 40,
        (2.0 * a.half_height * scale) as u32 + 80,
    );
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let with_text = font_available();
    let (top, rest) = root.split_vertically(if with_text { 50 } else { 10 });
    if with_text {
        top.draw(&Text::new(
            title.to_owned(),
            (20, 15),
            ("sans-serif", 22).into_font(),
        ))
        .map_err(|e| anyhow!("{e}"))?;
    }
    let (hw, hh) = (a.half_width as f64, a.half_height as f64);
    let chart = ChartBuilder::on(&rest)
        .margin(15)
        .build_cartesian_2d(-hw..hw, -hh..hh)
        .map_err(|e| anyhow!("{e}"))?;
    let area = chart.plotting_area();
    let wall = RGBColor(160, 60, 40);
    area.draw(&Rectangle::new(
        [(-hw, -hh), (hw, hh)],
        ShapeStyle::from(&wall).stroke_width(4),
    ))
    .map_err(|e| anyhow!("{e}"))?;

    // Grid every metre.
    let grid = RGBColor(230, 230, 230);
    let mut x = -hw.floor();
    while x <= hw {
        area.draw(&PathElement::new(vec![(x, -hh), (x, hh)], grid))
            .map_err(|e| anyhow!("{e}"))?;
        x += 1.0;
    }
    let mut y = -hh.floor();
    while y <= hh {
        area.draw(&PathElement::new(vec![(-hw, y), (hw, y)], grid))
            .map_err(|e| anyhow!("{e}"))?;
        y += 1.0;
    }

    // Paths of moving cylinders.
    for d in &scenario.dynamics {
        let pts: Vec<(f64, f64)> = match &d.motion {
            acrnav_sim::scenario::Motion::Loop { waypoints } => waypoints
                .iter()
                .chain(waypoints.first())
                .map(|p| (p.x as f64, p.y as f64))
                .collect(),
            acrnav_sim::scenario::Motion::BackAndForth { waypoints } => {
                waypoints.iter().map(|p| (p.x as f64, p.y as f64)).collect()
            }
            acrnav_sim::scenario::Motion::RandomWalk { min, max, .. } => vec![
                (min.x as f64, min.y as f64),
                (max.x as f64, min.y as f64),
                (max.x as f64, max.y as f64),
                (min.x as f64, max.y as f64),
                (min.x as f64, min.y as f64),
            ],
        };
        area.draw(&PathElement::new(pts, RGBColor(170, 170, 220)))
            .map_err(|e| anyhow!("{e}"))?;
    }

    let draw_shape = |s: &Shape, fill: RGBColor| -> Result<()> {
        match *s {
            Shape::Circle { center, radius } => {
                let pts = circle_points(center.x as f64, center.y as f64, radius as f64);
                area.draw(&Polygon::new(pts, fill.filled()))
                    .map_err(|e| anyhow!("{e}"))?;
            }
            Shape::Box {
                center,
                half,
                angle,
            } => {
                let (sn, cs) = (angle as f64).sin_cos();
                let pts: Vec<(f64, f64)> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .iter()
                    .map(|&(sx, sy)| {
                        let (lx, ly) = (sx * half.x as f64, sy * half.y as f64);
                        (
                            center.x as f64 + cs * lx - sn * ly,
                            center.y as f64 + sn * lx + cs * ly,
                        )
                    })
                    .collect();
                area.draw(&Polygon::new(pts, fill.filled()))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        Ok(())
    };
    for s in &scenario.statics {
        draw_shape(s, wall)?;
    }
    for s in movers {
        draw_shape(s, RGBColor(120, 120, 200))?;
    }

    if let Some(scan) = scan {
        let ray = RGBColor(120, 170, 255);
        let n = scan.ranges.len();
        for (i, &r) in scan.ranges.iter().enumerate() {
            let ang = scan.pose.yaw as f64 + i as f64 * std::f64::consts::TAU / n as f64;
            let (x0, y0) = (scan.pose.x as f64, scan.pose.y as f64);
            let end = (x0 + r as f64 * ang.cos(), y0 + r as f64 * ang.sin());
            area.draw(&PathElement::new(vec![(x0, y0), end], ray.mix(0.35)))
                .map_err(|e| anyhow!("{e}"))?;
            if r < scan.range_max {
                area.draw(&Circle::new(end, 2, ray.filled()))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
    }

    for t in trajectories {
        let color = outcome_color(t.outcome);
        let pts: Vec<(f64, f64)> = t
            .points
            .iter()
            .map(|&(x, y)| (x as f64, y as f64))
            .collect();
        area.draw(&PathElement::new(pts.clone(), color.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?;
        area.draw(&Circle::new(
            (t.goal.0 as f64, t.goal.1 as f64),
            6,
            RED.filled(),
        ))
        .map_err(|e| anyhow!("{e}"))?;
        if let Some(&last) = pts.last() {
            area.draw(&Circle::new(last, 4, color.filled()))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    let s = scenario.start.position;
    area.draw(&Circle::new((s.x as f64, s.y as f64), 6, BLACK.filled()))
        .map_err(|e| anyhow!("{e}"))?;
    if let Some(scan) = scan {
        let p = scan.pose;
        let pts = circle_points(p.x as f64, p.y as f64, 0.105);
        area.draw(&Polygon::new(pts, RGBColor(40, 40, 40).filled()))
            .map_err(|e| anyhow!("{e}"))?;
        let head = (
            p.x as f64 + 0.2 * (p.yaw as f64).cos(),
            p.y as f64 + 0.2 * (p.yaw as f64).sin(),
        );
        area.draw(&PathElement::new(
            vec![(p.x as f64, p.y as f64), head],
            WHITE.stroke_width(2),
        ))
        .map_err(|e| anyhow!("{e}"))?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn circle_points(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 48.0;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}
