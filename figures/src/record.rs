//! A recorded run (`flatland demo --record FILE`): one JSON object per
//! line, each with a `kind` and a time `t` on the rig's clock (s). The
//! format is documented in docs/record.md; [`plot`] draws a record.

use std::path::{Path as FsPath, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::draw::{DrawError, legend, table_chart};
use crate::{FONT, e};

/// One line of a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Line {
    /// A goal set by the demo.
    Goal {
        /// Rig time, s.
        t: f64,
        /// juggle or reach.
        mode: String,
        /// The goal state (juggle: x, y and zeros).
        goal: [f64; 6],
    },
    /// An estimate the bridge published.
    Estimate {
        /// Its stamp, s.
        t: f64,
        /// Sequence.
        seq: u64,
        /// Estimated state.
        state: [f64; 6],
        /// s since the last camera frame.
        age: f64,
    },
    /// A plan the planner published.
    Plan {
        /// The stamp of the estimate it answers, s.
        t: f64,
        /// The estimate it answers.
        estimate: u64,
        /// Planned bats: (time s, theta rad, theta_dot rad/s), rig clock.
        bats: Vec<[f64; 3]>,
        /// Its objective.
        objective: f64,
    },
    /// The bridge's status.
    Status {
        /// Stamp, s.
        t: f64,
        /// hold, tracking or recover.
        batter: String,
        /// Encoder angle, rad.
        theta: f64,
        /// The reference, rad.
        theta_desired: f64,
        /// Commanded torque, N m.
        torque: f64,
        /// Active faults.
        faults: Vec<String>,
    },
    /// The simulator's true state (every 10 ms).
    Truth {
        /// Rig time, s.
        t: f64,
        /// The disk (absent once lost).
        disk: Option<[f64; 6]>,
        /// Batter angle, rad.
        theta: f64,
    },
    /// A bat as it happened in the simulator.
    Bat {
        /// Rig time, s.
        t: f64,
        /// Batter angle, rad.
        theta: f64,
        /// Batter velocity, rad/s.
        theta_dot: f64,
        /// Disk before and after.
        pre: [f64; 6],
        /// After.
        post: [f64; 6],
    },
    /// The true apex after a bat.
    Apex {
        /// Rig time, s.
        t: f64,
        /// The state there.
        state: [f64; 6],
    },
}

/// Why a record could not be read.
#[derive(Debug, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct RecordError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

/// Parse a record; blank lines are skipped.
pub fn parse(text: &str) -> Result<Vec<Line>, RecordError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| RecordError {
                line: i + 1,
                message: e.to_string(),
            })
        })
        .collect()
}

/// Each apex's distance from the goal in force then: position, cm.
pub fn apex_distances(lines: &[Line]) -> Vec<(f64, f64, String)> {
    let mut goal: Option<([f64; 6], String)> = None;
    let mut out = Vec::new();
    for l in lines {
        match l {
            Line::Goal { goal: g, mode, .. } => goal = Some((*g, mode.clone())),
            Line::Apex { t, state } => {
                if let Some((g, mode)) = &goal {
                    out.push((*t, (state[0] - g[0]).hypot(state[1] - g[1]), mode.clone()));
                }
            }
            _ => {}
        }
    }
    out
}

fn run_path<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    lines: &[Line],
) -> Result<(), String> {
    let mut c = table_chart(
        root,
        "Recorded run: the disk's true path",
        -5.0..90.0,
        -10.0..85.0,
    )?;
    let blue = RGBColor(31, 119, 180);
    let pts: Vec<(f64, f64)> = lines
        .iter()
        .filter_map(|l| match l {
            Line::Truth { disk: Some(z), .. } => Some((z[0], z[1])),
            _ => None,
        })
        .collect();
    c.draw_series(LineSeries::new(pts, blue.stroke_width(1)))
        .map_err(e)?
        .label("disk centre (simulator truth)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    let orange = RGBColor(255, 127, 14);
    let bats: Vec<(f64, f64)> = lines
        .iter()
        .filter_map(|l| match l {
            Line::Bat { pre, .. } => Some((pre[0], pre[1])),
            _ => None,
        })
        .collect();
    c.draw_series(bats.iter().map(|p| Circle::new(*p, 4, orange.filled())))
        .map_err(e)?
        .label("where each bat happened")
        .legend(move |(x, y)| Circle::new((x + 10, y), 4, orange.filled()));
    let goals: Vec<(f64, f64)> = lines
        .iter()
        .filter_map(|l| match l {
            Line::Goal { goal, .. } => Some((goal[0], goal[1])),
            _ => None,
        })
        .collect();
    c.draw_series(goals.iter().map(|p| Cross::new(*p, 8, RED.stroke_width(3))))
        .map_err(e)?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 10, y), 6, RED.stroke_width(3)));
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

fn run_batter<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    lines: &[Line],
) -> Result<(), String> {
    let status: Vec<(f64, f64, f64)> = lines
        .iter()
        .filter_map(|l| match l {
            Line::Status {
                t,
                theta,
                theta_desired,
                ..
            } => Some((*t, *theta, *theta_desired)),
            _ => None,
        })
        .collect();
    let t_end = status.last().map_or(1.0, |s| s.0);
    let mut c = ChartBuilder::on(root)
        .caption("Recorded run: batter angle against its plan", (FONT, 20))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, -0.8..0.8)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("time (s)")
        .y_desc("batter angle theta (rad)")
        .label_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    let blue = RGBColor(31, 119, 180);
    let grey = RGBColor(150, 150, 150);
    c.draw_series(LineSeries::new(
        status.iter().map(|s| (s.0, s.2)),
        grey.stroke_width(3),
    ))
    .map_err(e)?
    .label("reference (the cubic to the planned bat)")
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(3)));
    c.draw_series(LineSeries::new(
        status.iter().map(|s| (s.0, s.1)),
        blue.stroke_width(1),
    ))
    .map_err(e)?
    .label("encoder")
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    // The last plan's target for each bat that happened, and the bat.
    let mut planned = Vec::new();
    let mut last: Option<[f64; 3]> = None;
    for l in lines {
        match l {
            Line::Plan { bats, .. } => last = bats.first().copied(),
            Line::Bat { .. } => {
                if let Some(b) = last.take() {
                    planned.push((b[0], b[1]));
                }
            }
            _ => {}
        }
    }
    c.draw_series(
        planned
            .iter()
            .map(|p| Cross::new(*p, 6, RED.stroke_width(2))),
    )
    .map_err(e)?
    .label("planned bat (time, angle)")
    .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    let orange = RGBColor(255, 127, 14);
    let bats: Vec<(f64, f64)> = lines
        .iter()
        .filter_map(|l| match l {
            Line::Bat { t, theta, .. } => Some((*t, *theta)),
            _ => None,
        })
        .collect();
    c.draw_series(bats.iter().map(|p| Circle::new(*p, 4, orange.filled())))
        .map_err(e)?
        .label("bat as it happened")
        .legend(move |(x, y)| Circle::new((x + 10, y), 4, orange.filled()));
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

fn run_distance<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    lines: &[Line],
) -> Result<(), String> {
    let d = apex_distances(lines);
    let n = d.len().max(1) as f64;
    let top = d.iter().map(|x| x.1).fold(1.0, f64::max) * 1.5;
    let mut c = ChartBuilder::on(root)
        .caption(
            "Recorded run: apex distance to the goal, per bat",
            (FONT, 20),
        )
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..n + 0.5, (0.01..top).log_scale())
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("bat")
        .y_desc("apex distance to the goal's (x, y) (cm)")
        .label_style((FONT, 14))
        .draw()
        .map_err(e)?;
    for (mode, color) in [
        ("juggle", RGBColor(31, 119, 180)),
        ("reach", RGBColor(214, 39, 40)),
    ] {
        let pts: Vec<(f64, f64)> = d
            .iter()
            .enumerate()
            .filter(|(_, x)| x.2 == mode)
            .map(|(i, x)| ((i + 1) as f64, x.1.max(0.011)))
            .collect();
        if pts.is_empty() {
            continue;
        }
        c.draw_series(pts.iter().map(|p| Circle::new(*p, 5, color.filled())))
            .map_err(e)?
            .label(format!("{mode} goal"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
    }
    legend(&mut c, SeriesLabelPosition::LowerLeft, 13)?;
    Ok(())
}

/// Draw a record: the path, the batter against its plan, the distance to
/// the goal per bat, as PNG and SVG in `dir`.
pub fn plot(lines: &[Line], dir: &FsPath) -> Result<Vec<PathBuf>, DrawError> {
    crate::draw::out_dir(dir)?;
    let mut out = both!(dir, "run_path", (800, 800), run_path, lines)?;
    out.extend(both!(dir, "run_batter", (1100, 550), run_batter, lines)?);
    out.extend(both!(dir, "run_distance", (800, 500), run_distance, lines)?);
    Ok(out)
}
