//! Planner speed: one-bat and three-bat, cold and warm, fast and paper.
//! Run: `cargo bench -p flatland-core --bench plan`. `flatland bench`
//! measures the same over whole seeded sets, with success rates.

// criterion_group! and criterion_main! generate undocumented items; a
// benchmark that cannot build its fixed inputs should stop at once.
#![allow(missing_docs, clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use flatland_core::plan::{Method, PlanRequest, Pool, benchset, plan, plan_with};
use flatland_core::{DiskState, Weights};

fn bench_plan(c: &mut Criterion) {
    let apex = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
    let one = PlanRequest::new(
        DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]),
        apex,
        1,
    );
    let one_plan = plan(&one).unwrap();
    let one_warm = benchset::perturbed(&one, &one_plan, 0.001, 0.1, 1.0);

    let mut fig9 = PlanRequest::new(
        DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]),
        DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]),
        3,
    );
    fig9.weights = Some(Weights::THREE_BAT);
    let case = benchset::reachable(1, 3, 7).remove(0).request;
    let case_plan = plan(&case).unwrap();
    let case_warm = benchset::perturbed(&case, &case_plan, 0.001, 0.1, 1.0);

    c.bench_function("one_bat_cold_fast", |b| b.iter(|| plan(black_box(&one))));
    c.bench_function("one_bat_warm_fast", |b| {
        b.iter(|| plan(black_box(&one_warm)))
    });
    c.bench_function("three_bat_cold_fast_reachable", |b| {
        b.iter(|| plan(black_box(&case)))
    });
    c.bench_function("three_bat_warm_fast_reachable", |b| {
        b.iter(|| plan(black_box(&case_warm)))
    });
    // The same plans with one helper thread (the service's default on two
    // cores): the same answers, sooner.
    let pool = Pool::new(1).unwrap();
    c.bench_function("one_bat_cold_fast_helper", |b| {
        b.iter(|| plan_with(black_box(&one), &mut || false, &pool))
    });
    c.bench_function("three_bat_cold_fast_reachable_helper", |b| {
        b.iter(|| plan_with(black_box(&case), &mut || false, &pool))
    });
    let mut g = c.benchmark_group("slow");
    g.sample_size(10);
    g.bench_function("three_bat_cold_fast_figure9", |b| {
        b.iter(|| plan(black_box(&fig9)))
    });
    g.bench_function("three_bat_cold_fast_figure9_helper", |b| {
        b.iter(|| plan_with(black_box(&fig9), &mut || false, &pool))
    });
    // A goal only the second round of seeds reaches (a bat on a rising
    // disk): the first round's first pass, then the second round.
    let rising = benchset::reachable(101, 3, 11).remove(100).request;
    g.bench_function("three_bat_cold_fast_second_round_helper", |b| {
        b.iter(|| plan_with(black_box(&rising), &mut || false, &pool))
    });
    let mut paper = fig9.clone();
    paper.method = Method::Paper;
    g.bench_function("three_bat_cold_paper_figure9", |b| {
        b.iter(|| plan(black_box(&paper)))
    });
    g.finish();
}

criterion_group!(benches, bench_plan);
criterion_main!(benches);
