//! The hopper figure: a course run drawn to scale (cm on both axes, one
//! scale): the stones, the body's true path, the body and its leg at each
//! touchdown, and where each flight meant to put the foot (its plan's first
//! hop, or the fallback's own prediction) against where the foot came down;
//! below, that difference per touchdown, which is too small to see on the
//! course's scale.
//!
//! The run's data ([`HopperRun`]) is plain numbers, filled by whoever flew
//! it (`flatland hop --figure`, `flatland figures`); this crate does not
//! depend on the controller or the simulator.

use std::path::{Path as FsPath, PathBuf};

use flatland_core::hopper::{BodyState, Stone};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::draw::{DrawError, index_chart, legend, out_dir, table_chart};
use crate::e;

/// One touchdown as flown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunTouchdown {
    /// The body just before it.
    pub body: BodyState,
    /// The leg's world angle then, rad (from the downward vertical,
    /// positive toward +x).
    pub alpha: f64,
    /// The stone landed on.
    pub stone: usize,
    /// Where the foot came down, cm.
    pub foot_x: f64,
    /// It was the stone the course wanted at that hop.
    pub on_stone: bool,
}

/// Where a flight meant to put the foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunAim {
    /// The touchdown it was for (0-based: the touchdowns before it).
    pub hop: usize,
    /// The stone.
    pub stone: usize,
    /// cm.
    pub foot_x: f64,
    /// From a plan (true) or the fallback law (false).
    pub from_plan: bool,
}

/// A course run, as the figure draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct HopperRun {
    /// The caption.
    pub title: String,
    /// The course's stones (finite edges).
    pub stones: Vec<Stone>,
    /// Leg length L, cm.
    pub leg_length: f64,
    /// Hip offset d from the centre of mass, cm.
    pub hip_offset: f64,
    /// The body's radius, cm (drawn as a circle).
    pub body_radius: f64,
    /// The centre of mass's true path, (x, y) cm.
    pub path: Vec<(f64, f64)>,
    /// Every touchdown.
    pub touchdowns: Vec<RunTouchdown>,
    /// Every flight's aim.
    pub aims: Vec<RunAim>,
    /// Where the body was when it fell, if it did, and why.
    pub fall: Option<((f64, f64), String)>,
}

impl HopperRun {
    /// The hip and the foot for body `z` with the leg at world angle
    /// `alpha` (DESIGN.md: hip = CoM + (-d sin phi, d cos phi), foot = hip
    /// + L (sin alpha, -cos alpha)).
    pub fn leg(&self, z: &BodyState, alpha: f64) -> ((f64, f64), (f64, f64)) {
        let (sp, cp) = z.phi.sin_cos();
        let hip = (z.x - self.hip_offset * sp, z.y + self.hip_offset * cp);
        let (sa, ca) = alpha.sin_cos();
        (
            hip,
            (hip.0 + self.leg_length * sa, hip.1 - self.leg_length * ca),
        )
    }

    /// The drawn extent, cm: every stone, the path and the legs, with a
    /// margin; the bottom a little below the lowest top.
    pub fn extent(&self) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let mut xs: Vec<f64> = self.path.iter().map(|p| p.0).collect();
        let mut ys: Vec<f64> = self.path.iter().map(|p| p.1).collect();
        for s in &self.stones {
            xs.extend([s.x_left, s.x_right].iter().filter(|v| v.is_finite()));
            ys.push(s.top);
        }
        for t in &self.touchdowns {
            let (hip, foot) = self.leg(&t.body, t.alpha);
            xs.extend([hip.0, foot.0]);
            ys.extend([hip.1, foot.1]);
        }
        let lo_hi = |v: &[f64]| {
            v.iter()
                .filter(|x| x.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                })
        };
        let (x0, x1) = lo_hi(&xs);
        let (y0, y1) = lo_hi(&ys);
        let (x0, x1, y0, y1) = if x0.is_finite() && y0.is_finite() {
            (x0, x1, y0, y1)
        } else {
            (0.0, 1.0, 0.0, 1.0)
        };
        let m = 0.04 * (x1 - x0).max(y1 - y0).max(10.0);
        (
            (x0 - m)..(x1 + m),
            (y0 - m - self.body_radius)..(y1 + m + self.body_radius),
        )
    }
}

/// The picture's size in pixels for one scale on both axes: `width` wide,
/// the course as tall as the extent needs (at least 380, at most 1100 px;
/// past that the width shrinks), and the foot-error panel below.
pub fn size(run: &HopperRun, width: u32) -> (u32, u32) {
    let (x, y) = run.extent();
    // The chart's own margins: axis labels, caption, legend.
    let (extra_w, extra_h) = (80.0, 110.0);
    let scale = (f64::from(width) - extra_w) / (x.end - x.start);
    let h = (y.end - y.start) * scale + extra_h;
    let (w, h) = if h > 1100.0 {
        let scale = (1100.0 - extra_h) / (y.end - y.start);
        (((x.end - x.start) * scale + extra_w) as u32, 1100)
    } else {
        (width, h.max(380.0) as u32)
    };
    (w, h + ERROR_PANEL)
}

/// The height of the lower panel (foot errors per hop), px.
const ERROR_PANEL: u32 = 240;

impl HopperRun {
    /// For each aim whose touchdown happened: (hop, flown foot x - aimed
    /// foot x in cm, from a plan); an aim at another stone than the one
    /// landed on is left out.
    pub fn foot_errors(&self) -> Vec<(usize, f64, bool)> {
        self.aims
            .iter()
            .filter_map(|a| {
                let t = self.touchdowns.get(a.hop)?;
                (t.stone == a.stone).then_some((a.hop, t.foot_x - a.foot_x, a.from_plan))
            })
            .collect()
    }
}

fn course<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &HopperRun,
) -> Result<(), String> {
    let (top_area, bottom) = root.split_vertically(root.dim_in_pixel().1 - ERROR_PANEL);
    plan_view(&top_area, run)?;
    errors(&bottom, run)
}

fn errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &HopperRun,
) -> Result<(), String> {
    let errs = run.foot_errors();
    let worst = errs.iter().map(|x| x.1.abs()).fold(0.5, f64::max) * 1.15;
    let n = run.touchdowns.len().max(1);
    let mut c = index_chart(
        root,
        "flown foothold minus aimed foothold, per touchdown",
        n,
        "touchdown",
        -worst..worst,
    )?;
    c.draw_series(std::iter::once(PathElement::new(
        vec![(0.5, 0.0), (n as f64 + 0.5, 0.0)],
        BLACK.stroke_width(1),
    )))
    .map_err(e)?;
    let green = RGBColor(44, 160, 44);
    let red = RGBColor(214, 39, 40);
    for from_plan in [true, false] {
        let colour = if from_plan { green } else { red };
        let pts: Vec<(f64, f64)> = errs
            .iter()
            .filter(|x| x.2 == from_plan)
            .map(|x| (x.0 as f64 + 1.0, x.1))
            .collect();
        if pts.is_empty() {
            continue;
        }
        c.draw_series(
            pts.iter()
                .map(|&p| PathElement::new(vec![(p.0, 0.0), p], colour.stroke_width(3))),
        )
        .map_err(e)?;
        c.draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
            .map_err(e)?
            .label(if from_plan {
                "on a plan"
            } else {
                "on the fallback"
            })
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
    }
    if !errs.is_empty() {
        legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    }
    Ok(())
}

fn plan_view<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &HopperRun,
) -> Result<(), String> {
    let (xr, yr) = run.extent();
    let bottom = yr.start;
    let mut c = table_chart(root, &run.title, xr.clone(), yr)?;
    let stone = RGBColor(150, 150, 150);
    for (k, s) in run.stones.iter().enumerate() {
        let (l, r) = (s.x_left.max(xr.start), s.x_right.min(xr.end));
        let drawn = c
            .draw_series(std::iter::once(Rectangle::new(
                [(l, bottom), (r, s.top)],
                stone.mix(0.55).filled(),
            )))
            .map_err(e)?;
        if k == 0 {
            drawn.label("stones").legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], stone.filled())
            });
        }
        c.draw_series(std::iter::once(Text::new(
            format!("{k}"),
            (0.5 * (l + r), s.top - 1.5),
            (crate::FONT, 14).into_font().color(&BLACK),
        )))
        .map_err(e)?;
    }
    let blue = RGBColor(31, 119, 180);
    c.draw_series(LineSeries::new(
        run.path.iter().copied(),
        blue.stroke_width(2),
    ))
    .map_err(e)?
    .label("body's centre of mass (true path)")
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    let orange = RGBColor(255, 127, 14);
    let body = RGBColor(90, 90, 90);
    for (k, t) in run.touchdowns.iter().enumerate() {
        let (hip, foot) = run.leg(&t.body, t.alpha);
        let ring: Vec<(f64, f64)> = (0..=32)
            .map(|i| {
                let a = std::f64::consts::TAU * f64::from(i) / 32.0;
                (
                    t.body.x + run.body_radius * a.cos(),
                    t.body.y + run.body_radius * a.sin(),
                )
            })
            .collect();
        c.draw_series([
            PathElement::new(ring, body.stroke_width(1)),
            PathElement::new(vec![(t.body.x, t.body.y), hip], body.stroke_width(1)),
        ])
        .map_err(e)?;
        let s = c
            .draw_series(std::iter::once(PathElement::new(
                vec![hip, foot],
                orange.stroke_width(3),
            )))
            .map_err(e)?;
        if k == 0 {
            s.label("body and leg at each touchdown")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(3))
                });
        }
    }
    let top = |i: usize| run.stones.get(i).map_or(0.0, |s| s.top);
    let green = RGBColor(44, 160, 44);
    let red = RGBColor(214, 39, 40);
    let (mut plan_shown, mut fall_shown) = (false, false);
    for a in &run.aims {
        let colour = if a.from_plan { green } else { red };
        let s = c
            .draw_series(std::iter::once(TriangleMarker::new(
                (a.foot_x, top(a.stone) + 1.2),
                6,
                colour.filled(),
            )))
            .map_err(e)?;
        let first = if a.from_plan {
            &mut plan_shown
        } else {
            &mut fall_shown
        };
        if !*first {
            *first = true;
            s.label(if a.from_plan {
                "planned foothold (the plan's first hop)"
            } else {
                "fallback's foothold (its own prediction)"
            })
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, colour.filled()));
        }
    }
    let mut shown = false;
    for t in &run.touchdowns {
        let colour = if t.on_stone { BLACK } else { red };
        let s = c
            .draw_series(std::iter::once(Cross::new(
                (t.foot_x, top(t.stone)),
                5,
                colour.stroke_width(2),
            )))
            .map_err(e)?;
        if !shown {
            shown = true;
            s.label("flown foothold (red: off the wanted stone)")
                .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
        }
    }
    if let Some((at, why)) = &run.fall {
        c.draw_series(std::iter::once(Circle::new(*at, 8, red.stroke_width(3))))
            .map_err(e)?
            .label(format!("fall: {why}"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, red.stroke_width(3)));
    }
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

/// Write the run as `<dir>/<name>.png` and `.svg`.
pub fn write(dir: &FsPath, name: &str, run: &HopperRun) -> Result<Vec<PathBuf>, DrawError> {
    out_dir(dir)?;
    both!(dir, name, size(run, 1500), course, run)
}
