//! Forward-map speed: one-bat and three-bat evaluation, as the planner calls
//! them in its inner loop. Run: `cargo bench -p flatland-core --bench forward`.

// criterion_group! and criterion_main! generate undocumented items; a
// benchmark that cannot build its fixed inputs should stop at once.
#![allow(missing_docs, clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use flatland_core::{Controls, DiskState, Params, Weights, forward, objective};

fn bench_forward(c: &mut Criterion) {
    let p = Params::paper();
    let z0 = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
    let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
    let u1 = Controls::<f64, 1>::from_slice(&[1.189, 0.70019, 0.9]).unwrap();
    let u3 =
        Controls::<f64, 3>::from_slice(&[1.189, 0.70019, 2.521, -0.27374, 1.278, 0.50980, 0.87])
            .unwrap();
    c.bench_function("one_bat_forward", |b| {
        b.iter(|| forward(&p, black_box(&z0), black_box(&u1)).map(|f| f.final_state))
    });
    c.bench_function("three_bat_forward", |b| {
        b.iter(|| forward(&p, black_box(&z0), black_box(&u3)).map(|f| f.final_state))
    });
    c.bench_function("three_bat_objective", |b| {
        b.iter(|| {
            forward(&p, black_box(&z0), black_box(&u3))
                .map(|f| objective(&Weights::THREE_BAT, p.gyration_sq(), &f.final_state, &goal))
        })
    });
}

criterion_group!(benches, bench_forward);
criterion_main!(benches);
