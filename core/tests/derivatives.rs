//! The dual-number Jacobian of the forward map against central differences.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::{Controls, DiskState, Dual, Params, Real, forward};
use proptest::prelude::*;

fn final_state(p: &Params, z0: &DiskState, u: &[f64; 7]) -> Option<[f64; 6]> {
    forward(p, z0, &Controls::<f64, 3>::from_slice(u)?)
        .ok()
        .map(|f| f.final_state.to_array())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, max_global_rejects: 100_000, ..ProptestConfig::default() })]

    #[test]
    fn jacobian_matches_central_differences(
        du in prop::array::uniform7(-0.05..0.05_f64),
    ) {
        let p = Params::paper();
        let z0 = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
        let base = [1.189, 0.70019, 2.521, -0.27374, 1.278, 0.50980, 0.87];
        let u: [f64; 7] = core::array::from_fn(|i| base[i] + du[i]);
        let ud: [Dual<7>; 7] = core::array::from_fn(|i| Dual::var(u[i], i));
        let zd = DiskState::<Dual<7>>::lift(&z0);
        let Ok(fd) = forward(&p, &zd, &Controls::<Dual<7>, 3>::from_slice(&ud).unwrap()) else {
            return Err(TestCaseError::reject("no impact"));
        };
        // Values agree with the plain model exactly.
        let plain = final_state(&p, &z0, &u).unwrap();
        prop_assert_eq!(fd.final_state.to_array().map(|d| d.re()), plain);
        // A mode switch inside the difference stencil makes the difference
        // meaningless there: skip those points (rare).
        let modes = |u: &[f64; 7]| forward(&p, &z0, &Controls::<f64, 3>::from_slice(u).unwrap()).ok().map(|f| f.impacts.map(|i| i.mode));
        let m0 = modes(&u);
        // Central differences at h and h/2, combined by Richardson
        // extrapolation (error O(h^4) instead of O(h^2)). Near the edge of
        // the feasible region the map is steep (derivatives of 3e5): there
        // the plain difference at h = 1e-6 is off by 4e-4 relative from its
        // own truncation error while the dual-number value is right (found
        // by CI; the case is in derivatives.proptest-regressions).
        let h = 1e-6;
        for i in 0..7 {
            let shifted = |d: f64| {
                let mut v = u;
                v[i] += d;
                v
            };
            prop_assume!(modes(&shifted(h)) == m0 && modes(&shifted(-h)) == m0);
            let diff = |h: f64| {
                let (a, b) = (final_state(&p, &z0, &shifted(h)).unwrap(), final_state(&p, &z0, &shifted(-h)).unwrap());
                core::array::from_fn::<f64, 6, _>(|k| (a[k] - b[k]) / (2.0 * h))
            };
            let (coarse, fine) = (diff(h), diff(h / 2.0));
            for k in 0..6 {
                let numeric = (4.0 * fine[k] - coarse[k]) / 3.0;
                let exact = fd.final_state.to_array()[k].eps[i];
                prop_assert!((numeric - exact).abs() <= 1e-4 * (1.0 + exact.abs()), "d z{k} / d u{i}: {exact} vs {numeric}");
            }
        }
    }
}
