//! `flatland figures`: the paper's figures from our code, as PNG and SVG.

use clap::Args;
use flatland_core::Weights;
use flatland_core::plan::Method;
use flatland_figures::data;

use crate::Failure;

/// Write Figures 5 to 11 into a directory, the hopper figure (a run of the
/// hard course, flown by the controller on plans from an in-process planner
/// over zenoh on loopback: about 15 s) and the rally figure (four passes
/// between two rigs 150 cm apart, the same way: about 20 s).
#[derive(Debug, Args)]
pub struct FiguresArgs {
    /// Output directory (made if missing).
    #[arg(long, default_value = "docs/figures")]
    pub out: String,
    /// Points per side of the contour grids.
    #[arg(long, default_value_t = 240)]
    pub grid: usize,
}

/// Run `flatland figures`.
pub fn run(a: &FiguresArgs) -> Result<(), Failure> {
    if a.grid < 10 || a.grid > 2000 {
        return Err(Failure::Input("--grid must be 10..=2000".into()));
    }
    let fig5 = data::objective_map(Weights::ONE_BAT, a.grid);
    let fig6 = data::objective_map(Weights::THREE_BAT, a.grid);
    for (n, m) in [(5, &fig5), (6, &fig6)] {
        println!(
            "figure {n}: minimum g = {:.4e} at t1 = {:.4} s, t2 = {:.4} s",
            m.min.2, m.min.0, m.min.1
        );
    }
    let juggle = data::juggle_figure(20);
    let last = juggle.0.apexes.last();
    println!(
        "figure 7: {} bats, converged from bat {:?}, last apex {:.4} cm from (35, 35)",
        juggle.0.apexes.len(),
        juggle.0.converged_at,
        last.map_or(f64::NAN, |l| l.position_error)
    );
    let fast = data::doa_figure(Method::Fast, 25);
    let paper = data::doa_figure(Method::Paper, 25);
    for (name, m) in [("ours", &fast), ("paper's", &paper)] {
        println!(
            "figure 8, {name} method: {}/{} drops converge within 25 bats",
            m.iter().filter(|p| p.converged_at.is_some()).count(),
            m.len()
        );
    }
    let three = data::three_bat_figure().map_err(|e| Failure::Other(e.into()))?;
    let imp: Vec<String> = three
        .0
        .impacts
        .iter()
        .map(|i| format!("t {:.3} s theta {:.5}", i.time, i.theta()))
        .collect();
    println!(
        "figures 9-11: three-bat g = {:.2e}, bats {}",
        three.0.objective,
        imp.join("; ")
    );
    let files = flatland_figures::write_all(
        std::path::Path::new(&a.out),
        &fig5,
        &fig6,
        &juggle,
        &fast,
        &paper,
        &three,
    )
    .map_err(|e| Failure::Other(e.into()))?;
    for f in files {
        println!("wrote {}", f.display());
    }
    let course = flatland_hopper::Course::from_json(crate::hop::HARD_COURSE)
        .map_err(|e| Failure::Other(e.into()))?;
    let opts = flatland_scenarios::course::CourseOptions::default();
    let r = crate::hop::fly(&course, &opts)?;
    let worst = r
        .footholds
        .iter()
        .map(|f| f.edge_distance)
        .fold(f64::INFINITY, f64::min);
    println!(
        "hopper figure: the {:?} course, seed {}: {} hops, {} on the fallback, {}, nearest foot {:.2} cm inside its stone's edge",
        course.name,
        opts.seed,
        r.hops,
        r.controller.fallbacks,
        if r.finished {
            "finished"
        } else {
            "did not finish"
        },
        worst
    );
    let files = flatland_figures::hopper::write(
        std::path::Path::new(&a.out),
        "hopper",
        &crate::hop::figure_of(&course, &r, opts.noisy),
    )
    .map_err(|e| Failure::Other(e.into()))?;
    for f in files {
        println!("wrote {}", f.display());
    }
    let sc = flatland_scenarios::rally::RallyScenario {
        passes: 4,
        max_time: 60.0,
        ..flatland_scenarios::rally::RallyScenario::default()
    };
    let rt = crate::runtime()?;
    let run = rt
        .block_on(flatland_scenarios::rally::rally_demo(&sc, |_| {}))
        .map_err(Failure::scenario)?;
    println!(
        "rally figure: {} passes, {} drops, apex errors {:.2?} cm",
        run.passes.len(),
        run.drops,
        run.apex_errors_cm
    );
    let files = flatland_figures::rally::write(
        std::path::Path::new(&a.out),
        "rally",
        &flatland_scenarios::rally::rally_figure(&sc, &run),
    )
    .map_err(|e| Failure::Other(e.into()))?;
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
