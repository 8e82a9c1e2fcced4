//! Drawing: each figure as PNG and SVG. Text is drawn with DejaVu Sans,
//! compiled in, so no system font or library is needed.

use std::path::{Path as FsPath, PathBuf};

use flatland_core::plan::{DoaPoint, JuggleReport, Plan};
use flatland_core::{Params, wrap_angle};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::data::{GOAL, ObjectiveMap, Path};
use crate::{FONT, e};

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
#[error("figure {name}: {message}")]
pub struct DrawError {
    /// Which figure.
    pub name: String,
    /// What went wrong.
    pub message: String,
}

/// The legend box every figure uses: white, bordered, at `pos`.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    c: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
    size: u32,
) -> Result<(), String> {
    c.configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, size))
        .draw()
        .map_err(e)
}

/// A chart with f64 cm on both axes.
pub(crate) type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A lower panel with one slot per item (pass, touchdown) along x, 1 to
/// `n`, and `y` in cm.
pub(crate) fn index_chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    caption: &str,
    n: usize,
    x_desc: &str,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, DB>, String> {
    let mut c = ChartBuilder::on(root)
        .caption(caption, (FONT, 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.5..(n as f64 + 0.5), y)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc("cm")
        .x_labels(n.min(30))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style((FONT, 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    Ok(c)
}

/// Make the output directory.
pub(crate) fn out_dir(dir: &std::path::Path) -> Result<(), DrawError> {
    std::fs::create_dir_all(dir).map_err(|x| DrawError {
        name: "output directory".into(),
        message: x.to_string(),
    })
}

/// A chart of the table plane: x and y in cm, labelled, no minor grid.
pub(crate) fn table_chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, DB>, String> {
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(x, y)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("x (cm)")
        .y_desc("y (cm)")
        .label_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    Ok(c)
}

/// Register the embedded font once (plotters keeps a global table).
pub fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// A colour for log10(g) in [lo, hi], in bands so that level sets read as
/// contours.
fn band(v: f64, lo: f64, hi: f64, bands: usize) -> RGBColor {
    let x = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
    let x = (x * bands as f64).floor() / bands as f64;
    // Viridis' anchors: dark blue (low) through green to yellow (high).
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let f = x * (STOPS.len() - 1) as f64;
    let i = (f.floor() as usize).min(STOPS.len() - 2);
    let w = f - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * w).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn contour<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    m: &ObjectiveMap,
    title: &str,
) -> Result<(), String> {
    let (lo, hi) = (m.t1[0], m.t1[m.t1.len() - 1]);
    let (main, bar) = root.split_horizontally(root.dim_in_pixel().0 - 110);
    let mut c = ChartBuilder::on(&main)
        .caption(title, (FONT, 20))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, lo..hi)
        .map_err(e)?;
    c.configure_mesh()
        .disable_mesh()
        .x_desc("t1: flight to the bat (s)")
        .y_desc("t2: flight after it (s)")
        .label_style((FONT, 14))
        .draw()
        .map_err(e)?;
    let logs: Vec<f64> =
        m.g.iter()
            .flatten()
            .filter(|v| v.is_finite())
            .map(|v| v.max(1e-12).log10())
            .collect();
    let lmin = logs.iter().cloned().fold(f64::INFINITY, f64::min).max(-6.0);
    let lmax = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let d = (hi - lo) / (m.t1.len() - 1) as f64;
    // One rectangle per run of equal colour along t2 (the bands make long
    // runs), which keeps the SVG small.
    let color_at = |i: usize, j: usize| {
        let v = m.g[i][j];
        if v.is_finite() {
            band(v.max(1e-12).log10(), lmin, lmax, 16)
        } else {
            RGBColor(230, 230, 230)
        }
    };
    let mut cells = Vec::new();
    for (i, &a) in m.t1.iter().enumerate() {
        let mut j0 = 0;
        for j in 1..=m.t2.len() {
            if j == m.t2.len() || color_at(i, j) != color_at(i, j0) {
                let (b0, b1) = (m.t2[j0] - d / 2.0, m.t2[j - 1] + d / 2.0);
                cells.push(Rectangle::new(
                    [(a - d / 2.0, b0), (a + d / 2.0, b1)],
                    color_at(i, j0).filled(),
                ));
                j0 = j;
            }
        }
    }
    c.draw_series(cells).map_err(e)?;
    let (t1, t2, g) = m.min;
    c.draw_series(std::iter::once(Text::new(
        "★",
        (t1, t2),
        (FONT, 26)
            .into_font()
            .color(&RED)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Center,
            )),
    )))
    .map_err(e)?
    .label(format!(
        "minimum g = {g:.3e} at t1 = {t1:.3} s, t2 = {t2:.3} s"
    ))
    .legend(|(x, y)| Circle::new((x + 8, y), 5, RED.filled()));
    c.draw_series(std::iter::once(Rectangle::new(
        [(lo, lo), (lo, lo)],
        RGBColor(230, 230, 230).filled(),
    )))
    .map_err(e)?
    .label("no impact (disk not approaching the batter)")
    .legend(|(x, y)| {
        Rectangle::new(
            [(x, y - 5), (x + 16, y + 5)],
            RGBColor(230, 230, 230).filled(),
        )
    });
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    // Colour bar: log10 g.
    let mut b = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(55)
        .margin_right(10)
        .y_label_area_size(55)
        .caption("log10 g", (FONT, 14))
        .build_cartesian_2d(0.0..1.0, lmin..lmax)
        .map_err(e)?;
    b.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style((FONT, 12))
        .draw()
        .map_err(e)?;
    let steps = 64;
    b.draw_series((0..steps).map(|k| {
        let v0 = lmin + (lmax - lmin) * k as f64 / steps as f64;
        let v1 = lmin + (lmax - lmin) * (k + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, v0), (1.0, v1)], band(v0, lmin, lmax, 16).filled())
    }))
    .map_err(e)?;
    Ok(())
}

/// The batter's contact surface at `theta`: from the pivot side to the
/// reach limit, offset h along its normal.
fn batter_line(theta: f64, length: f64) -> Vec<(f64, f64)> {
    let h = Params::paper().batter_offset();
    let (s, c) = theta.sin_cos();
    [0.0, length]
        .iter()
        .map(|&l| (l * c - h * s, l * s + h * c))
        .collect()
}

/// A polyline in chart coordinates.
type Line = Vec<(f64, f64)>;

/// The disk's outline and a radius along its orientation.
fn disk_outline(x: f64, y: f64, phi: f64) -> (Line, Line) {
    let r = Params::paper().radius();
    let ring = (0..=32)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 32.0;
            (x + r * a.cos(), y + r * a.sin())
        })
        .collect();
    (ring, vec![(x, y), (x + r * phi.cos(), y + r * phi.sin())])
}

fn plane<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    path: &Path,
    title: &str,
    goal: (f64, f64),
    every: f64,
) -> Result<(), String> {
    let mut c = table_chart(root, title, -5.0..80.0, -10.0..75.0)?;
    let blue = RGBColor(31, 119, 180);
    c.draw_series(LineSeries::new(
        path.z.iter().map(|z| (z.x, z.y)),
        blue.stroke_width(2),
    ))
    .map_err(e)?
    .label("disk centre path")
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    // The disk with a radius line showing phi, every `every` seconds.
    let mut next = 0.0;
    let grey = RGBColor(120, 120, 120);
    let mut shown = false;
    for (t, z) in path.t.iter().zip(&path.z) {
        if *t + 1e-9 >= next {
            next += every;
            let (ring, spoke) = disk_outline(z.x, z.y, z.phi);
            let s = c
                .draw_series([PathElement::new(ring, grey), PathElement::new(spoke, grey)])
                .map_err(e)?;
            if !shown {
                shown = true;
                s.label(format!("disk and its orientation phi, every {every} s"))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, grey));
            }
        }
    }
    let orange = RGBColor(255, 127, 14);
    for (k, (_, theta, _)) in path.bats.iter().enumerate() {
        let s = c
            .draw_series(std::iter::once(PathElement::new(
                batter_line(*theta, 70.0),
                orange.stroke_width(3),
            )))
            .map_err(e)?;
        if k == 0 {
            s.label("batter surface at each bat (to the 70 cm reach)")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(3))
                });
        }
    }
    c.draw_series(std::iter::once(Cross::new(goal, 8, RED.stroke_width(3))))
        .map_err(e)?
        .label(format!("goal ({}, {})", goal.0, goal.1))
        .legend(|(x, y)| Cross::new((x + 10, y), 6, RED.stroke_width(3)));
    c.draw_series(std::iter::once(Circle::new((0.0, 0.0), 4, BLACK.filled())))
        .map_err(e)?
        .label("batter pivot")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
    legend(&mut c, SeriesLabelPosition::UpperLeft, 13)?;
    Ok(())
}

type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

fn timeplot<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    ylabel: &str,
    series: &[Series<'_>],
    goals: &[(f64, RGBColor)],
    bats: &[f64],
) -> Result<(), String> {
    let t_end = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .fold(0.0, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for p in &s.1 {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    let pad = 0.05 * (hi - lo).max(1.0);
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end * 1.02, (lo - pad)..(hi + pad))
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("time (s)")
        .y_desc(ylabel)
        .label_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    for &t in bats {
        c.draw_series(std::iter::once(PathElement::new(
            vec![(t, lo - pad), (t, hi + pad)],
            BLACK.mix(0.25),
        )))
        .map_err(e)?;
    }
    for (name, pts, color) in series {
        let color = *color;
        c.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(e)?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    for (v, color) in goals {
        c.draw_series(std::iter::once(Cross::new(
            (t_end, *v),
            7,
            color.stroke_width(3),
        )))
        .map_err(e)?;
    }
    c.draw_series(std::iter::once(Cross::new(
        (t_end, goals.first().map_or(0.0, |g| g.0)),
        7,
        BLACK.stroke_width(1),
    )))
    .map_err(e)?
    .label("goal at the end (x marks); grey lines: bats")
    .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

fn doa_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[DoaPoint],
    title: &str,
) -> Result<(), String> {
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 18))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..100.0, 5.0..70.0)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("drop x (cm)")
        .y_desc("drop y (cm)")
        .label_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    let green = RGBColor(44, 160, 44);
    let kinds: [(&str, RGBColor); 3] = [
        ("no feasible plan", RGBColor(214, 39, 40)),
        ("plan breaks a limit", RGBColor(148, 103, 189)),
        ("did not settle in time", RGBColor(140, 86, 75)),
    ];
    let kind = |p: &DoaPoint| -> usize {
        let r = p.reason.as_deref().unwrap_or("");
        if r.contains("feasible") || r.contains("refused") || r.contains("plan failed") {
            0
        } else if r.contains("limit") || r.contains("break") || r.contains("violat") {
            1
        } else {
            2
        }
    };
    c.draw_series(
        points
            .iter()
            .filter(|p| p.converged_at.is_some())
            .map(|p| Circle::new((p.x, p.y), 5, green.filled())),
    )
    .map_err(e)?
    .label(format!(
        "converged ({})",
        points.iter().filter(|p| p.converged_at.is_some()).count()
    ))
    .legend(move |(x, y)| Circle::new((x + 10, y), 5, green.filled()));
    for (k, (name, color)) in kinds.iter().enumerate() {
        let color = *color;
        let these: Vec<&DoaPoint> = points
            .iter()
            .filter(|p| p.converged_at.is_none() && kind(p) == k)
            .collect();
        if these.is_empty() {
            continue;
        }
        c.draw_series(
            these
                .iter()
                .map(|p| Cross::new((p.x, p.y), 5, color.stroke_width(2))),
        )
        .map_err(e)?
        .label(format!("not converged: {name} ({})", these.len()))
        .legend(move |(x, y)| Cross::new((x + 10, y), 5, color.stroke_width(2)));
    }
    c.draw_series(std::iter::once(TriangleMarker::new(
        (35.0, 35.0),
        8,
        BLACK.filled(),
    )))
    .map_err(e)?
    .label("fixed point (35, 35)")
    .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    legend(&mut c, SeriesLabelPosition::UpperRight, 12)?;
    Ok(())
}

fn doa_pair<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fast: &[DoaPoint],
    paper: &[DoaPoint],
) -> Result<(), String> {
    let (l, r) = root.split_horizontally(root.dim_in_pixel().0 / 2);
    doa_panel(
        &l,
        fast,
        "Figure 8, ours: physics seeds + Levenberg-Marquardt",
    )?;
    doa_panel(&r, paper, "Figure 8, the paper's method: grid + BFGS")?;
    Ok(())
}

fn xy(path: &Path, f: impl Fn(&flatland_core::DiskState) -> f64) -> Vec<(f64, f64)> {
    path.t
        .iter()
        .zip(&path.z)
        .map(|(t, z)| (*t, f(z)))
        .collect()
}

/// Write every figure into `dir`; returns the files written.
pub fn write_all(
    dir: &FsPath,
    fig5: &ObjectiveMap,
    fig6: &ObjectiveMap,
    juggle: &(JuggleReport, Path),
    fast: &[DoaPoint],
    paper: &[DoaPoint],
    three: &(Plan, Path),
) -> Result<Vec<PathBuf>, DrawError> {
    crate::draw::out_dir(dir)?;
    let mut out = Vec::new();
    out.extend(both!(
        dir,
        "figure5",
        (900, 700),
        contour,
        fig5,
        "Figure 5: g over (t1, t2), thetad = 0.5 rad/s, c = (4, 4, 0, 0.5, 0.5, 0)"
    )?);
    out.extend(both!(
        dir,
        "figure6",
        (900, 700),
        contour,
        fig6,
        "Figure 6: g over (t1, t2), thetad = 0.5 rad/s, c = (4, 4, 400, 0.5, 0.5, 0.5)"
    )?);
    out.extend(both!(
        dir,
        "figure7",
        (800, 750),
        plane,
        &juggle.1,
        "Figure 7: one-bat juggle from (15, 60) at rest",
        (35.0, 35.0),
        0.5
    )?);
    out.extend(both!(dir, "figure8", (1400, 650), doa_pair, fast, paper)?);
    let (_, p) = three;
    out.extend(both!(
        dir,
        "figure9",
        (800, 750),
        plane,
        p,
        "Figure 9: three-bat from (40, 40, 0, 5, 20, 10)",
        (GOAL[0], GOAL[1]),
        0.25
    )?);
    let bats: Vec<f64> = p.bats.iter().map(|b| b.0).collect();
    let c1 = RGBColor(31, 119, 180);
    let c2 = RGBColor(255, 127, 14);
    let c3 = RGBColor(44, 160, 44);
    let pos: Vec<Series<'_>> = vec![
        ("x (cm)", xy(p, |z| z.x), c1),
        ("y (cm)", xy(p, |z| z.y), c2),
        ("phi mod 2 pi (rad)", xy(p, |z| wrap_angle(z.phi)), c3),
    ];
    out.extend(both!(
        dir,
        "figure10",
        (900, 600),
        timeplot,
        "Figure 10: position during the three-bat",
        "x, y (cm); phi (rad)",
        &pos,
        &[(GOAL[0], c1), (GOAL[1], c2), (GOAL[2], c3)],
        &bats
    )?);
    let vel: Vec<Series<'_>> = vec![
        ("xd (cm/s)", xy(p, |z| z.xd), c1),
        ("yd (cm/s)", xy(p, |z| z.yd), c2),
        ("phid (rad/s)", xy(p, |z| z.phid), c3),
    ];
    out.extend(both!(
        dir,
        "figure11",
        (900, 600),
        timeplot,
        "Figure 11: velocity during the three-bat",
        "xd, yd (cm/s); phid (rad/s)",
        &vel,
        &[(GOAL[3], c1), (GOAL[4], c2), (GOAL[5], c3)],
        &bats
    )?);
    Ok(out)
}
