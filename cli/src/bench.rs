//! `flatland bench`: the planners' speed and success, both methods side by
//! side in one run, on seeded sets of goals reachable by construction.

use std::time::Instant;

use clap::Args;
use flatland_core::plan::hop::{HopPlan, HopRequest, plan_hops_with};
use flatland_core::plan::{
    Method, Plan, PlanRequest, PlannerOptions, Pool, WarmOutcome, benchset, plan_with,
};
use serde::Serialize;

use crate::Failure;

/// Measure planning speed and success (`bench`), or round trips through
/// the service (`bench rtt`).
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure: planner (default), hopper, rtt, load (N clients
    /// against P planners for T seconds), loop (the bridge's 1 kHz loop in
    /// a juggle over zenoh: tick jitter, estimate to applied plan), or demo
    /// (the demo run --runs times, seeds 1..=N: its outcome as a
    /// distribution).
    #[arg(default_value = "planner")]
    pub what: String,
    /// rtt: round trips per latency row.
    #[arg(long, default_value_t = 2000)]
    pub rounds: usize,
    /// load: planners serving (in this process, one session each; with
    /// --processes, `flatland serve` processes).
    #[arg(long, default_value_t = 2)]
    pub planners: usize,
    /// load: run each planner as a `flatland serve` process of its own.
    #[arg(long)]
    pub processes: bool,
    /// load: query workers per planner.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// load: the clients' routing, spread (one planner per query) or
    /// shared (every planner computes every query).
    #[arg(long, default_value = "spread")]
    pub routing: String,
    /// load: three-bat plans instead of one-bat.
    #[arg(long)]
    pub three: bool,
    /// load: print throughput and memory every 10 s (for long runs).
    #[arg(long)]
    pub soak: bool,
    /// rtt, load: concurrent clients in the throughput run.
    #[arg(long, default_value_t = 8)]
    pub clients: usize,
    /// rtt: seconds of the throughput run; loop: seconds of juggling.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Three-bat goals in the set (at least 40).
    #[arg(long, default_value_t = 40)]
    pub cases: usize,
    /// Seed of the set.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Skip the paper method (it takes about 0.2 s a three-bat plan).
    #[arg(long)]
    pub fast_only: bool,
    /// Fast: flight-time candidates per flight (N >= 2).
    #[arg(long)]
    pub times: Option<usize>,
    /// Fast: batter-velocity candidates per bat (N >= 2).
    #[arg(long)]
    pub rates: Option<usize>,
    /// Fast: Levenberg–Marquardt starts.
    #[arg(long)]
    pub starts: Option<usize>,
    /// planner, hopper: threads a cold plan's starts run on, the caller's
    /// included (default: one per core; 1: the caller's alone). The plans
    /// are the same with any number.
    #[arg(long)]
    pub threads: Option<usize>,
    /// demo: runs of the demo (seeds 1..=N, in sequence).
    #[arg(long, default_value_t = 10)]
    pub runs: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Timing statistics, microseconds.
#[derive(Debug, Serialize)]
pub struct Stats {
    /// What was timed.
    pub name: String,
    /// Plans timed.
    pub count: usize,
    /// Median solve time, us.
    pub median_us: f64,
    /// 90th percentile, us.
    pub p90_us: f64,
    /// 99th percentile, us (nearest rank: with 40 plans, the slowest).
    pub p99_us: f64,
    /// Slowest, us.
    pub max_us: f64,
    /// Fraction of plans exact (g <= 1e-9).
    pub exact_fraction: f64,
    /// Fraction of plans feasible.
    pub feasible_fraction: f64,
    /// Fraction of warm starts that hit (warm rows only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warm_hit_fraction: Option<f64>,
    /// Median model evaluations.
    pub median_evaluations: u64,
}

/// What a row counts of one plan, for any system.
#[derive(Debug, Clone, Copy)]
struct Run {
    exact: bool,
    feasible: bool,
    warm: WarmOutcome,
    evaluations: u64,
}

impl From<&Plan> for Run {
    fn from(p: &Plan) -> Self {
        Self {
            exact: p.exact,
            feasible: p.feasible,
            warm: p.warm,
            evaluations: p.evaluations,
        }
    }
}

impl From<&HopPlan> for Run {
    fn from(p: &HopPlan) -> Self {
        Self {
            exact: p.exact,
            feasible: p.feasible,
            warm: p.warm,
            evaluations: p.evaluations,
        }
    }
}

/// A planning error counts as neither exact nor feasible.
const FAILED: Run = Run {
    exact: false,
    feasible: false,
    warm: WarmOutcome::Cold,
    evaluations: 0,
};

fn stats<P>(name: &str, runs: &[(f64, P)]) -> Stats
where
    for<'a> &'a P: Into<Run>,
{
    let runs: Vec<(f64, Run)> = runs.iter().map(|(us, p)| (*us, p.into())).collect();
    stats_of(name, &runs)
}

fn stats_of(name: &str, runs: &[(f64, Run)]) -> Stats {
    let t = flatland_core::stats::sorted(runs.iter().map(|(us, _)| *us).collect());
    let mut e: Vec<u64> = runs.iter().map(|(_, p)| p.evaluations).collect();
    e.sort_unstable();
    let n = runs.len().max(1) as f64;
    let q = |v: &[f64], f: f64| flatland_core::stats::percentile(v, f).unwrap_or(f64::NAN);
    let warm = runs
        .iter()
        .filter(|(_, p)| p.warm != WarmOutcome::Cold)
        .count();
    Stats {
        name: name.into(),
        count: runs.len(),
        median_us: q(&t, 0.5),
        p90_us: q(&t, 0.9),
        p99_us: q(&t, 0.99),
        max_us: t.last().copied().unwrap_or(f64::NAN),
        exact_fraction: runs.iter().filter(|(_, p)| p.exact).count() as f64 / n,
        feasible_fraction: runs.iter().filter(|(_, p)| p.feasible).count() as f64 / n,
        warm_hit_fraction: (warm > 0).then(|| {
            runs.iter()
                .filter(|(_, p)| p.warm == WarmOutcome::Hit)
                .count() as f64
                / warm as f64
        }),
        median_evaluations: e.get(e.len() / 2).copied().unwrap_or(0),
    }
}

/// Solve time of one request, best of `repeats` (plans are deterministic,
/// so repeats only remove scheduling noise).
fn timed(req: &PlanRequest, repeats: usize, pool: &Pool) -> Option<(f64, Plan)> {
    let mut best: Option<(f64, Plan)> = None;
    for _ in 0..repeats {
        let t = Instant::now();
        let p = plan_with(req, &mut || false, pool).ok()?;
        let us = t.elapsed().as_secs_f64() * 1e6;
        if best.as_ref().is_none_or(|(b, _)| us < *b) {
            best = Some((us, p));
        }
    }
    best
}

/// Run `flatland bench`.
pub fn run(a: &BenchArgs) -> Result<(), Failure> {
    match a.what.as_str() {
        "planner" | "hopper" => {}
        "rtt" => return crate::bench_rtt::run(a.rounds, a.clients, a.seconds, a.json),
        "loop" => return crate::rig::bench_loop(a.seconds, a.json),
        "demo" => return crate::rig::bench_demo(a.runs, a.json),
        "load" => {
            let routing = match a.routing.as_str() {
                "spread" => flatland_client::Routing::Spread,
                "shared" => flatland_client::Routing::Shared,
                other => {
                    return Err(Failure::Input(format!(
                        "--routing is spread or shared, not {other:?}"
                    )));
                }
            };
            return crate::bench_load::run(&crate::bench_load::LoadArgs {
                planners: a.planners,
                processes: a.processes,
                workers: a.workers,
                routing,
                clients: a.clients,
                seconds: a.seconds,
                three: a.three,
                soak: a.soak,
                json: a.json,
            });
        }
        other => {
            return Err(Failure::Input(format!(
                "bench measures planner, hopper, rtt, loop, load or demo, not {other:?}"
            )));
        }
    }
    if a.cases < 1 {
        return Err(Failure::Input("--cases must be >= 1".into()));
    }
    let mut opts = PlannerOptions::default();
    if let Some(v) = a.times {
        opts.fast_times_multi = v;
    }
    if let Some(v) = a.rates {
        opts.fast_rates_multi = v;
    }
    if let Some(v) = a.starts {
        opts.fast_starts = v;
    }
    let pool = match a.threads {
        Some(0) => return Err(Failure::Input("--threads must be >= 1".into())),
        Some(n) => Pool::new(n - 1),
        None => Pool::per_core(),
    }
    .map_err(|e| Failure::Input(format!("cannot start the planner's threads: {e}")))?;
    let mut rows = Vec::new();
    if a.what == "hopper" {
        hopper_rows(a, &mut rows, &pool);
        return print_rows(a, &rows);
    }

    // One-bat: juggle plans toward the apex (35, 35) from drops on a grid,
    // cold; then the same 1 ms later with a 1 mm / 1 cm/s error, warm.
    let one: Vec<PlanRequest> = benchset::drops(a.cases, a.seed)
        .into_iter()
        .map(|mut r| {
            r.options = opts;
            r
        })
        .collect();
    for method in [Method::Fast, Method::Paper] {
        if a.fast_only && method == Method::Paper {
            continue;
        }
        let mut cold = Vec::new();
        let mut warm = Vec::new();
        for r in &one {
            let mut r = r.clone();
            r.method = method;
            let Some((us, p)) = timed(&r, 3, &pool) else {
                continue;
            };
            let next = benchset::perturbed(&r, &p, 0.001, 0.1, 1.0);
            cold.push((us, p));
            if let Some(w) = timed(&next, 3, &pool) {
                warm.push(w);
            }
        }
        rows.push(stats(&format!("one-bat cold, {}", method.as_str()), &cold));
        rows.push(stats(
            &format!("one-bat warm after 1 ms, 1 mm, 1 cm/s, {}", method.as_str()),
            &warm,
        ));
    }

    // Three-bat: reachable goals, cold; then a warm replan 1 ms later with a
    // 1 mm / 1 cm/s estimate error.
    let cases = benchset::reachable(a.cases, 3, a.seed);
    for method in [Method::Fast, Method::Paper] {
        if a.fast_only && method == Method::Paper {
            continue;
        }
        let mut cold = Vec::new();
        let mut warm = Vec::new();
        for c in &cases {
            let mut r = c.request.clone();
            r.method = method;
            r.options = opts;
            let Some((us, p)) = timed(&r, if method == Method::Fast { 3 } else { 1 }, &pool) else {
                continue;
            };
            let next = benchset::perturbed(&r, &p, 0.001, 0.1, 1.0);
            cold.push((us, p));
            if let Some(w) = timed(&next, if method == Method::Fast { 3 } else { 1 }, &pool) {
                warm.push(w);
            }
        }
        rows.push(stats(
            &format!("three-bat cold, {}", method.as_str()),
            &cold,
        ));
        rows.push(stats(
            &format!(
                "three-bat warm after 1 ms, 1 mm, 1 cm/s, {}",
                method.as_str()
            ),
            &warm,
        ));
    }
    hopper_rows(a, &mut rows, &pool);
    print_rows(a, &rows)
}

fn timed_hop(req: &HopRequest, repeats: usize, pool: &Pool) -> (f64, Result<HopPlan, String>) {
    let mut best = (f64::INFINITY, Err(String::new()));
    for _ in 0..repeats {
        let t = Instant::now();
        let p = plan_hops_with(req, &mut || false, pool).map_err(|e| e.to_string());
        let us = t.elapsed().as_secs_f64() * 1e6;
        if us < best.0 {
            best = (us, p);
        }
    }
    best
}

/// The hopper's rows: flat ground with 3 hops, one hop, stepping stones
/// with 4 footholds (cold), and each replanned warm 1 ms later on the same
/// flight with a 1 mm / 1 cm/s estimate error. A planning error counts as
/// neither exact nor feasible.
fn hopper_rows(a: &BenchArgs, rows: &mut Vec<Stats>, pool: &Pool) {
    let sets = [
        (
            "hopper 3 hops, flat",
            benchset::hop_flat(a.cases, 3, a.seed),
        ),
        (
            "hopper one hop, flat",
            benchset::hop_flat(a.cases, 1, a.seed),
        ),
        (
            "hopper 4 hops, stepping stones",
            benchset::hop_stones(a.cases, 4, a.seed),
        ),
    ];
    for (name, cases) in sets {
        let mut cold = Vec::new();
        let mut warm = Vec::new();
        for c in &cases {
            let (us, p) = timed_hop(&c.request, 3, pool);
            match p {
                Ok(p) => {
                    let next = benchset::hop_perturbed(&c.request, &p, 0.001, 0.1, 1.0);
                    let (wus, w) = timed_hop(&next, 3, pool);
                    warm.push((wus, w.as_ref().map_or(FAILED, Run::from)));
                    cold.push((us, Run::from(&p)));
                }
                Err(_) => cold.push((us, FAILED)),
            }
        }
        rows.push(stats_of(&format!("{name}, cold"), &cold));
        rows.push(stats_of(
            &format!("{name}, warm after 1 ms, 1 mm, 1 cm/s"),
            &warm,
        ));
    }
}

fn print_rows(a: &BenchArgs, rows: &[Stats]) -> Result<(), Failure> {
    if a.json {
        return crate::print_json(&rows);
    }
    println!(
        "{:<48} {:>5} {:>11} {:>11} {:>11} {:>11} {:>7} {:>7} {:>6} {:>8}",
        "case", "n", "median us", "p90 us", "p99 us", "max us", "exact", "feas", "warm", "evals"
    );
    for s in rows {
        println!(
            "{:<48} {:>5} {:>11.1} {:>11.1} {:>11.1} {:>11.1} {:>6.1}% {:>6.1}% {:>6} {:>8}",
            s.name,
            s.count,
            s.median_us,
            s.p90_us,
            s.p99_us,
            s.max_us,
            100.0 * s.exact_fraction,
            100.0 * s.feasible_fraction,
            s.warm_hit_fraction
                .map_or("-".into(), |w| format!("{:.0}%", 100.0 * w)),
            s.median_evaluations
        );
    }
    Ok(())
}
