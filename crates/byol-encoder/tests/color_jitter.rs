//! BYOL's colour augmentations (`AugmentConfig::color_jitter_prob`,
//! `grayscale_prob`): off by default and then bit for bit the views
//! without them; a hue rotation of the whole wheel or of none is the
//! identity and half the wheel maps a pure colour to its complement; jitter
//! stays in [0, 1] and keeps equal pixels equal (it acts on the whole
//! image, not on places); grayscale leaves three equal channels; views are
//! independent of the thread count; bad settings are refused by name.

use byol_encoder::{
    AugmentConfig, EncoderConfig, TrainConfig, Trainer, augment_batch, color_jitter, grayscale,
};
use rand::SeedableRng;
use rand::rngs::SmallRng;

const S: usize = 16;

/// Left half the gates' blue, right half a grey-brown wall.
fn scene() -> Vec<f32> {
    let mut img = vec![0f32; S * S * 3];
    for (k, p) in img.chunks_exact_mut(3).enumerate() {
        let c = if k % S < S / 2 {
            [0.10, 0.25, 0.85]
        } else {
            [0.45, 0.38, 0.30]
        };
        p.copy_from_slice(&c);
    }
    img
}

fn batch(n: usize) -> Vec<f32> {
    (0..n).flat_map(|_| scene()).collect()
}

#[test]
fn off_by_default_and_then_the_views_without_it() {
    let cfg = AugmentConfig::default();
    assert_eq!(cfg.color_jitter_prob, 0.0);
    assert_eq!(cfg.grayscale_prob, 0.0);
    // Strengths on but probabilities 0: nothing is drawn or changed.
    let strong = AugmentConfig {
        jitter_brightness: 1.0,
        jitter_hue: 0.5,
        ..cfg
    };
    let b = batch(4);
    assert_eq!(
        augment_batch(&b, 4, S, S, &cfg, 9),
        augment_batch(&b, 4, S, S, &strong, 9)
    );
}

#[test]
fn hue_rotation_is_a_rotation_of_the_wheel() {
    let only_hue = |h: f32| AugmentConfig {
        jitter_brightness: 0.0,
        jitter_contrast: 0.0,
        jitter_saturation: 0.0,
        jitter_hue: h,
        ..Default::default()
    };
    let mut rng = SmallRng::seed_from_u64(0);
    // No strength: the identity.
    let mut img = scene();
    color_jitter(&mut img, &only_hue(0.0), &mut rng);
    assert_eq!(img, scene());
    // Pure red rotated by some h in [-0.5, 0.5] keeps its value and
    // chroma; by ±0.5 exactly it would be cyan. Draw until close to 0.5.
    let mut seen_cyanish = false;
    for seed in 0..200 {
        let mut px = vec![1.0f32, 0.0, 0.0];
        color_jitter(&mut px, &only_hue(0.5), &mut SmallRng::seed_from_u64(seed));
        let max = px.iter().cloned().fold(0.0f32, f32::max);
        let min = px.iter().cloned().fold(1.0f32, f32::min);
        assert!((max - 1.0).abs() < 1e-5 && min.abs() < 1e-5, "{px:?}");
        if px[0] < 0.05 && px[1] > 0.9 && px[2] > 0.9 {
            seen_cyanish = true;
        }
    }
    assert!(seen_cyanish, "a rotation near half the wheel gives cyan");
}

#[test]
fn jitter_acts_on_the_whole_image_and_stays_in_range() {
    let cfg = AugmentConfig {
        jitter_brightness: 1.0,
        jitter_contrast: 1.0,
        jitter_saturation: 1.0,
        jitter_hue: 0.5,
        ..Default::default()
    };
    let mut changed = 0;
    for seed in 0..50 {
        let mut img = scene();
        color_jitter(&mut img, &cfg, &mut SmallRng::seed_from_u64(seed));
        assert!(img.iter().all(|v| (0.0..=1.0).contains(v)));
        // Every pixel of a half stays equal to the others of that half.
        for (k, p) in img.chunks_exact(3).enumerate() {
            let first = if k % S < S / 2 {
                &img[..3]
            } else {
                &img[(S / 2) * 3..][..3]
            };
            assert_eq!(p, first, "pixel {k} of seed {seed}");
        }
        changed += usize::from(img != scene());
    }
    assert!(changed >= 49, "jitter changed only {changed} of 50 images");
}

#[test]
fn grayscale_leaves_three_equal_channels() {
    let mut img = scene();
    grayscale(&mut img);
    for p in img.chunks_exact(3) {
        assert!(p[0] == p[1] && p[1] == p[2]);
    }
    let blue_luma = 0.299 * 0.10 + 0.587 * 0.25 + 0.114 * 0.85;
    assert!((img[0] - blue_luma).abs() < 1e-6);
}

#[test]
fn views_are_seeded_and_thread_count_independent() {
    let cfg = AugmentConfig {
        color_jitter_prob: 0.8,
        grayscale_prob: 0.2,
        ..Default::default()
    };
    let n = 8;
    let b = batch(n);
    let a = augment_batch(&b, n, S, S, &cfg, 42);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    assert_eq!(a, one.install(|| augment_batch(&b, n, S, S, &cfg, 42)));
    assert_ne!(a, augment_batch(&b, n, S, S, &AugmentConfig::default(), 42));
    // All of them gray: every view's channels equal (random convolution
    // and cutouts off).
    let gray = AugmentConfig {
        grayscale_prob: 1.0,
        random_conv_prob: 0.0,
        cutout_prob: 0.0,
        ..Default::default()
    };
    for p in augment_batch(&b, n, S, S, &gray, 1).chunks_exact(3) {
        assert!(p[0] == p[1] && p[1] == p[2]);
    }
}

#[test]
fn bad_settings_are_refused_by_name() {
    for (cfg, field) in [
        (
            AugmentConfig {
                color_jitter_prob: 1.5,
                ..Default::default()
            },
            "color_jitter_prob",
        ),
        (
            AugmentConfig {
                jitter_hue: 0.7,
                ..Default::default()
            },
            "jitter_hue",
        ),
        (
            AugmentConfig {
                grayscale_prob: f32::NAN,
                ..Default::default()
            },
            "grayscale_prob",
        ),
    ] {
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
        let train = TrainConfig {
            augment: cfg,
            ..Default::default()
        };
        let Err(e) = Trainer::new(EncoderConfig::default(), train, 10, 0) else {
            panic!("the trainer took {field} out of range");
        };
        let e = e.to_string();
        assert!(e.contains(field), "{e}");
    }
    assert!(AugmentConfig::default().validate().is_ok());
}
