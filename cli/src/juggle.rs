//! `flatland juggle` and `flatland doa`: one-bat juggling in closed loop in
//! the model, and Figure 8's domain of attraction.

use clap::Args;
use flatland_core::plan::{DoaPoint, JuggleOptions, Method, doa, juggle};
use serde::Serialize;

use crate::Failure;
use crate::args::{self, LimitArgs, ModelArgs};
use crate::plan::method_of;

/// Juggle the disk with one-bat plans, replanning at each apex.
#[derive(Debug, Args)]
pub struct JuggleArgs {
    /// Initial state (an apex, or the disk dropped from rest).
    #[arg(long, allow_hyphen_values = true)]
    pub state: String,
    /// Number of bats.
    #[arg(long, default_value_t = 20)]
    pub bats: usize,
    /// fast (default) or paper.
    #[arg(long, default_value = "fast")]
    pub method: String,
    /// Apex point x,y, cm.
    #[arg(long, allow_hyphen_values = true, default_value = "35,35")]
    pub apex: String,
    /// Seed each apex's plan from the previous bat's controls (default:
    /// every plan cold, as the paper replans after a bat).
    #[arg(long)]
    pub warm: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub limits: LimitArgs,
}

fn options(
    method: &str,
    apex: &str,
    model: &ModelArgs,
    limits: &LimitArgs,
    bats: usize,
) -> Result<JuggleOptions, Failure> {
    let apex = args::numbers(apex, "--apex").map_err(Failure::input)?;
    let Ok(apex) = <[f64; 2]>::try_from(apex.as_slice()) else {
        return Err(Failure::Input("--apex needs 2 numbers x,y".into()));
    };
    if !apex.iter().all(|v| v.is_finite()) {
        return Err(Failure::Input("--apex must be finite".into()));
    }
    if bats == 0 {
        return Err(Failure::Input("--bats must be >= 1".into()));
    }
    Ok(JuggleOptions {
        bats,
        method: method_of(method).map_err(Failure::Input)?,
        apex,
        params: model.spec().validate().map_err(Failure::input)?,
        limits: limits.spec().validate().map_err(Failure::input)?,
        ..JuggleOptions::default()
    })
}

/// Run `flatland juggle`.
pub fn run_juggle(a: &JuggleArgs) -> Result<(), Failure> {
    let mut o = options(&a.method, &a.apex, &a.model, &a.limits, a.bats)?;
    o.warm = a.warm;
    let z0 = args::state(&a.state, "--state").map_err(Failure::input)?;
    if !z0.is_finite() {
        return Err(Failure::Input("--state must be finite".into()));
    }
    let r = juggle(&z0, &o);
    if a.json {
        return crate::print_json(&r);
    }
    println!(
        "{:>3} {:>8} {:>10} {:>10} {:>10} {:>10} {:>8}",
        "bat", "time s", "apex x", "apex y", "xd", "error cm", "warm"
    );
    for ap in &r.apexes {
        println!(
            "{:>3} {:>8.3} {:>10.4} {:>10.4} {:>10.4} {:>10.2e} {:>8?}",
            ap.bat, ap.time, ap.state[0], ap.state[1], ap.state[3], ap.position_error, ap.warm
        );
    }
    println!(
        "stop: {:?}; converged from bat {:?}",
        r.stop, r.converged_at
    );
    Ok(())
}

/// Figure 8: drop the disk from rest on a grid and juggle each.
#[derive(Debug, Args)]
pub struct DoaArgs {
    /// Only this method (default: both, fast and paper, side by side).
    #[arg(long)]
    pub method: Option<String>,
    /// Bats per point.
    #[arg(long, default_value_t = 25)]
    pub bats: usize,
    /// Apex point x,y, cm.
    #[arg(long, allow_hyphen_values = true, default_value = "35,35")]
    pub apex: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub limits: LimitArgs,
}

/// One method's map.
#[derive(Debug, Serialize)]
pub struct DoaMap {
    /// fast or paper.
    pub method: Method,
    /// Grid points that converged.
    pub converged: usize,
    /// Grid points in all.
    pub points: usize,
    /// Each point.
    pub grid: Vec<DoaPoint>,
}

/// The grid of Figure 8: x = 5..65, y = 10..65, every 5 cm.
pub fn figure8_grid() -> (Vec<f64>, Vec<f64>) {
    (
        (1..=13).map(|i| 5.0 * i as f64).collect(),
        (2..=13).map(|i| 5.0 * i as f64).collect(),
    )
}

/// Run `flatland doa`.
pub fn run_doa(a: &DoaArgs) -> Result<(), Failure> {
    let methods = match &a.method {
        Some(m) => vec![method_of(m).map_err(Failure::Input)?],
        None => vec![Method::Fast, Method::Paper],
    };
    let (xs, ys) = figure8_grid();
    let mut maps = Vec::new();
    for m in methods {
        let o = options(m.as_str(), &a.apex, &a.model, &a.limits, a.bats)?;
        let grid = doa(&xs, &ys, &o);
        maps.push(DoaMap {
            method: m,
            converged: grid.iter().filter(|p| p.converged_at.is_some()).count(),
            points: grid.len(),
            grid,
        });
    }
    if a.json {
        return crate::print_json(&maps);
    }
    for map in &maps {
        println!(
            "{} method: {}/{} converge within {} bats  (o converged, x not; y down the side, x along the bottom)",
            map.method.as_str(),
            map.converged,
            map.points,
            a.bats
        );
        for y in ys.iter().rev() {
            let row: String = xs
                .iter()
                .map(|x| {
                    let p = map.grid.iter().find(|p| p.x == *x && p.y == *y);
                    if p.is_some_and(|p| p.converged_at.is_some()) {
                        " o"
                    } else {
                        " x"
                    }
                })
                .collect();
            println!("{y:>4} {row}");
        }
        println!(
            "     {}",
            xs.iter()
                .map(|x| format!("{:>2}", (*x as i64) % 100))
                .collect::<String>()
        );
        for p in map.grid.iter().filter(|p| p.converged_at.is_none()) {
            println!(
                "  ({}, {}): {}",
                p.x,
                p.y,
                p.reason.as_deref().unwrap_or("?")
            );
        }
    }
    Ok(())
}
