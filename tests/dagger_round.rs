//! End to end, vision in the loop: DAgger rounds with the shipped circle
//! teacher, a (seeded, untrained) encoder and a small TCN student reduce
//! the student's action error on the states it visits, and after
//! training on a recorded batch of teacher flight the student's actions on
//! it are close to the teacher's. A student whose embedding size does not match the encoder is
//! refused, naming both sides.

use byol_encoder::{Encoder, EncoderConfig};
use gate_render::{Renderer, RendererConfig};
use policy_tcn::{
    Dagger, DaggerConfig, MlpActorCritic, PolicyError, SceneRandomization, TcnConfig, TcnStudent,
    VisionStudent,
};
use race_env::{EnvConfig, Track};

fn small_student(embedding_dim: usize) -> TcnStudent {
    TcnStudent::new(
        TcnConfig {
            embedding_dim,
            history: 8,
            channels: 32,
            dilations: vec![1, 2],
            head_hidden: vec![64],
            ..Default::default()
        },
        2,
    )
    .expect("student")
}

/// A small TCN student behind a seeded, untrained encoder.
fn vision_student(encoder_seed: u64) -> VisionStudent {
    let encoder = Encoder::new(EncoderConfig::default(), encoder_seed).expect("encoder");
    let d = encoder.config().embedding_dim();
    VisionStudent::new(small_student(d), encoder).expect("student")
}

/// The shipped circle teacher, the labeller of every test here.
fn circle_teacher() -> MlpActorCritic {
    let registry = race_pipeline::registry::Registry::shipped().expect("models/index.toml");
    MlpActorCritic::load(registry.resolve("teacher-circle")).expect("shipped teacher")
}

#[test]
fn dagger_rounds_reduce_the_action_error() {
    let teacher = circle_teacher();
    let mut student = vision_student(3);
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    let cfg = DaggerConfig {
        envs: 8,
        steps_per_round: 40,
        updates: 30,
        batch: 64,
        beta_rounds: 2,
        ..Default::default()
    };
    let mut env_cfg = EnvConfig::for_track(Track::circle());
    env_cfg.init.along_track_prob = 0.5;
    let mut dagger = Dagger::new(&student, cfg, env_cfg, 9).expect("dagger");
    let r0 = dagger
        .round(&mut student, &teacher, &mut renderer)
        .expect("round 0");
    let r1 = dagger
        .round(&mut student, &teacher, &mut renderer)
        .expect("round 1");
    let r2 = dagger
        .round(&mut student, &teacher, &mut renderer)
        .expect("round 2");
    assert_eq!(r0.samples, 320);
    assert_eq!(r2.samples, 960);
    assert_eq!(r0.beta, 1.0);
    assert_eq!(r2.beta, 0.0);
    assert!(
        r1.fresh_action_loss < 0.5 * r0.fresh_action_loss,
        "fresh action loss {} -> {}",
        r0.fresh_action_loss,
        r1.fresh_action_loss
    );
    assert!(r2.action_loss < 0.5 * r0.fresh_action_loss, "{r0:?} {r2:?}");
}

#[test]
fn student_and_teacher_agree_on_a_recorded_batch() {
    let teacher = circle_teacher();
    let mut student = vision_student(5);
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    // One round with the teacher flying (β = 1) records 8 × 50 labelled
    // steps with their rendered frames; the student is fitted to them.
    let cfg = DaggerConfig {
        envs: 8,
        steps_per_round: 50,
        updates: 400,
        batch: 64,
        lr: 2e-3,
        beta_start: 1.0,
        beta_rounds: 1,
        lambda: 0.1,
        ..Default::default()
    };
    let mut dagger =
        Dagger::new(&student, cfg, EnvConfig::for_track(Track::circle()), 11).expect("dagger");
    let r = dagger
        .round(&mut student, &teacher, &mut renderer)
        .expect("round");
    assert_eq!(r.beta, 1.0);
    let (la, _) = dagger.aggregate_loss(&student).expect("loss");
    println!(
        "recorded batch: L_A {la} after training, {} untrained",
        r.fresh_action_loss
    );
    // Agreement: the mean squared action error over the recorded batch
    // (actions in [−1, 1]) falls to a small fraction of the untrained one.
    assert!(
        la < 0.02 && la < 0.1 * r.fresh_action_loss,
        "L_A on the recorded batch {la} (untrained {})",
        r.fresh_action_loss
    );
}

#[test]
fn mismatched_embedding_size_names_both_sides() {
    let encoder = Encoder::new(EncoderConfig::default(), 3).expect("encoder");
    match VisionStudent::new(small_student(100), encoder) {
        Err(PolicyError::Incompatible {
            what,
            student,
            other,
        }) => {
            assert!(what.contains("embedding"), "{what}");
            assert!(student.contains("100"), "{student}");
            assert!(other.contains("156"), "{other}");
        }
        other => panic!("accepted: {other:?}"),
    }
}

#[test]
fn augmented_episodes_change_what_the_student_sees() {
    let teacher = circle_teacher();
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    let mut fresh = Vec::new();
    // Clean; one draw of convolution and cutouts per episode; cutouts
    // redrawn every 2 steps.
    for (prob, period) in [(0.0, 0), (1.0, 0), (1.0, 2)] {
        let mut student = vision_student(5);
        let cfg = DaggerConfig {
            envs: 4,
            steps_per_round: 10,
            updates: 1,
            batch: 16,
            augment_prob: prob,
            augment: byol_encoder::AugmentConfig {
                cutout_prob: 1.0,
                ..Default::default()
            },
            cutout_period_steps: period,
            ..Default::default()
        };
        let mut dagger =
            Dagger::new(&student, cfg, EnvConfig::for_track(Track::circle()), 3).expect("dagger");
        // β = 1: the teacher flies the same states every time, so only
        // the student's view of them differs.
        let r = dagger
            .round(&mut student, &teacher, &mut renderer)
            .expect("round");
        fresh.push(r.fresh_action_loss);
    }
    assert_ne!(
        fresh[0], fresh[1],
        "augmentation left the features unchanged"
    );
    assert_ne!(
        fresh[1], fresh[2],
        "redrawing the cutouts left the features unchanged"
    );
    let encoder = Encoder::new(EncoderConfig::default(), 5).expect("encoder");
    let student = VisionStudent::new(small_student(156), encoder).expect("student");
    for (bad, name) in [
        (
            DaggerConfig {
                augment_prob: 1.5,
                ..Default::default()
            },
            "augment_prob",
        ),
        (
            DaggerConfig {
                augment: byol_encoder::AugmentConfig {
                    cutout_prob: -0.1,
                    ..Default::default()
                },
                ..Default::default()
            },
            "cutout_prob",
        ),
        (
            DaggerConfig {
                augment: byol_encoder::AugmentConfig {
                    min_cutout_px: 30,
                    ..Default::default()
                },
                ..Default::default()
            },
            "min_cutout_px",
        ),
    ] {
        let err = Dagger::new(&student, bad, EnvConfig::for_track(Track::circle()), 3)
            .expect_err("bad augmentation accepted");
        assert!(err.to_string().contains(name), "{err}");
    }
}

#[test]
fn the_teacher_takes_over_where_the_student_strays() {
    let teacher = circle_teacher();
    let encoder = Encoder::new(EncoderConfig::default(), 3).expect("encoder");
    let d = encoder.config().embedding_dim();
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    let mut env_cfg = EnvConfig::for_track(Track::circle());
    env_cfg.init.along_track_prob = 0.5;
    // β = 0 from the start: only takeovers put the teacher in control.
    let cfg = |takeover: f64| DaggerConfig {
        envs: 8,
        steps_per_round: 60,
        updates: 4,
        batch: 64,
        beta_start: 0.0,
        takeover,
        lr_final: Some(1e-4),
        ..Default::default()
    };
    let mut run = |takeover: f64| {
        let encoder = Encoder::new(EncoderConfig::default(), 3).expect("encoder");
        let mut student = VisionStudent::new(small_student(d), encoder).expect("student");
        let mut dagger = Dagger::new(&student, cfg(takeover), env_cfg.clone(), 4).expect("dagger");
        dagger
            .round(&mut student, &teacher, &mut renderer)
            .expect("round")
    };
    // The untrained student is far from the teacher everywhere: a tight
    // threshold hands nearly every step to the teacher, and its envs do not
    // crash within the 60 steps; without takeover the student crashes.
    let off = run(0.0);
    let on = run(0.05);
    assert_eq!(off.teacher_share, 0.0);
    assert_eq!(off.takeover_share, 0.0);
    assert!(on.takeover_share > 0.9, "{on:?}");
    assert_eq!(on.teacher_share, on.takeover_share);
    assert!(
        on.episodes - on.finished < off.episodes - off.finished,
        "crashes with takeover {} vs without {}",
        on.episodes - on.finished,
        off.episodes - off.finished
    );
    // Bad settings are refused by name.
    let student = VisionStudent::new(small_student(d), encoder).expect("student");
    for bad in [
        DaggerConfig {
            takeover: f64::NAN,
            ..Default::default()
        },
        DaggerConfig {
            lr_final: Some(1.0),
            ..Default::default()
        },
    ] {
        let e = Dagger::new(&student, bad, env_cfg.clone(), 0).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("takeover") || msg.contains("lr_final"),
            "{msg}"
        );
    }
}

#[test]
fn randomised_rollouts_disturb_the_scene_and_the_state() {
    let teacher = circle_teacher();
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    let run = |scene_prob: f64, noise_prob: f64, renderer: &mut Renderer| {
        let mut student = vision_student(5);
        let cfg = DaggerConfig {
            envs: 4,
            steps_per_round: 10,
            updates: 1,
            batch: 16,
            scene: SceneRandomization {
                prob: scene_prob,
                period_steps: 2,
                ..Default::default()
            },
            state_noise_prob: noise_prob,
            ..Default::default()
        };
        let mut dagger =
            Dagger::new(&student, cfg, EnvConfig::for_track(Track::circle()), 3).expect("dagger");
        // β = 1: the teacher flies the same states in every run, so only
        // what the student is shown differs.
        dagger
            .round(&mut student, &teacher, renderer)
            .expect("round")
    };
    let clean = run(0.0, 0.0, &mut renderer);
    let scene = run(1.0, 0.0, &mut renderer);
    // The round leaves the renderer on the clean track scene.
    assert!(renderer.scene().distractors.is_empty());
    let noisy = run(0.0, 1.0, &mut renderer);
    assert_eq!((clean.disturbed_share, clean.noisy_share), (0.0, 0.0));
    assert_eq!((scene.disturbed_share, scene.noisy_share), (1.0, 0.0));
    assert_eq!((noisy.disturbed_share, noisy.noisy_share), (0.0, 1.0));
    assert_ne!(clean.fresh_action_loss, scene.fresh_action_loss);
    assert_ne!(clean.fresh_action_loss, noisy.fresh_action_loss);
    // Bad settings are refused by name.
    let encoder = Encoder::new(EncoderConfig::default(), 5).expect("encoder");
    let student = VisionStudent::new(small_student(156), encoder).expect("student");
    let with_scene = |scene: SceneRandomization| DaggerConfig {
        scene,
        ..Default::default()
    };
    for (bad, name) in [
        (
            with_scene(SceneRandomization {
                prob: 2.0,
                ..Default::default()
            }),
            "prob",
        ),
        (
            with_scene(SceneRandomization {
                period_steps: 0,
                ..Default::default()
            }),
            "period_steps",
        ),
        (
            with_scene(SceneRandomization {
                brightness: [1.0, 0.5],
                ..Default::default()
            }),
            "brightness",
        ),
        (
            with_scene(SceneRandomization {
                blue_box_prob: -0.1,
                ..Default::default()
            }),
            "blue_box_prob",
        ),
        (
            with_scene(SceneRandomization {
                min_blue_boxes: 61,
                ..Default::default()
            }),
            "min_blue_boxes",
        ),
        (
            DaggerConfig {
                state_noise_max: f32::NAN,
                ..Default::default()
            },
            "state_noise_max",
        ),
    ] {
        let err = Dagger::new(&student, bad, EnvConfig::for_track(Track::circle()), 3)
            .expect_err("bad config accepted");
        assert!(err.to_string().contains(name), "{err}");
    }
}

/// One seeded round (scene randomisation, augmented episodes with redrawn
/// cutouts, state noise, teacher takeover and the teacher mixed in) inside a rayon pool of `threads` threads:
/// the round's losses and the trained student's action on a fixed input.
fn seeded_round(threads: usize) -> (Vec<u32>, Vec<f32>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let teacher = circle_teacher();
        let mut student = vision_student(3);
        let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
        let cfg = DaggerConfig {
            envs: 6,
            steps_per_round: 30,
            updates: 20,
            batch: 32,
            beta_rounds: 2,
            beta_start: 0.5,
            augment_prob: 0.5,
            cutout_period_steps: 5,
            takeover: 0.25,
            state_noise_prob: 0.5,
            scene: SceneRandomization {
                prob: 0.5,
                period_steps: 10,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut env_cfg = EnvConfig::for_track(Track::circle());
        env_cfg.init.along_track_prob = 0.5;
        let mut dagger = Dagger::new(&student, cfg, env_cfg, 4).expect("dagger");
        let s = dagger
            .round(&mut student, &teacher, &mut renderer)
            .expect("round");
        let losses = [s.action_loss, s.latent_loss, s.fresh_action_loss]
            .map(f32::to_bits)
            .to_vec();
        let c = student.tcn.config();
        let windows: Vec<f32> = (0..3 * c.history * c.input_dim())
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let x = student.tcn.normalized_windows(&windows).expect("windows");
        let action = student
            .tcn
            .forward(&x)
            .expect("forward")
            .action
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("action");
        (losses, action)
    })
}

#[test]
fn a_seeded_round_is_identical_whatever_the_thread_count() {
    let one = seeded_round(1);
    let two = seeded_round(2);
    let again = seeded_round(2);
    assert_eq!(one, two, "1 thread vs 2 threads");
    assert_eq!(two, again, "2 threads, run twice");
}

#[test]
fn a_renderer_with_another_camera_is_refused() {
    let teacher = circle_teacher();
    let mut student = vision_student(5);
    let env_cfg = EnvConfig::for_track(Track::circle());
    let other = gate_render::CameraConfig {
        width: env_cfg.camera.width / 2,
        height: env_cfg.camera.height / 2,
        ..env_cfg.camera
    };
    let mut renderer = Renderer::new(RendererConfig {
        camera: other,
        ..Default::default()
    })
    .expect("renderer (lavapipe)");
    let cfg = DaggerConfig {
        envs: 2,
        steps_per_round: 2,
        updates: 1,
        batch: 4,
        ..Default::default()
    };
    let mut dagger = Dagger::new(&student, cfg, env_cfg, 1).expect("dagger");
    let err = dagger
        .round(&mut student, &teacher, &mut renderer)
        .expect_err("another camera accepted");
    assert!(
        matches!(&err, PolicyError::Config(m) if m.contains("camera")),
        "{err}"
    );
}
