//! Bad actions: a buffer of the wrong length, or a NaN action for one env,
//! is a typed error naming the buffer or the env, and no env is stepped, so
//! no env's state is corrupted by another's bad action.

use race_env::{EnvConfig, RaceError, RaceVecEnv, StepBuffers, Track, VecEnv};

#[test]
fn wrong_length_and_nan_actions_are_rejected_without_stepping() {
    let mut env = RaceVecEnv::new(EnvConfig::for_track(Track::splits()), 3, 0).unwrap();
    let mut out = StepBuffers::new(3, env.obs_dim());
    env.reset(&mut out.obs).unwrap();
    let before: Vec<_> = (0..3).map(|i| *env.state(i)).collect();
    let e = env.step(&[0.0; 11], &mut out).unwrap_err();
    assert!(
        matches!(
            e,
            RaceError::BufferLength {
                what: "actions",
                expected: 12,
                got: 11
            }
        ),
        "{e}"
    );
    let mut a = vec![0.0f32; 12];
    a[6] = f32::NAN; // env 1, component 2
    let e = env.step(&a, &mut out).unwrap_err();
    assert!(
        matches!(
            e,
            RaceError::NonFiniteAction {
                env: 1,
                component: 2,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("env 1"));
    let after: Vec<_> = (0..3).map(|i| *env.state(i)).collect();
    assert_eq!(before, after);
    // Good actions still work afterwards.
    env.step(&[0.0; 12], &mut out).unwrap();
    let mut small = StepBuffers::new(2, env.obs_dim());
    assert!(matches!(
        env.step(&[0.0; 12], &mut small),
        Err(RaceError::BufferLength { what: "obs", .. })
    ));
}
