//! The student state s̄: no position or gates, the gyro and accelerometer
//! beside orientation and velocity, and the previous executed action (as
//! the teacher sees it), which state noise leaves exact.

use race_env::{
    ACTION_DIM, EnvConfig, RaceVecEnv, STUDENT_LAYOUT, STUDENT_STATE_DIM, StepBuffers,
    TEACHER_OBS_DIM, Track, VecEnv, student_slice, teacher_slice,
};

fn slice<'a>(s: &'a [f32], name: &str) -> &'a [f32] {
    student_slice(s, name).unwrap_or_else(|| panic!("no slice {name}"))
}

fn step_once(noise: f32) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut cfg = EnvConfig::for_track(Track::circle());
    cfg.disturbances.state_noise_std = noise;
    let n = 2;
    let mut env = RaceVecEnv::new(cfg, n, 5).expect("env");
    let mut obs = vec![0.0; n * TEACHER_OBS_DIM];
    env.reset(&mut obs).expect("reset");
    let actions = [0.3, 0.1, -0.2, 0.05, 0.1, -0.4, 0.25, 0.0];
    let mut buf = StepBuffers::new(n, TEACHER_OBS_DIM);
    env.step(&actions, &mut buf).expect("step");
    let mut s = vec![0.0; n * STUDENT_STATE_DIM];
    env.write_student_state(&mut s).expect("student state");
    (s, buf.obs.clone(), actions.to_vec())
}

#[test]
fn student_state_matches_the_teachers_non_privileged_slices() {
    let layout_end = STUDENT_LAYOUT.last().map(|(_, r)| r.end);
    assert_eq!(layout_end, Some(STUDENT_STATE_DIM));
    let (s, obs, actions) = step_once(0.0);
    for i in 0..2 {
        let si = &s[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM];
        let oi = &obs[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM];
        for name in ["rotation", "velocity", "body_rates", "prev_action"] {
            assert_eq!(
                slice(si, name),
                teacher_slice(oi, name).expect("teacher slice"),
                "env {i}: {name}"
            );
        }
        assert_eq!(
            slice(si, "prev_action"),
            &actions[i * ACTION_DIM..(i + 1) * ACTION_DIM]
        );
        // One step after a hover start, the accelerometer reads about g
        // along the body's up axis.
        let f = slice(si, "specific_force");
        assert!(
            (5.0..30.0).contains(&f[2]) && f[0].abs() < 1.0 && f[1].abs() < 1.0,
            "specific force {f:?}"
        );
    }
}

#[test]
fn state_noise_spares_the_previous_action() {
    let (clean, _, _) = step_once(0.0);
    let (noisy, _, _) = step_once(0.2);
    for i in 0..2 {
        let c = &clean[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM];
        let n = &noisy[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM];
        assert_eq!(slice(c, "prev_action"), slice(n, "prev_action"));
        for name in ["rotation", "velocity", "body_rates", "specific_force"] {
            let d: f32 = slice(c, name)
                .iter()
                .zip(slice(n, name))
                .map(|(a, b)| (a - b).abs())
                .sum();
            assert!(d > 0.0, "env {i}: {name} not noised");
        }
    }
}
