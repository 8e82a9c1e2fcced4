//! Bad input gets a typed error, never a panic or a NaN.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::{Controls, DiskState, Input, ModelError, Params, forward, simulate};

const Z0: [f64; 6] = [40.0, 40.0, 0.0, 5.0, 20.0, 10.0];
const U: [f64; 7] = [1.189, 0.70019, 2.521, -0.27374, 1.278, 0.50980, 0.87];

fn run(z0: [f64; 6], u: &[f64]) -> Result<DiskState, ModelError> {
    simulate(&Params::paper(), &DiskState::from_array(z0), u).map(|t| t.final_state)
}

#[test]
fn nan_and_infinite_inputs_are_named() {
    let mut z = Z0;
    z[4] = f64::NAN;
    assert_eq!(
        run(z, &U),
        Err(ModelError::NonFinite {
            what: Input::State(4)
        })
    );
    let mut u = U;
    u[3] = f64::INFINITY;
    assert_eq!(
        run(Z0, &u),
        Err(ModelError::NonFinite {
            what: Input::Control(4)
        })
    );
    let c = Controls::<f64, 3>::from_slice(&u).unwrap();
    assert!(matches!(
        forward(&Params::paper(), &DiskState::from_array(Z0), &c),
        Err(ModelError::NonFinite { .. })
    ));
}

#[test]
fn zero_or_negative_flights_are_refused() {
    let mut u = U;
    u[2] = 0.0;
    assert_eq!(
        run(Z0, &u),
        Err(ModelError::NonPositiveFlight {
            flight: 2,
            value: 0.0
        })
    );
    u[2] = U[2];
    u[6] = -0.1;
    assert_eq!(
        run(Z0, &u),
        Err(ModelError::NonPositiveFlight {
            flight: 4,
            value: -0.1
        })
    );
}

#[test]
fn controls_of_the_wrong_shape_are_refused() {
    assert_eq!(run(Z0, &U[..6]), Err(ModelError::ControlsShape { len: 6 }));
    assert_eq!(run(Z0, &[]), Err(ModelError::ControlsShape { len: 0 }));
    assert!(Controls::<f64, 3>::from_slice(&U[..5]).is_none());
}

#[test]
fn disk_inside_the_batter_is_refused() {
    // Starts at (1, 5): sqrt(26) < R + h = 6, falling from rest for 0.01 s.
    let err = run([1.0, 5.0, 0.0, 0.0, 0.0, 0.0], &[0.01, 0.5, 0.5]).unwrap_err();
    assert!(
        matches!(err, ModelError::InsideBatter { bat: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("within R + h"));
}

#[test]
fn disk_moving_away_is_refused() {
    // Thrown up hard and hit 0.2 s later while still rising away.
    let err = run([30.0, 20.0, 0.0, 0.0, 80.0, 0.0], &[0.2, 0.0, 0.5]).unwrap_err();
    assert!(
        matches!(err, ModelError::NotApproaching { bat: 1, .. }),
        "{err}"
    );
}

#[test]
fn no_result_is_ever_nan() {
    // Extreme but finite inputs give finite outputs or typed errors.
    for z in [
        [1e6, 1e6, 1e6, 1e6, -1e6, 1e6],
        [7.0, 0.0, 0.0, 0.0, -1e-12, 0.0],
    ] {
        if let Ok(zf) = run(z, &[1e-9, 2.9, 1e-9]) {
            assert!(zf.is_finite(), "{zf:?}");
        }
    }
}
