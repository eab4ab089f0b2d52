//! A student on an encoder of another image size than the renderer's
//! default 64 × 64 flies at its encoder's resolution: its training setup
//! renders with that camera, a loaded student names it, a renderer of
//! another camera is replaced, and flying it through a renderer of the
//! wrong size is a typed error, not a silent resize.

use byol_encoder::{Encoder, EncoderConfig};
use gate_render::{CameraConfig, Renderer, RendererConfig};
use policy_tcn::{TcnConfig, TcnStudent, VisionStudent};
use race_env::{EvalConfig, Track, evaluate_with_renderer};
use race_pipeline::models::{StudentPolicy, ensure_camera};
use race_pipeline::recipe::{StudentOverrides, StudentRecipe};
use race_pipeline::registry::Registry;

fn student_96() -> VisionStudent {
    let encoder = Encoder::new(
        EncoderConfig {
            image_size: 96,
            ..Default::default()
        },
        3,
    )
    .expect("encoder");
    let tcn = TcnStudent::new(
        TcnConfig {
            embedding_dim: encoder.config().embedding_dim(),
            ..Default::default()
        },
        5,
    )
    .expect("tcn");
    VisionStudent::new(tcn, encoder).expect("student")
}

#[test]
fn a_96_px_student_flies_through_a_96_px_camera_and_refuses_the_default() {
    let mut student = StudentPolicy::Single(Box::new(student_96()));
    let camera = student.camera();
    assert_eq!(camera, CameraConfig::square(96));

    let mut eval = EvalConfig::for_track(Track::load("circle").expect("circle"));
    eval.episodes = 2;
    eval.env.max_episode_s = 0.3;
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer (lavapipe)");
    // The default env camera with the default renderer: the 96-px encoder
    // refuses the 64-px images, naming the size it got.
    let err = evaluate_with_renderer(&mut student, &eval, Some(&mut renderer))
        .expect_err("64-px images reached a 96-px encoder");
    assert!(err.to_string().contains("64"), "{err}");
    // The env's camera at the student's size and the old renderer: the
    // evaluation names the renderer's camera as the mismatch.
    eval.env.camera = camera;
    let err = evaluate_with_renderer(&mut student, &eval, Some(&mut renderer))
        .expect_err("a renderer of another camera was used");
    assert!(err.to_string().contains("renderer.camera"), "{err}");
    ensure_camera(&mut renderer, &camera).expect("renderer at 96 px");
    assert_eq!(renderer.camera(), &camera);
    let report = evaluate_with_renderer(&mut student, &eval, Some(&mut renderer))
        .expect("the 96-px student flies");
    assert_eq!(report.episodes, 2);
}

#[test]
fn the_student_setup_renders_at_its_encoders_image_size() {
    let dir = std::env::temp_dir().join(format!("image-size-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let enc_path = dir.join("enc-96.safetensors");
    student_96().encoder.save(&enc_path).expect("save encoder");
    let registry = Registry::shipped().expect("registry");
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/recipes/student-circle-unseen.toml");
    let recipe: StudentRecipe = race_pipeline::recipe::load(
        &file,
        &StudentOverrides {
            encoder: Some(enc_path.display().to_string()),
            ..Default::default()
        },
    )
    .expect("recipe");
    let s = race_pipeline::train::student::setup(&recipe, &registry).expect("setup");
    assert_eq!(s.env.camera, CameraConfig::square(96));
    assert_eq!(s.eval.env.camera, CameraConfig::square(96));
    assert_eq!(s.tcn.embedding_dim, 156);
    std::fs::remove_dir_all(&dir).ok();
}
