//! The rally figure: two batters on one table, drawn to scale in the
//! table's frame (cm, one scale on both axes): both pivots, the disk's true
//! path, each batter's arm at each of its bats (its centre line from the
//! pivot, coloured by batter), both reception points and the apex of each
//! pass; below, each pass's apex error at the receiver, which is too small
//! to see at the table's scale.
//!
//! The run's data ([`RallyFigure`]) is plain numbers, filled by whoever
//! ran it (`flatland demo --rally --figure`, `flatland figures`); this
//! crate does not depend on the bridge or the simulator.

use std::path::{Path as FsPath, PathBuf};

use flatland_core::table::TablePose;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::draw::{DrawError, index_chart, legend, out_dir, table_chart};
use crate::e;

/// One bat as it happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RallyBat {
    /// Which batter (0 or 1).
    pub batter: usize,
    /// Its angle in its own frame, rad.
    pub theta: f64,
    /// The disk's centre at contact, table frame, cm.
    pub disk: (f64, f64),
}

/// One pass: where it peaked and how far from the receiver's reception
/// point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RallyPass {
    /// The receiver (0 or 1).
    pub to: usize,
    /// The apex, table frame, cm (NaN when the receiver batted first).
    pub apex: (f64, f64),
    /// Its distance from the reception point, cm.
    pub error_cm: f64,
}

/// A rally, as the figure draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct RallyFigure {
    /// The caption.
    pub title: String,
    /// The batters' poses.
    pub poses: [TablePose; 2],
    /// The arm's drawn length from the pivot, cm.
    pub batter_length: f64,
    /// The disk's radius, cm.
    pub disk_radius: f64,
    /// The reception points, table frame, cm.
    pub reception: [(f64, f64); 2],
    /// The disk's true path, table frame, cm.
    pub path: Vec<(f64, f64)>,
    /// Every bat.
    pub bats: Vec<RallyBat>,
    /// Every pass.
    pub passes: Vec<RallyPass>,
}

impl RallyFigure {
    /// The tip of batter `i`'s arm at angle `theta` (its own frame), table
    /// frame: the pivot plus L (s cos theta, sin theta).
    pub fn tip(&self, i: usize, theta: f64) -> (f64, f64) {
        let p = &self.poses[i];
        let (s, c) = theta.sin_cos();
        (
            p.x + p.facing * self.batter_length * c,
            p.y + self.batter_length * s,
        )
    }

    /// The drawn extent, cm: both pivots, every arm drawn, the path.
    pub fn extent(&self) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let mut pts: Vec<(f64, f64)> = self.path.clone();
        for (i, p) in self.poses.iter().enumerate() {
            pts.push((p.x, p.y));
            pts.push(self.tip(i, 0.0));
        }
        pts.extend(self.bats.iter().map(|b| self.tip(b.batter, b.theta)));
        let fin = pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
        let (x0, x1, y0, y1) = fin.fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)),
        );
        let (x0, x1, y0, y1) = if x0.is_finite() && y0.is_finite() {
            (x0, x1, y0, y1)
        } else {
            (0.0, 1.0, 0.0, 1.0)
        };
        let m = 5.0 + self.disk_radius;
        ((x0 - m)..(x1 + m), (y0 - m)..(y1 + m))
    }
}

/// The picture's size: `width` wide, the table as tall as one scale needs
/// (at least 360 px), and the error panel below.
pub fn size(run: &RallyFigure, width: u32) -> (u32, u32) {
    let (x, y) = run.extent();
    let (extra_w, extra_h) = (80.0, 100.0);
    let scale = (f64::from(width) - extra_w) / (x.end - x.start);
    let h = ((y.end - y.start) * scale + extra_h).clamp(360.0, 1100.0);
    (width, h as u32 + ERROR_PANEL)
}

const ERROR_PANEL: u32 = 220;

const COLOURS: [RGBColor; 2] = [RGBColor(214, 39, 40), RGBColor(44, 160, 44)];

fn figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &RallyFigure,
) -> Result<(), String> {
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 - ERROR_PANEL);
    table_view(&top, run)?;
    errors(&bottom, run)
}

fn table_view<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &RallyFigure,
) -> Result<(), String> {
    let (xr, yr) = run.extent();
    let mut c = table_chart(root, &run.title, xr, yr)?;
    let blue = RGBColor(31, 119, 180);
    c.draw_series(LineSeries::new(
        run.path.iter().copied(),
        blue.mix(0.6).stroke_width(1),
    ))
    .map_err(e)?
    .label("disk's centre (true path)")
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    for (i, &colour) in COLOURS.iter().enumerate() {
        let pivot = (run.poses[i].x, run.poses[i].y);
        let mut first = true;
        for b in run.bats.iter().filter(|b| b.batter == i) {
            let s = c
                .draw_series(std::iter::once(PathElement::new(
                    vec![pivot, run.tip(i, b.theta)],
                    colour.mix(0.5).stroke_width(2),
                )))
                .map_err(e)?;
            if first {
                first = false;
                s.label(format!("batter {i} at each of its bats"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
            }
        }
        c.draw_series(std::iter::once(Circle::new(pivot, 5, colour.filled())))
            .map_err(e)?;
        let (rx, ry) = run.reception[i];
        c.draw_series(std::iter::once(Cross::new(
            (rx, ry),
            7,
            colour.stroke_width(2),
        )))
        .map_err(e)?
        .label(format!("batter {i}'s reception point"))
        .legend(move |(x, y)| Cross::new((x + 10, y), 6, colour.stroke_width(2)));
    }
    let apexes: Vec<(f64, f64)> = run
        .passes
        .iter()
        .map(|p| p.apex)
        .filter(|a| a.0.is_finite())
        .collect();
    if !apexes.is_empty() {
        c.draw_series(
            apexes
                .iter()
                .map(|&a| Circle::new(a, 3, BLACK.stroke_width(1))),
        )
        .map_err(e)?
        .label("apex of each pass")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.stroke_width(1)));
    }
    legend(&mut c, SeriesLabelPosition::UpperMiddle, 13)?;
    Ok(())
}

fn errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &RallyFigure,
) -> Result<(), String> {
    let n = run.passes.len().max(1);
    let worst = run
        .passes
        .iter()
        .map(|p| p.error_cm)
        .filter(|v| v.is_finite())
        .fold(0.2, f64::max)
        * 1.15;
    let mut c = index_chart(
        root,
        "each pass's apex: distance from the receiver's reception point",
        n,
        "pass",
        0.0..worst,
    )?;
    for (k, p) in run.passes.iter().enumerate() {
        if !p.error_cm.is_finite() {
            continue;
        }
        let x = k as f64 + 1.0;
        c.draw_series(std::iter::once(Rectangle::new(
            [(x - 0.3, 0.0), (x + 0.3, p.error_cm)],
            COLOURS[p.to].filled(),
        )))
        .map_err(e)?;
    }
    Ok(())
}

/// Write the rally as `<dir>/<name>.png` and `.svg`.
pub fn write(dir: &FsPath, name: &str, run: &RallyFigure) -> Result<Vec<PathBuf>, DrawError> {
    out_dir(dir)?;
    both!(dir, name, size(run, 1500), figure, run)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_mirrored_batter_reaches_toward_minus_x_and_the_extent_holds_every_arm() {
        let run = RallyFigure {
            title: "t".into(),
            poses: [TablePose::ORIGIN, TablePose::new(150.0, 0.0, -1.0).unwrap()],
            batter_length: 75.0,
            disk_radius: 4.0,
            reception: [(55.0, 35.0), (95.0, 35.0)],
            path: vec![(55.0, 60.0), (95.0, 35.0)],
            bats: vec![RallyBat {
                batter: 1,
                theta: 0.3,
                disk: (100.0, 25.0),
            }],
            passes: vec![],
        };
        let (x, y) = run.tip(1, 0.3);
        assert!((x - (150.0 - 75.0 * 0.3f64.cos())).abs() < 1e-12);
        assert!((y - 75.0 * 0.3f64.sin()).abs() < 1e-12);
        let (xr, yr) = run.extent();
        assert!(xr.start < 0.0 && xr.end > 150.0 && yr.end > 60.0 && yr.start < 0.0);
        let dir = std::env::temp_dir().join(format!("flatland-rally-fig-{}", std::process::id()));
        let files = write(&dir, "rally", &run).unwrap();
        assert!(files.iter().all(|f| f.metadata().unwrap().len() > 1000));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
